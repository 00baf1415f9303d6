"""Figures (ifdt_cli/plots.py): files of every format are written and valid, the input table is
left alone, display thinning keeps extremes and gaps, and bad requests raise OutputError.

Forces are synthetic [N, object frame]: a squeeze along the inward normals plus a resultant
that turns clockwise once per 2 s, shared among the pads that face it, with samples set to NaN
to get ``missing`` rows; on the tripod, Yoshikawa-Nagai finds the empty set for part of them.
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from pathlib import Path

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from ifdt_cli.errors import OutputError
from ifdt_cli.layout import Layout, layout_to_yaml, load_layout, parse_layout
from ifdt_cli.methods import decompose
from ifdt_cli.pipeline import method_options
from ifdt_cli.plots import (_convex_hull, _finish_time_axes, _gap_note, _load, _mark_instants, _pick_method,
                             decimate, plot_compare, plot_results)
from ifdt_cli.results import Provenance, to_frame, write_results

SAMPLES = 240
RATE_HZ = 60.0
GAP = slice(60, 66)          # samples with no reading: status `missing`


def synthetic_forces(layout: Layout, samples: int = SAMPLES) -> np.ndarray:
    """(S, N, dims) pad forces [N]: squeeze (1 N +-50%) plus a turning 4 N resultant."""
    t = np.arange(samples) / RATE_HZ
    phase = np.pi * t
    resultant = 4.0 * np.stack([np.cos(phase), -np.sin(phase), np.zeros_like(t)], axis=1)
    resultant = resultant[:, : layout.dims]
    normals = layout.inward_normals
    share = np.maximum(0.0, np.einsum("nd,sd->sn", normals, resultant / 4.0)) ** 2 + 0.3
    share /= share.sum(axis=1, keepdims=True)
    squeeze = (1.0 + 0.5 * np.sin(t))[:, None, None] * normals[None]
    forces = squeeze + share[:, :, None] * resultant[:, None, :]
    forces[GAP] = np.nan
    return forces


def results_table(layout: Layout, methods: tuple[str, ...]) -> pd.DataFrame:
    forces = synthetic_forces(layout)
    t_ns = (np.arange(SAMPLES) * 1e9 / RATE_HZ).astype(np.int64) + 1_700_000_000_000_000_000
    frames = [to_frame(decompose(forces, layout.contact_positions, m, **method_options(m, layout)),
                       t_ns, layout.pad_ids, layout.contact_positions) for m in methods]
    return pd.concat(frames, ignore_index=True)


@pytest.fixture(scope="module")
def tripod() -> Layout:
    return load_layout("tripod-120")


@pytest.fixture(scope="module")
def table(tripod: Layout) -> pd.DataFrame:
    return results_table(tripod, ("vl", "yn", "ifdt"))


@pytest.fixture()
def results_file(tmp_path: Path, tripod: Layout, table: pd.DataFrame) -> Path:
    provenance = Provenance(layout_yaml=layout_to_yaml(tripod), settings={"methods": ["vl", "yn", "ifdt"]},
                            source=tmp_path / "synthetic.mcap")
    return write_results(tmp_path / "synthetic.compare.parquet", table, provenance)


def assert_png(path: Path) -> None:
    image = mpimg.imread(path)
    height, width = image.shape[:2]
    assert 500 <= width <= 4000 and 300 <= height <= 4000
    assert image.std() > 0.05          # not a blank canvas


def test_plot_results_png_from_file(results_file: Path, tmp_path: Path):
    out = tmp_path / "figure.png"
    assert plot_results(results_file, out) == out
    assert_png(out)
    # written atomically: nothing but the results file and the figure is left in the folder
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure.png", "synthetic.compare.parquet"]
    assert plt.get_fignums() == []


def test_pdf_and_svg_by_suffix(results_file: Path, tmp_path: Path):
    pdf = plot_results(results_file, tmp_path / "figure.PDF", method="vl", contacts=[2, 3], start=0.5, end=3.0)
    assert pdf.read_bytes().startswith(b"%PDF")
    svg = plot_compare(results_file, tmp_path / "compare.svg")
    root = ElementTree.parse(svg).getroot()
    assert root.tag.endswith("svg")
    assert plt.get_fignums() == []


def test_compare_with_yn_gaps(table: pd.DataFrame, tripod: Layout, tmp_path: Path):
    yn = table[table["method"] == "yn"].drop_duplicates("sample")["status"].to_numpy()
    empty = int(np.sum(yn == "empty"))
    assert 0 < empty < SAMPLES - 10           # the synthetic data give yn both solutions and gaps
    out = plot_compare(table, tmp_path / "compare.png", methods=["vl", "yn", "ifdt"], layout=tripod)
    assert_png(out)
    # the column title of yn counts what it left out
    assert _gap_note(yn, 3).replace("\n", " ") == f"{empty} empty, {GAP.stop - GAP.start} missing of {SAMPLES} samples"
    assert _gap_note(np.array(["ok"] * 5), 3) == "all 5 samples decomposed"


def test_input_table_is_not_modified(table: pd.DataFrame, tmp_path: Path):
    before = table.copy(deep=True)
    plot_results(table, tmp_path / "a.png", method="yn", contacts=[3, 1], start=0.2, end=3.5)
    plot_compare(table, tmp_path / "b.png")
    pd.testing.assert_frame_equal(table, before)


def test_table_without_layout_and_planar_custom_layout(tmp_path: Path):
    dyad = load_layout("dyad-120-60-120-60")
    frame = results_table(dyad, ("vl",))
    assert_png(plot_results(frame, tmp_path / "dyad.png"))     # pads from r_x, r_y
    planar = parse_layout("""
