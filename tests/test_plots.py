"""Figures (ifdt_cli/plots.py): files of every format are written and valid, the input table is
left alone, display thinning keeps extremes and gaps, and bad requests raise OutputError.

Forces are synthetic [N, object frame]: a squeeze along the inward normals plus a resultant
that turns clockwise once per 2 s, shared among the pads that face it, with samples set to NaN
to get ``missing`` rows; on the tripod, Yoshikawa-Nagai finds the empty set for part of them.
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from pathlib import Path

import matplotlib
import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from ifdt_cli.errors import OutputError
from ifdt_cli.layout import Layout, layout_to_yaml, parse_layout
from ifdt_cli.methods import decompose
from ifdt_cli.pipeline import method_options
from ifdt_cli.plots import compare_figure, decimate, plot_compare, plot_results, results_figure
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


def table_of(layout: Layout, forces: np.ndarray, methods: tuple[str, ...] = ("vl",)) -> pd.DataFrame:
    """The results table of these methods on forces (S, N, dims) [N], sampled at RATE_HZ."""
    t_ns = (np.arange(len(forces)) * 1e9 / RATE_HZ).astype(np.int64) + 1_700_000_000_000_000_000
    frames = [to_frame(decompose(forces, layout.contact_positions, m, **method_options(m, layout)),
                       t_ns, layout.pad_ids, layout.contact_positions) for m in methods]
    return pd.concat(frames, ignore_index=True)


def results_table(layout: Layout, methods: tuple[str, ...]) -> pd.DataFrame:
    return table_of(layout, synthetic_forces(layout), methods)


PLANAR_ROW = """
name: planar-row
object: {shape: custom}
dims: 2
pads:
  - {id: 1, position_m: [0.02, 0.0], normal: [0, 1]}
  - {id: 2, position_m: [0.0, 0.0], normal: [0, -1]}
  - {id: 3, position_m: [-0.02, 0.0], normal: [0, 1]}
"""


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
    # the column title of each method counts what it left out
    titles = [ax.get_title().replace("\n", " ") for ax in compare_figure(table, layout=tripod).axes if ax.get_title()]
    missing = GAP.stop - GAP.start
    assert titles == [f"Virtual Linkage (vl) {missing} missing of {SAMPLES} samples",
                      f"Yoshikawa-Nagai (yn) {empty} empty, {missing} missing of {SAMPLES} samples",
                      f"IFDT (ifdt) {missing} missing of {SAMPLES} samples"]
    complete = table[~table["sample"].between(GAP.start, GAP.stop - 1)]
    titles = [ax.get_title() for ax in compare_figure(complete, methods=["ifdt"]).axes if ax.get_title()]
    assert titles == [f"IFDT (ifdt)\nall {SAMPLES - missing} samples decomposed"]


def test_input_table_is_not_modified(table: pd.DataFrame, tmp_path: Path):
    before = table.copy(deep=True)
    plot_results(table, tmp_path / "a.png", method="yn", contacts=[3, 1], start=0.2, end=3.5)
    plot_compare(table, tmp_path / "b.png")
    pd.testing.assert_frame_equal(table, before)


def test_table_without_layout_and_planar_custom_layout(tmp_path: Path, dyad: Layout):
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
    assert_png(plot_results(frame, tmp_path / "planar.png", layout=planar))
    # the outline of a custom shape is the pads' convex hull
    outline = [p for ax in results_figure(frame, layout=planar).axes for p in ax.patches if isinstance(p, Polygon)]
    assert len(outline) == 1
    corners = {tuple(np.round(v, 6)) for v in outline[0].get_xy()}
    assert corners == {(0.02, 0.0), (0.0, 0.03), (-0.02, 0.0)}
    # pads in a row enclose nothing: the outline is the segment between the outer ones
    row = parse_layout(PLANAR_ROW)
    frame = to_frame(decompose(synthetic_forces(row), row.contact_positions, "vl"),
                     np.arange(SAMPLES) * 10_000_000, row.pad_ids, row.contact_positions)
    axes = results_figure(frame, layout=row).axes
    assert not any(isinstance(p, Polygon) for ax in axes for p in ax.patches)
    segment = [line.get_xydata() for line in axes[0].get_lines() if len(line.get_xydata()) == 2]
    assert any({tuple(np.round(v, 6)) for v in xy} == {(-0.02, 0.0), (0.02, 0.0)} for xy in segment)


def test_one_sample_log(tripod: Layout, table: pd.DataFrame, tmp_path: Path):
    one = table[table["sample"] == 0]
    assert_png(plot_results(one, tmp_path / "one.png"))


def heading(figure) -> str:
    """The text in the key beside the top view: what the figure shows."""
    return next(t.get_text() for ax in figure.axes for t in ax.texts if "pads," in t.get_text())


def test_default_method_is_ifdt_else_first_and_title(table: pd.DataFrame):
    assert heading(results_figure(table)).startswith("IFDT (ifdt): results table")
    without = table[table["method"] != "ifdt"]
    assert heading(results_figure(without, title="trial 7")).startswith("Virtual Linkage (vl): trial 7")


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


def test_force_axis_from_zero_fits_small_forces(tripod: Layout):
    # the instant markers sit at y = 1 in axes units and must not stretch a 0.2 N axis to 1 N
    small = table_of(tripod, synthetic_forces(tripod)[:3] * 0.0 + np.array([0.1, 0.0, 0.0]))
    figure = results_figure(small, contacts=[1])
    panel = figure.axes[2]                       # top view, key, then the time panel of pad 1
    measured = max(float(np.nanmax(line.get_ydata())) for line in panel.get_lines()
                   if line.get_transform() == panel.transData)
    assert measured == pytest.approx(0.1)
    assert panel.get_ylim() == pytest.approx((0.0, 0.106))
    step = 1 / RATE_HZ
    assert panel.get_xlim() == pytest.approx((-0.5 * step, 2.5 * step))


def test_no_pyplot_and_no_backend_switch(table: pd.DataFrame):
    backend = matplotlib.get_backend()
    figure = results_figure(table)
    assert isinstance(figure, Figure) and plt.get_fignums() == []
    assert matplotlib.get_backend() == backend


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
