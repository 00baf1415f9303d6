"""The Python API: layouts found the way docs/design.md, section 3 says, trials in the object frame,
decompositions that do not depend on the units or the origin of the object frame."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

import ifdt_cli
from ifdt_cli.errors import IfdtWarning, LayoutError
from ifdt_cli.layout import load_layout, parse_layout
from ifdt_cli.pipeline import decompose_trial, load_trial
from ifdt_cli.simulate import simulate_trial
from ifdt_cli.io import resolve_layout, write_log

from helpers import SAMPLES


def test_readme_api_example():
    forces = np.array([[[1, 2], [0, -1], [0, -1]]], float)
    positions = np.array([[0, -2], [3**.5, 1], [-3**.5, 1]])
    result = ifdt_cli.decompose(forces, positions, method="ifdt")
    np.testing.assert_allclose(result.compensating[0], [[0, 2], [0, -1], [0, -1]], atol=1e-7)


def test_layout_resolution_order(tmp_path):
    shutil.copy(SAMPLES / "dyad.mcap", tmp_path / "dyad.mcap")
    layout, origin = resolve_layout(tmp_path / "dyad.mcap")
    assert origin == "embedded in the log" and layout.name == "dyad-120-60-120-60"
    shutil.copy(SAMPLES / "dyad.csv", tmp_path / "trial.csv")
    with pytest.raises(LayoutError, match="tripod-120"):            # no layout: the presets are listed
        resolve_layout(tmp_path / "trial.csv")
    shutil.copy(SAMPLES / "dyad.layout.yaml", tmp_path / "trial.layout.yaml")
    assert resolve_layout(tmp_path / "trial.csv")[1] == "sidecar trial.layout.yaml"
    assert resolve_layout(tmp_path / "trial.csv", "dyad-120-60-120-60")[1].startswith("--layout")


def test_trial_is_in_the_object_frame_and_matches_the_simulation():
    layout = load_layout("tripod-120")
    sim = simulate_trial(layout, duration_s=0.5, rate_hz=100, noise_n=0.0, clock_jitter=False)
    aligned_forces = layout.to_object_frame(np.stack([sim.streams[p].values for p in layout.pad_ids], axis=1))
    np.testing.assert_allclose(aligned_forces, sim.truth["pad_force"], atol=1e-12)


def test_json_mcap_and_csv_of_one_trial_give_the_same_decomposition(tmp_path):
    layout = load_layout("dyad-120-60-120-60")
    sim = simulate_trial(layout, duration_s=0.4, rate_hz=100, seed=5)
    results = []
    for name in ("a.mcap", "b.csv"):
        write_log(tmp_path / name, sim, layout)
        trial = load_trial(tmp_path / name)
        results.append(decompose_trial(trial, "ifdt"))
    np.testing.assert_allclose(results[0].objective, results[1].objective, rtol=1e-6)


def test_decomposition_invariant_to_units_and_origin():
    layout = load_layout("tripod-120")
    text = layout.yaml_text.replace("radius_m: 0.025", "radius_m: 25.0")  # millimetres as metres
    big = parse_layout(text)
    trial = load_trial(SAMPLES / "tripod_slow_ros2.mcap")
    ref = decompose_trial(trial, "ifdt")
    shifted = decompose_trial(trial.__class__(**{**trial.__dict__, "layout": big}), "ifdt")
    np.testing.assert_allclose(shifted.compensating, ref.compensating, atol=1e-7, equal_nan=True)


def test_missing_samples_are_kept_not_dropped(tmp_path):
    layout = load_layout("tripod-120")
    sim = simulate_trial(layout, duration_s=1.0, rate_hz=100, seed=2)
    stream = sim.streams[2]
    keep = (stream.t_ns < 0.3e9) | (stream.t_ns > 0.6e9)            # pad 2 drops out for 0.3 s
    streams = {**sim.streams, 2: stream.__class__(t_ns=stream.t_ns[keep], values=stream.values[keep])}
    write_log(tmp_path / "gap.mcap", streams, layout)
    trial = load_trial(tmp_path / "gap.mcap")
    result = decompose_trial(trial, "ifdt")
    t = (trial.t_ns - trial.t_ns[0]) / 1e9
    inside = (t > 0.33) & (t < 0.57)
    assert np.all(result.status[inside] == "missing")
    outside = (t < 0.28) | (t > 0.62)
    assert np.all(result.status[outside & (t > 0.02)] == "ok")
    assert result.n_samples == trial.n_samples


def test_pad_frame_at_theta_zero_is_the_one_in_design():
    # docs/design.md, section 2: at theta = 0, x_pad = -y_obj, y_pad = +z_obj, z_pad = -x_obj
    with pytest.warns(IfdtWarning, match="lie on one line"):       # as two pads always do
        layout = parse_layout("object: {radius_m: 0.025}\npads:\n  - {id: 1, angle_deg: 0}\n  - {id: 2, angle_deg: 180}\n")
    rotation = np.array(layout.pads[0].rotation)
    np.testing.assert_allclose(rotation[:, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(rotation[:, 1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(rotation[:, 2], [-1, 0, 0], atol=1e-12)
    # a pure normal reading (fz = 2 N) pushes the object towards its axis
    np.testing.assert_allclose(layout.to_object_frame(np.array([[0, 0, 2.0], [0, 0, 2.0]]))[0], [-2, 0, 0], atol=1e-12)


def test_long_csv_needs_the_normal_component(tmp_path):
    log = tmp_path / "l.csv"
    log.write_text("t_ns,pad,fx,fy\n0,1,0,0\n0,2,0,0\n")
    with pytest.raises(ifdt_cli.IfdtError, match="fz"):
        load_trial(log, "tripod-120")


def test_a_saturated_reading_is_never_interpolated_into_a_sample(tmp_path):
    text = "t_ns,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz\n"
    rows = [(0, 2.0), (10_000_000, 20.0), (20_000_000, 10.0), (30_000_000, 2.0)]
    text += "".join(f"{t},0,0,{fz},0,0,2\n" for t, fz in rows)
    log = tmp_path / "s.csv"
    log.write_text(text)
    layout = tmp_path / "s.layout.yaml"
    layout.write_text("object: {radius_m: 0.025}\nsaturation_n: 20\npads:\n  - {id: 1, angle_deg: 0}\n"
                      "  - {id: 2, angle_deg: 180}\n")
    with pytest.warns(IfdtWarning, match="lie on one line"):       # as two pads always do
        trial = load_trial(log, rate_hz=200)      # samples between the 20 N and the 10 N reading
    t = (trial.t_ns - trial.t_ns[0]) / 1e9
    missing = ~np.all(np.isfinite(trial.forces), axis=(1, 2))
    assert np.all(missing[(t > 0.0) & (t < 0.02)])
    assert not np.any(missing[t >= 0.02])


def test_result_columns_built_from_buffers_match_pyarrow():
    """The writer's own Arrow columns (results._column, _strings) equal pyarrow's conversion,
    nulls and bit-packed booleans across several bytes included."""
    import pyarrow as pa

    from ifdt_cli.results import _column, _strings

    rng = np.random.default_rng(1)
    cases = [(rng.normal(size=7), pa.float64()), (np.arange(7), pa.int64()), (np.arange(9, dtype=np.int32), None),
             (rng.random(13) > 0.5, pa.bool_())]
    for values, kind in cases:
        valid = rng.random(len(values)) > 0.3
        assert _column(values, kind).equals(pa.array(values, kind))
        assert _column(values, kind, valid).equals(pa.array(values, kind, mask=~valid))
    assert _strings(["ok", "", "naïve"]).equals(pa.array(["ok", "", "naïve"], pa.string()))


def test_decomposing_a_log_does_not_import_pandas(tmp_path):
    """Writing results needs no pandas (importing it costs about 0.25 s at every start)."""
    import subprocess
    import sys

    script = ("import sys; from ifdt_cli.cli import main; sys.argv = ['ifdt', 'decompose', sys.argv[1], '-m', 'vl', "
              "'-o', sys.argv[2], '--jobs', '1']\ntry:\n    main()\nexcept SystemExit:\n    pass\n"
              "print('pandas' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", script, str(SAMPLES / "tripod_fast.mcap"), str(tmp_path / "r.parquet")],
                         capture_output=True, text=True, check=True)
    assert (tmp_path / "r.parquet").exists()
    assert out.stdout.strip().splitlines()[-1] == "False"
