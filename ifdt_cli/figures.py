"""The drawing of the figures of :mod:`ifdt_cli.plots` (import them from there: it arranges
matplotlib's folders before matplotlib is imported here).

Both figures read a results table (docs/design.md, section 7), never modify it, and return a
:class:`matplotlib.figure.Figure` (no pyplot, no backend switch: safe in a notebook or a GUI).
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.gridspec import SubplotSpec
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from .atomic import check_folder, replaced_atomically
from .colours import MEASURED_COLOUR
from .errors import OutputError
from .figure_data import (
    Geometry,
    Series,
    decimate,
    load_table,
    pick_contacts,
    pick_method,
    pick_methods,
    series_of,
    time_window,
)
from .layout import Layout
from .methods.base import EMPTY, FAILED, MISSING
from .methods.vl import LINKAGE_NOTE
from .plot_torques import draw_torques, has_torque, torque_handle

# --- The house style, defined once -------------------------------------------------------------
#: figure width [in]: a double column of a two-column paper; fonts stay readable at half of it
WIDTH_IN = 7.0
#: height of the top row (object seen from above) and of one time panel [in]
TOP_IN, PANEL_IN, COMPARE_PANEL_IN = 2.3, 1.05, 1.55
DPI = 200
STYLE: dict[str, object] = {
    "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "xtick.labelsize": 7,
    "ytick.labelsize": 7, "legend.fontsize": 7, "legend.title_fontsize": 7.5,
    "axes.linewidth": 0.6, "lines.linewidth": 1.0, "patch.linewidth": 0.6,
    "xtick.major.width": 0.6, "ytick.major.width": 0.6, "xtick.major.size": 2.5,
    "ytick.major.size": 2.5, "axes.spines.top": False, "axes.spines.right": False,
    "axes.grid": True, "grid.color": "#d9d9d9", "grid.linewidth": 0.4,
    "legend.frameon": False, "mathtext.fontset": "dejavusans",
    "savefig.dpi": DPI, "savefig.bbox": "tight", "savefig.pad_inches": 0.03,
    # a fixed salt and no dates keep SVG/PDF output byte-stable, so regenerated docs diff cleanly
    "svg.hashsalt": "ifdt", "svg.fonttype": "path",
}
#: shade and legend text of each status that is not ``ok``
STATUS_STYLE = {EMPTY: ("#f0b44c", "empty set"), FAILED: ("#d7263d", "solver failed"),
                MISSING: ("#9e9e9e", "input missing")}
STATUS_ALPHA = 0.28
#: height of the solid status strip at the bottom of a time panel [axes fraction]
RUG_HEIGHT = 0.05
METHOD_NAMES = {"ifdt": "IFDT", "vl": "Virtual Linkage", "yn": "Yoshikawa-Nagai",
                "two-finger": "two-finger"}
#: instants at which the IF vectors are drawn in the top view
N_INSTANTS = 8
FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}
_SAVE_METADATA = {"png": {"Software": "ifdt"}, "pdf": {"Creator": "ifdt", "CreationDate": None},
                  "svg": {"Creator": "ifdt", "Date": None}}
#: dash pattern of |f_c| where it shares a panel with |f_m| (on/off lengths [pt])
FC_DASH = (0, (3.5, 1.5))
LABEL_F, LABEL_FM, LABEL_FC = r"$|f|$ measured", r"$|f_m|$ manipulating", r"$|f_c|$ compensating"


# --- Public API --------------------------------------------------------------------------------
def plot_results(results: str | Path | pd.DataFrame, output: str | Path, **options: Any) -> Path:
    """Write :func:`results_figure` (same options) to output (.png, .pdf or .svg); returns it.

    Raises OutputError for an unsupported suffix or a missing folder before any drawing."""
    target, fmt = _check_output(output)
    return _save(results_figure(results, **options), target, fmt)


def plot_compare(results: str | Path | pd.DataFrame, output: str | Path, **options: Any) -> Path:
    """Write :func:`compare_figure` (same options) to output (.png, .pdf or .svg); returns it."""
    target, fmt = _check_output(output)
    return _save(compare_figure(results, **options), target, fmt)


def results_figure(results: str | Path | pd.DataFrame, *, method: str | None = None,
                   contacts: list[int] | None = None, start: float | None = None,
                   end: float | None = None, layout: Layout | None = None,
                   title: str | None = None) -> Figure:
    """Figure of one method's decomposition.

    results: a results Parquet file or its table (docs/design.md, section 7).
    method: which method to show (default ``ifdt`` if present, else the file's first).
    contacts: pad ids to show (default all). start, end: time window [s] on the ``t`` column.
    layout: the sensor layout for the top view (default: the file's ``ifdt.layout`` metadata,
    else the pads' r_x, r_y columns). title: what the heading calls the data (default: the
    log's name from the file's metadata, else the file's name, else the layout's name).
    Raises OutputError for an unknown method or contact or an empty window.
    """
    data = load_table(results, layout, title)
    name = pick_method(data, method)
    rows = data.frame[data.frame["method"] == name]
    shown = pick_contacts(data, contacts)
    rows = time_window(rows[rows["contact"].isin(shown)], start, end, data.source)
    series = series_of(rows, name, shown)
    colours = [data.colour(c) for c in shown]

    with matplotlib.rc_context(STYLE):
        fig = _new_figure(TOP_IN + PANEL_IN * len(shown) + 0.35)
        grid = fig.add_gridspec(len(shown) + 1, 1, height_ratios=[TOP_IN] + [PANEL_IN] * len(shown))
        ax_map, ax_key = _top_row(grid[0])
        good = series.ok if np.any(series.ok) else series.measured
        instants = _draw_object(ax_map, data.geometry(shown), series.f, good, colours)

        first = None
        for k, contact in enumerate(shown):
            ax = fig.add_subplot(grid[k + 1], sharex=first, sharey=first)
            first = first or ax
            _shade_status(ax, series.t, series.status)
            mag = series.magnitudes(k)
            _line(ax, series.t, mag["f"], color=MEASURED_COLOUR, lw=0.8)
            _line(ax, series.t, mag["fm"], color=colours[k])
            _line(ax, series.t, mag["fc"], color=colours[k], ls=FC_DASH)
            ax.set_ylabel(f"pad {contact}\nforce [N]", color=colours[k])
            if has_torque(series.tau, k):
                draw_torques(ax, series.t, series.tau, series.taum, series.tauc, k, colours[k], MEASURED_COLOUR)
            if k < len(shown) - 1:
                ax.tick_params(labelbottom=False)
        _mark_instants(first, series.t[instants])
        _mark_events(ax, series)
        _finish_time_axes(first, series.t)
        ax.set_xlabel("t [s]")

        handles = [Line2D([], [], color=MEASURED_COLOUR, lw=0.8, label=LABEL_F),
                   Line2D([], [], color="0.15", label=LABEL_FM),
                   Line2D([], [], color="0.15", ls=FC_DASH, label=LABEL_FC)]
        handles += [torque_handle()] if any(has_torque(series.tau, k) for k in range(len(shown))) else []
        handles += _status_handles(series.status, counted=True)
        handles += _event_handles(series)
        heading = (f"{METHOD_NAMES.get(name, name)} ({name}): {data.title}\n"
                   f"{len(shown)} pads, {_samples_text(series)}")
        _draw_key(ax_key, handles, heading, len(instants))
    return fig


def compare_figure(results: str | Path | pd.DataFrame, *, methods: list[str] | None = None,
                   layout: Layout | None = None, title: str | None = None) -> Figure:
    """Methods side by side (like the paper's Figs. 8 and 9).

    One column per method, rows |f_m| and |f_c| [N] of every contact over t [s], one colour per
    contact in every panel and one y scale per row. Samples a method did not decompose (empty,
    failed, missing) are gaps, shaded, and counted in the column title. A top row shows the
    object from above with the measured IFs. methods: which and in what order (default: all in
    the file, in the paper's order vl, yn, ifdt). layout, title: as for :func:`results_figure`.
    Raises OutputError for an unknown method.
    """
    data = load_table(results, layout, title)
    names = pick_methods(data, methods)
    shown = data.contacts
    columns = [series_of(data.frame[data.frame["method"] == name], name, shown) for name in names]
    colours = [data.colour(c) for c in shown]
    height = TOP_IN + 2 * COMPARE_PANEL_IN + 0.6

    with matplotlib.rc_context(STYLE):
        fig = _new_figure(height)
        grid = fig.add_gridspec(3, len(names), height_ratios=[TOP_IN] + [COMPARE_PANEL_IN] * 2)
        ax_map, ax_key = _top_row(grid[0, :])
        # the IFs are measured, the same for every method: draw them where all pads read
        instants = _draw_object(ax_map, data.geometry(shown), columns[0].f, columns[0].measured,
                                colours)

        rows: list[list[Axes]] = [[], []]
        for j, series in enumerate(columns):
            for i, (key, label) in enumerate((("fm", LABEL_FM), ("fc", LABEL_FC))):
                share_y = rows[i][0] if rows[i] else None
                share_x = rows[0][0] if rows[0] else None
                ax = fig.add_subplot(grid[i + 1, j], sharex=share_x, sharey=share_y)
                rows[i].append(ax)
                _shade_status(ax, series.t, series.status)
                for k in range(len(shown)):
                    _line(ax, series.t, series.magnitudes(k)[key], color=colours[k])
                if j == 0:
                    ax.set_ylabel(f"{label}\n[N]")
                else:
                    ax.tick_params(labelleft=False)
                if i == 0:
                    ax.tick_params(labelbottom=False)
                    ax.set_title(f"{METHOD_NAMES.get(series.method, series.method)} ({series.method})\n"
                                 + _gap_note(series.status, len(names)))
                else:
                    ax.set_xlabel("t [s]")
                if not np.any(series.ok):
                    ax.text(0.5, 0.5, "no decomposition", transform=ax.transAxes, ha="center",
                            va="center", color="0.35")
                if i == 0 and _linkage_singular(data.frame, series.method):
                    _linkage_note(ax, len(names))
        # after every column is drawn: one y scale per row must fit all methods
        for row in rows:
            _finish_time_axes(row[0], columns[0].t)
        for ax in rows[0]:
            _mark_instants(ax, columns[0].t[instants])

        handles = [Line2D([], [], color=colours[k], label=f"pad {c}") for k, c in enumerate(shown)]
        # counts differ per method: they are in the column titles, the key only names the shades
        handles += _status_handles(np.concatenate([s.status for s in columns]), counted=False)
        heading = f"{data.title}\n{len(shown)} pads, {_samples_text(columns[0])}"
        _draw_key(ax_key, handles, heading, len(instants), ncol=2)
    return fig


# --- Drawing -----------------------------------------------------------------------------------
def _new_figure(height_in: float) -> Figure:
    """A figure of the house width, made while STYLE is in effect (the caller's rc_context:
    artists read the style when created, and the global rcParams stay untouched). A plain
    Figure: no pyplot registry to close it in, no backend chosen until it is saved."""
    return Figure(figsize=(WIDTH_IN, height_in), layout="constrained")


def _top_row(spec: SubplotSpec) -> tuple[Axes, Axes]:
    """The top row: the object seen from above on the left, the key on the right."""
    ax_map, ax_key = spec.subgridspec(1, 2, width_ratios=[1.0, 1.25]).subplots()
    return ax_map, ax_key


def _line(ax: Axes, t: np.ndarray, y: np.ndarray, **style: object) -> None:
    """One line, thinned for display; a single sample is drawn as a dot so it stays visible."""
    x, v = decimate(t, y)
    ax.plot(x, v, marker="." if x.size == 1 else None, **style)


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last index of every run of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1


def _shade_status(ax: Axes, t: np.ndarray, status: np.ndarray) -> None:
    """Mark the samples of every non-ok status, one colour each: a light shade over the full
    panel height and a solid strip along the bottom edge, which keeps single samples visible.

    Each sample covers half a sampling period either side, and every run at least 1/250 of the
    time span (two pixels of a narrow panel); runs closer than that are merged, which
    changes nothing visible but bounds the number of rectangles.
    """
    if t.size == 0:
        return
    step = np.diff(t)
    half = 0.5 * float(np.median(step)) if step.size else 0.5
    least = (float(np.ptp(t)) or 1.0) / 250
    for name, (colour, _) in STATUS_STYLE.items():
        first, last = _runs(status == name)
        if first.size == 0:
            continue
        middle, width = 0.5 * (t[first] + t[last]), np.maximum(t[last] - t[first] + 2 * half, least)
        lo, hi = middle - 0.5 * width, middle + 0.5 * width
        joined = np.concatenate([[True], lo[1:] - hi[:-1] > least])
        starts = np.flatnonzero(joined)
        spans = list(zip(lo[joined], np.maximum.reduceat(hi, starts) - lo[joined]))
        ax.broken_barh(spans, (0, 1), transform=ax.get_xaxis_transform(), facecolor=colour,
                       alpha=STATUS_ALPHA, linewidth=0, zorder=0)
        ax.broken_barh(spans, (0, RUG_HEIGHT), transform=ax.get_xaxis_transform(), facecolor=colour,
                       linewidth=0, zorder=1)


def _finish_time_axes(ax: Axes, t: np.ndarray) -> None:
    """Shared limits: the whole window in x, forces from 0 N in y."""
    lo, hi = float(np.nanmin(t)), float(np.nanmax(t))
    pad = 0.5 * (hi - lo) / max(t.size - 1, 1) if hi > lo else 0.5
    ax.set_xlim(lo - pad, hi + pad)
    # data lines of every panel sharing this y axis; markers placed in axes units do not count
    lines = [line for other in ax.get_shared_y_axes().get_siblings(ax) for line in other.get_lines()
             if line.get_transform() == other.transData and np.any(np.isfinite(line.get_ydata()))]
    top = max((float(np.nanmax(line.get_ydata())) for line in lines), default=0.0)
    ax.set_ylim(0.0, 1.06 * top if top > 0 else 1.0)


def _mark_instants(ax: Axes, times: np.ndarray) -> None:
    """Small triangles on the top edge where the top view draws the IFs, faded like the arrows."""
    for time, alpha in zip(times, _fades(times.size)):
        ax.plot([time], [1.0], marker="v", ms=4, color="0.2", alpha=alpha, clip_on=False,
                transform=ax.get_xaxis_transform(), zorder=5)


#: markers on the time axis: where the optimum changed basin, and where a certificate did not close
EVENT_STYLE = {"switch": ("|", "#7b2d8e", "basin switch"), "uncertified": ("x", "#d7263d", "not certified")}


def _mark_events(ax: Axes, series: Series) -> None:
    """Basin switches and uncertified samples as markers on the bottom edge of the last panel."""
    for name, (marker, colour, _) in EVENT_STYLE.items():
        times = series.t[getattr(series, name)]
        if times.size:
            ax.plot(times, np.zeros(times.size), ls="none", marker=marker, ms=6, mew=1.2, color=colour,
                    clip_on=False, transform=ax.get_xaxis_transform(), zorder=6)


def _event_handles(series: Series) -> list[Line2D]:
    """Key entries for the markers, with their counts (only those that occur)."""
    handles = []
    for name, (marker, colour, label) in EVENT_STYLE.items():
        count = int(np.sum(getattr(series, name)))
        if count:
            handles.append(Line2D([], [], ls="none", marker=marker, ms=6, mew=1.2, color=colour,
                                  label=f"{label} ({count})"))
    return handles


def _fades(count: int) -> np.ndarray:
    """Opacity per instant: early ones faint, the last one solid."""
    return np.linspace(0.25, 1.0, count) if count > 1 else np.ones(count)


def _draw_object(ax: Axes, geometry: Geometry, forces: np.ndarray, usable: np.ndarray,
                 colours: list[str]) -> np.ndarray:
    """The object from above, pads marked and numbered, and the IFs (x-y parts) at up to
    N_INSTANTS evenly spaced usable samples, each arrow ending at its pad (the finger pushes
    there), faded by time; a scale bar in N. Returns the sample indices drawn."""
    size = geometry.size
    centre = geometry.centre
    if geometry.radius is not None:
        ax.add_patch(Circle(centre, geometry.radius, facecolor="#f2f2f2", edgecolor="0.35", lw=0.8))
    elif len(geometry.outline) >= 3:
        ax.add_patch(Polygon(geometry.outline, closed=True, facecolor="#f2f2f2", edgecolor="0.35", lw=0.8))
    else:
        ax.plot(*geometry.outline.T, color="0.35", lw=0.8)
    # a small object frame at the centre: the reader needs x and y to relate vectors to the data
    for direction, name in (((1, 0), "x"), ((0, 1), "y")):
        tip = centre + 0.28 * size * np.array(direction)
        ax.annotate("", xy=tip, xytext=centre, arrowprops={"arrowstyle": "-|>", "color": "0.55",
                                                           "lw": 0.6, "shrinkA": 0, "shrinkB": 0})
        ax.text(*(centre + 0.36 * size * np.array(direction)), name, color="0.45", fontsize=6,
                ha="center", va="center")

    candidates = np.flatnonzero(usable)
    count = min(N_INSTANTS, candidates.size)
    picked = candidates[np.unique(np.round(np.linspace(0, candidates.size - 1, count)).astype(int))] \
        if count else candidates
    vectors = np.nan_to_num(forces[picked][:, :, :2])                    # (K, N, 2) [N]
    longest = float(np.max(np.linalg.norm(vectors, axis=2), initial=0.0))
    metres_per_newton = 1.1 * size / longest if longest > 0 else 0.0
    reach = [geometry.positions, centre[None] + size * np.array([[-1, -1], [1, 1]])]
    if picked.size and longest > 0:
        tails = geometry.positions[None] - metres_per_newton * vectors
        rgba = np.array([[to_rgba(c, a) for c in colours] for a in _fades(picked.size)])
        ax.quiver(tails[..., 0].ravel(), tails[..., 1].ravel(),
                  (metres_per_newton * vectors[..., 0]).ravel(), (metres_per_newton * vectors[..., 1]).ravel(),
                  color=rgba.reshape(-1, 4), angles="xy", scale_units="xy", scale=1, width=0.007,
                  headwidth=4.0, headlength=5.0, headaxislength=4.5, zorder=5)
        reach.append(tails.reshape(-1, 2))
    ax.scatter(*geometry.positions.T, s=14, c=colours, edgecolors="black", linewidths=0.6, zorder=4)
    for (x, y), colour, contact in zip(geometry.positions, colours, geometry.ids):
        # the number goes inside the outline: the arrows arrive from outside
        inward = centre - (x, y)
        length = np.linalg.norm(inward)
        inward = inward / length if length > 1e-12 else np.array([0.0, -1.0])
        ax.text(x + 0.22 * size * inward[0], y + 0.22 * size * inward[1], str(contact), color=colour,
                fontsize=7, fontweight="bold", ha="center", va="center", zorder=4)

    points = np.concatenate(reach)
    lo, hi = points.min(axis=0), points.max(axis=0)
    margin = 0.12 * size
    ax.set_xlim(lo[0] - margin, hi[0] + margin)
    # room below for the scale bar, so it never sits on an arrow
    ax.set_ylim(lo[1] - margin - 0.45 * size, hi[1] + margin)
    ax.set_aspect("equal")
    ax.set_axis_off()
    if metres_per_newton > 0:
        value = _nice(0.5 * longest)
        ax.add_artist(AnchoredSizeBar(ax.transData, value * metres_per_newton, f"{value:g} N",
                                      loc="lower center", frameon=False, size_vertical=0,
                                      pad=0.1, borderpad=0.2, sep=2,
                                      fontproperties={"size": 7}))
    return picked


def _nice(value: float) -> float:
    """The largest 1, 2 or 5 times a power of ten not above value (value > 0)."""
    exponent = np.floor(np.log10(value))
    for mantissa in (5.0, 2.0, 1.0):
        if mantissa * 10**exponent <= value:
            return float(mantissa * 10**exponent)
    return float(10**exponent)


def _draw_key(ax: Axes, handles: list, heading: str, instants: int, ncol: int = 1) -> None:
    """The legend area beside the top view: what is shown, the legend and how to read the arrows."""
    ax.set_axis_off()
    ax.text(0.0, 1.0, heading, transform=ax.transAxes, ha="left", va="top", fontsize=8)
    ax.legend(handles=handles, loc="center left", bbox_to_anchor=(0.0, 0.48), ncol=ncol,
              handlelength=2.2, borderaxespad=0.0, columnspacing=1.2)
    when = f"{instants} instants\n(\u25bc on the time axis, faint = early)" if instants > 1 else \
        "one instant\n(\u25bc on the time axis)"
    note = f"Top view: measured IFs $f_i$ (x-y part) at {when}; arrows end at the pads."
    ax.text(0.0, 0.0, note if instants else "Top view: no sample with readings at every pad.",
            transform=ax.transAxes, ha="left", va="bottom", fontsize=7, color="0.3")


def _status_counts(status: np.ndarray) -> dict[str, int]:
    return {s: int(np.sum(status == s)) for s in STATUS_STYLE if np.any(status == s)}


def _status_handles(status: np.ndarray, counted: bool) -> list[Patch]:
    """Legend entries for the non-ok statuses present, with their sample counts if counted."""
    return [Patch(facecolor=STATUS_STYLE[s][0], alpha=STATUS_ALPHA,
                  label=f"{STATUS_STYLE[s][1]}: {n} of {status.size} samples" if counted else STATUS_STYLE[s][1])
            for s, n in _status_counts(status).items()]


def _gap_note(status: np.ndarray, columns: int) -> str:
    """Column title: how many samples this method left without a decomposition, wrapped to
    the column's width (about 4.6 pt per character at 8 pt)."""
    counts = _status_counts(status)
    if not counts:
        note = f"all {status.size} samples decomposed"
    else:
        note = ", ".join(f"{n} {s}" for s, n in counts.items()) + f" of {status.size} samples"
    return textwrap.fill(note, width=max(16, int(WIDTH_IN * 72 / columns / 4.6)))


def _linkage_singular(frame: pd.DataFrame, method: str) -> bool:
    """Whether the file marks this method's rows vl_linkage_singular (vl on a singular layout)."""
    if "vl_linkage_singular" not in frame:
        return False
    flags = frame.loc[frame["method"] == method, "vl_linkage_singular"]
    return bool(flags.fillna(False).astype(bool).any())


def _linkage_note(ax: Axes, columns: int) -> None:
    """LINKAGE_NOTE in the top corner of a panel, wrapped to its width (~3.4 pt per character
    at 6 pt), on a light box so that the lines behind it stay visible."""
    text = textwrap.fill(LINKAGE_NOTE.replace("\n", " "), width=max(20, int(WIDTH_IN * 72 / columns / 3.4)))
    ax.text(0.03, 0.96, text, transform=ax.transAxes, ha="left", va="top", fontsize=6, color="0.15",
            bbox={"facecolor": "white", "alpha": 0.75, "edgecolor": "0.6", "linewidth": 0.5}, zorder=5)


def _samples_text(series: Series) -> str:
    lo, hi = float(np.nanmin(series.t)), float(np.nanmax(series.t))
    if series.t.size == 1:
        return f"1 sample at t = {lo:.3g} s"
    return f"{series.t.size} samples, t = {lo:.3g} to {hi:.3g} s"


# --- Writing -----------------------------------------------------------------------------------
def _check_output(output: str | Path) -> tuple[Path, str]:
    """The target and its format; OutputError before any work for a bad suffix or folder."""
    path = Path(output)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise OutputError(f"cannot write a figure with suffix '{path.suffix}'", source=str(path),
                          fix=f"name the output with one of: {', '.join(FORMATS)}.")
    check_folder(path)
    return path, fmt


def _save(fig: Figure, path: Path, fmt: str) -> Path:
    """Save beside the target and rename, so a crash never leaves half a picture. In the house
    style: its savefig and SVG settings are read when saving."""
    with matplotlib.rc_context(STYLE), \
            replaced_atomically(path, "figure", fix="choose a writable output location.") as temp:
        fig.savefig(temp, format=fmt, metadata=_SAVE_METADATA[fmt])
    return path