name: planar-square
object: {shape: custom}
dims: 2
pads:
  - {id: 1, position_m: [0.02, 0.0], normal: [-1, 0]}
  - {id: 2, position_m: [0.0, 0.03], normal: [0, -1]}
  - {id: 3, position_m: [-0.02, 0.0], normal: [1, 0]}
""")
    forces = synthetic_forces(planar)
    frame = to_frame(decompose(forces, planar.contact_positions, "vl"),
                     np.arange(SAMPLES) * 10_000_000, planar.pad_ids, planar.contact_positions)
    assert_png(plot_results(frame, tmp_path / "planar.png", layout=planar))   # hull outline


def test_one_sample_log(tripod: Layout, table: pd.DataFrame, tmp_path: Path):
    one = table[table["sample"] == 0]
    assert_png(plot_results(one, tmp_path / "one.png"))


def test_default_method_is_ifdt_else_first(table: pd.DataFrame):
    assert _pick_method(_load(table, None), None) == "ifdt"
    without = table[table["method"] != "ifdt"]
    assert _pick_method(_load(without, None), None) == "vl"


def test_decimate_keeps_extremes_gaps_and_order():
    rng = np.random.default_rng(7)
    n = 200_000
    t = np.arange(n) / 1000.0
    y = np.sin(t) + 0.05 * rng.normal(size=n)
    y[12_345] = 40.0                  # one-sample spikes, both ways
    y[150_001] = -25.0
    y[90_000:90_003] = np.nan         # a short dropout
    tx, yx = decimate(t, y, max_points=4000)
    assert yx.size <= 4000
    assert np.nanmax(yx) == 40.0 and np.nanmin(yx) == -25.0
    assert np.all(np.diff(tx) > 0)                       # time order, no duplicates
    assert np.isin(tx, t).all()                          # only the series' own samples
    assert np.isnan(yx).any() and np.isnan(yx[(tx >= 89.9) & (tx <= 90.1)]).any()
    short_t, short_y = decimate(t[:500], y[:500])
    assert short_t is not None and np.array_equal(short_y, y[:500])


def test_force_axis_from_zero_fits_small_forces():
    # the instant markers sit at y = 1 in axes units and must not stretch a 0.2 N axis to 1 N
    fig, ax = plt.subplots()
    try:
        ax.plot([0.0, 1.0, 2.0], [0.1, 0.2, np.nan])
        _mark_instants(ax, np.array([0.0, 2.0]))
        _finish_time_axes(ax, np.array([0.0, 1.0, 2.0]))
        assert ax.get_ylim() == pytest.approx((0.0, 0.212))
        assert ax.get_xlim() == pytest.approx((-0.5, 2.5))
    finally:
        plt.close(fig)


def test_convex_hull():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.5, 0.0]], float)
    hull = _convex_hull(square)
    assert len(hull) == 4 and {tuple(p) for p in hull} == {(0, 0), (1, 0), (1, 1), (0, 1)}
    assert len(_convex_hull(np.array([[0, 0], [1, 1], [2, 2]], float))) == 2   # collinear: a segment


@pytest.mark.parametrize("kwargs, pattern, fix", [
    ({"method": "two-finger"}, "method two-finger is not in the results", "vl, yn, ifdt"),
    ({"contacts": [1, 7]}, "contact 7 is not in the results", "1, 2, 3"),
    ({"start": 100.0}, "no samples between 100 s and end", "0 s to 3.98"),
    ({"start": 2.0, "end": 1.0}, "no samples between 2 s and 1 s", "start <= end"),
])
def test_plot_results_errors(results_file: Path, tmp_path: Path, kwargs: dict, pattern: str, fix: str):
    with pytest.raises(OutputError, match=pattern) as err:
        plot_results(results_file, tmp_path / "x.png", **kwargs)
    assert err.value.source == str(results_file)
    assert fix in err.value.fix
    assert not (tmp_path / "x.png").exists() and plt.get_fignums() == []


def test_unsupported_suffix_and_missing_folder(results_file: Path, tmp_path: Path):
    with pytest.raises(OutputError, match="suffix '.jpg'") as err:
        plot_results(results_file, tmp_path / "x.jpg")
    assert ".png" in err.value.fix and err.value.source == str(tmp_path / "x.jpg")
    with pytest.raises(OutputError, match="suffix"):
        plot_compare(results_file, tmp_path / "x")
    with pytest.raises(OutputError, match="output folder does not exist"):
        plot_results(results_file, tmp_path / "nowhere" / "x.png")


def test_plot_compare_unknown_method(results_file: Path, tmp_path: Path):
    with pytest.raises(OutputError, match="method two-finger is not in the results") as err:
        plot_compare(results_file, tmp_path / "x.png", methods=["vl", "two-finger"])
    assert "vl, yn, ifdt" in err.value.fix
