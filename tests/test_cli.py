"""The `ifdt` command on the bundled sample logs and on simulated ones, end to end."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ifdt_cli.cli import app
from ifdt_cli.grasp import grasp_matrix
from ifdt_cli.results import read_results

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
LOGS = sorted(SAMPLES.glob("*.mcap")) + sorted(SAMPLES.glob("*.csv"))
runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def copies(tmp_path_factory) -> Path:
    """The sample logs with their sidecars in a scratch folder (results are written beside them)."""
    folder = tmp_path_factory.mktemp("logs")
    for path in SAMPLES.iterdir():
        if path.suffix in (".mcap", ".csv", ".yaml"):
            shutil.copy(path, folder / path.name)
    return folder


def test_sample_logs_are_there():
    assert {p.suffix for p in LOGS} == {".mcap", ".csv"} and len(LOGS) >= 4


@pytest.mark.parametrize("name", [p.name for p in LOGS])
def test_decompose_each_sample_log_with_no_other_argument(copies, name):
    result = invoke("decompose", copies / name, "--no-progress")
    assert result.exit_code == 0, result.output
    out = copies / f"{Path(name).stem}.ifdt.parquet"
    frame, meta = read_results(out)
    samples = frame["sample"].nunique()
    assert f"{samples} samples" in result.output
    assert len(frame) == samples * frame["contact"].nunique()          # every sample has its rows
    assert set(frame.status) <= {"ok", "missing"}
    ok = frame[frame.status == "ok"]
    # every ok row is feasible: W f_c = 0 per sample, and the bounding constraint per contact
    for _, rows in list(ok.groupby("sample"))[::25]:
        r = rows[["r_x", "r_y", "r_z"]].to_numpy()
        fc = rows[["fc_x", "fc_y", "fc_z"]].to_numpy()
        f = rows[["f_x", "f_y", "f_z"]].to_numpy()
        scale = np.abs(f).max()
        assert np.abs(grasp_matrix(r) @ fc.ravel()).max() <= 1e-9 * scale
        assert np.all(np.sum(fc * fc, 1) - np.sum(f * fc, 1) <= 1e-9 * scale**2)
    assert json.loads(meta["ifdt.source"])["name"] == name
    assert "pads" in meta["ifdt.layout"] and json.loads(meta["ifdt.settings"])["method"] == "ifdt"


def test_decompose_schema_and_options(copies, tmp_path):
    out = tmp_path / "vl.parquet"
    result = invoke("decompose", copies / "tripod_fast.mcap", "--method", "vl", "-o", out,
                    "--rate", "150", "--layout", "tripod-120", "--no-progress")
    assert result.exit_code == 0, result.output
    frame, _ = read_results(out)
    expected = ["sample", "t", "t_ns", "method", "contact", "r_x", "r_y", "r_z", "f_x", "f_y", "f_z",
                "fc_x", "fc_y", "fc_z", "fm_x", "fm_y", "fm_z", "status", "objective", "bound_violation",
                "iterations", "solve_us"]
    assert list(frame.columns[: len(expected)]) == expected
    assert frame["sample"].dtype == np.int64 and frame["t_ns"].dtype == np.int64
    t = frame.groupby("sample").t.first().to_numpy()
    np.testing.assert_allclose(np.diff(t), 1 / 150, rtol=1e-6)             # --rate resampled
    assert set(frame.method) == {"vl"}


def test_decompose_ipopt_matches_batch(copies, tmp_path):
    runs = {}
    for solver in ("batch", "ipopt"):
        out = tmp_path / f"{solver}.parquet"
        assert invoke("decompose", copies / "tripod_slow_ros2.mcap", "--solver", solver, "-o", out,
                      "--no-progress").exit_code == 0
        runs[solver] = read_results(out)[0].groupby("sample").first()
    both = runs["batch"].certified & runs["ipopt"].certified
    assert both.mean() > 0.99
    np.testing.assert_allclose(runs["batch"].objective[both], runs["ipopt"].objective[both], rtol=1e-8)


def test_compare_prints_table_and_writes_file(copies, tmp_path):
    result = invoke("compare", copies / "tripod_fast.mcap", "-o", tmp_path, "--no-progress")
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    header = next(line for line in lines if line.startswith("method"))
    assert "decomposed" in header and "virtual" in header and "us/sample" in header
    rows = {line.split()[0]: line for line in lines if line.split() and line.split()[0] in ("vl", "yn", "ifdt")}
    assert set(rows) == {"vl", "yn", "ifdt"}
    frame, _ = read_results(tmp_path / "tripod_fast.compare.parquet")
    assert set(frame.method) == {"vl", "yn", "ifdt"}
    assert (tmp_path / "tripod_fast.compare.png").stat().st_size > 10_000
    as_json = json.loads(invoke("compare", copies / "tripod_fast.mcap", "-o", tmp_path, "--format", "json",
                                "--no-plot", "--methods", "vl,ifdt", "--no-progress").stdout)
    by_method = {row["method"]: row for row in as_json}
    assert by_method["vl"]["virtual"] > 0.5 and by_method["ifdt"]["virtual"] == 0.0


def test_compare_unknown_method_lists_known(copies):
    result = invoke("compare", copies / "dyad.mcap", "--methods", "vl,nope")
    assert result.exit_code == 2
    assert "unknown method 'nope'" in result.stderr and "ifdt" in result.stderr


def test_info_layouts_simulate_plot(tmp_path, copies):
    info = invoke("info", copies / "dyad.mcap")
    assert info.exit_code == 0 and "/pad4/force" in info.output and "dyad-120-60-120-60" in info.output
    layouts = invoke("layouts")
    assert "tripod-120" in layouts.output and "dyad-120-60-120-60" in layouts.output
    log = tmp_path / "sim.mcap"
    sim = invoke("simulate", "--layout", "dyad-120-60-120-60", "--duration", "0.5", "--rate", "200",
                 "--mass", "10", "-o", log, "--encoding", "ros2")
    assert sim.exit_code == 0, sim.output
    assert invoke("decompose", log, "--no-progress").exit_code == 0
    plot = invoke("plot", tmp_path / "sim.ifdt.parquet", "-o", tmp_path / "sim.svg", "--contacts", "1,3")
    assert plot.exit_code == 0 and (tmp_path / "sim.svg").read_text().lstrip().startswith("<?xml")


def test_one_sample_log_is_valid(tmp_path):
    log = tmp_path / "one.csv"
    log.write_text("t,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz,pad3_fx,pad3_fy,pad3_fz\n"
                   "0.0,0,0,2,0,0,2,0.5,0,2\n")
    result = invoke("decompose", log, "--layout", "tripod-120", "--no-progress")
    assert result.exit_code == 0, result.output
    frame, _ = read_results(tmp_path / "one.ifdt.parquet")
    assert len(frame) == 3 and frame.status.eq("ok").all() and frame.certified.all()


def test_help_reads_well():
    for command in ("decompose", "compare", "plot", "info", "simulate", "layouts"):
        result = invoke(command, "--help")
        assert result.exit_code == 0 and "Usage" in result.output
