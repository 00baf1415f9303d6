"""Several methods on the same samples: the run of `ifdt compare` and its table.

:func:`run_compare` decomposes one log with each method and writes the results file (and the
figure); :func:`method_summary` gives a method's row of the comparison, :func:`compare_document`
the table in every form (:func:`ifdt_cli.tables.render`).

Per method: how many samples it decomposed, how often it produced virtual forces
(bound_violation > 1e-9 relative to the sample's largest |f_i|^2: a manipulating plus compensating
force that does more work than the measured force, eq. 6), the mean |f_c| and |f_m| per contact
[N] over the samples it decomposed, and its time per sample [us]. For vl also whether the
virtual-linkage grasp description of the layout is singular (``vl_linkage_singular``): eq. (4)
still gives its minimum-norm answer there, while the paper reports no VL solution. Where the
contacts transmit torques, also the mean |tau_c| and |tau_m| per contact [N m], and the virtual
test is in the wrench metric (docs/design.md, section 10).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from rich import box
from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from .errors import OutputError
from .foxglove_scene import WORLD_FRAME, require_foxglove
from .io import open_log
from .io.mcap_results import mcap_result_file
from .limits import MAX_CHUNK_BYTES
from .methods import Decomposition, get_method
from .methods.vl import LINKAGE_NOTE
from .model import Trial
from .pipeline import (
    CHUNK,
    Progress,
    check_options,
    decompose_trial,
    default_output,
    load_trial,
    provenance,
    recorded_options,
    refuse_clashes,
    result_batches,
    results_frame,
    wrench_settings,
)
from .results import Provenance, check_output, write_results
from .tables import Document

#: a bound violation larger than this fraction of the largest |f_i|^2 counts as a virtual force
VIRTUAL_RTOL = 1e-9


@dataclass(frozen=True)
class MethodSummary:
    """One method's row of the comparison table."""

    method: str
    samples: int
    decomposed: float            # share of samples with status ok
    empty: float                 # share with status empty
    virtual: float               # share of decomposed samples with virtual forces
    mean_cf: dict[int, float]    # per pad id [N]
    mean_mf: dict[int, float]    # per pad id [N]
    us_per_sample: float
    #: vl only: true when the diagnostic is true on every decomposed sample (geometry only, so
    #: it is all or none); None for the other methods and when vl decomposed no sample
    vl_linkage_singular: bool | None = None
    #: per pad id [N m], where the contacts transmit torques (else empty)
    mean_ct: dict[int, float] = field(default_factory=dict)
    mean_mt: dict[int, float] = field(default_factory=dict)


def method_summary(decomposition: Decomposition, pad_ids: list[int]) -> MethodSummary:
    """The comparison row of one method's decomposition."""
    d = decomposition
    ok = d.status == "ok"
    n_ok = int(ok.sum())
    squares = np.sum(d.forces**2, axis=2)
    if d.torques is not None:       # the check is in the wrench metric: so is its scale
        squares = squares + np.sum(d.torques**2, axis=2) / d.options["length_m"] ** 2
    peak = np.max(squares, axis=1)
    virtual = ok & (d.bound_violation > VIRTUAL_RTOL * np.maximum(peak, 1e-300))
    cf = np.linalg.norm(d.compensating[ok], axis=2)
    mf = np.linalg.norm(d.manipulating[ok], axis=2)
    torques = {}
    if d.torques is not None:
        for key, values in (("mean_ct", d.compensating_torques), ("mean_mt", d.manipulating_torques)):
            norms = np.linalg.norm(values[ok], axis=2)
            torques[key] = {pid: float(norms[:, k].mean()) if n_ok else float("nan") for k, pid in enumerate(pad_ids)}
    samples = d.n_samples
    tried = d.status != "missing"          # missing samples cost no method time
    singular = d.diagnostics.get("vl_linkage_singular")
    return MethodSummary(
        method=d.method, samples=samples,
        decomposed=n_ok / samples if samples else 0.0,
        empty=float(np.mean(d.status == "empty")) if samples else 0.0,
        virtual=float(virtual.sum()) / n_ok if n_ok else 0.0,
        mean_cf={pid: float(cf[:, k].mean()) if n_ok else float("nan") for k, pid in enumerate(pad_ids)},
        mean_mf={pid: float(mf[:, k].mean()) if n_ok else float("nan") for k, pid in enumerate(pad_ids)},
        us_per_sample=float(np.mean(d.solve_us[tried])) if np.any(tried) else 0.0,
        vl_linkage_singular=bool(np.all(singular[ok])) if singular is not None and n_ok else None, **torques)


def table_rows(summaries: list[MethodSummary]) -> tuple[list[str], list[list[str]]]:
    """The comparison table transposed: one column per method (methods are few, pads may be
    many), one row per quantity. Returns the header and the rows of text cells."""
    pads = list(summaries[0].mean_cf) if summaries else []
    rows = [["samples", *(str(s.samples) for s in summaries)],
            ["decomposed", *(f"{s.decomposed:.1%}" for s in summaries)],
            ["empty set", *(f"{s.empty:.1%}" for s in summaries)],
            ["virtual forces", *(f"{s.virtual:.1%}" for s in summaries)]]
    rows += [[f"mean |f_c| pad {p} [N]", *(_number(s.mean_cf[p]) for s in summaries)] for p in pads]
    rows += [[f"mean |f_m| pad {p} [N]", *(_number(s.mean_mf[p]) for s in summaries)] for p in pads]
    for key, label in (("mean_ct", "tau_c"), ("mean_mt", "tau_m")):
        rows += [[f"mean |{label}| pad {p} [N m]", *(_number(getattr(s, key).get(p, np.nan)) for s in summaries)]
                 for p in pads if any(getattr(s, key) for s in summaries)]
    rows.append(["time per sample [us]", *(f"{s.us_per_sample:.1f}" for s in summaries)])
    if any(s.vl_linkage_singular is not None for s in summaries):
        rows.append(["linkage singular", *(_yes_no(s.vl_linkage_singular) for s in summaries)])
    return ["", *(s.method for s in summaries)], rows


def _yes_no(value: bool | None) -> str:
    return "-" if value is None else ("yes" if value else "no")


def linkage_singular(summaries: list[MethodSummary]) -> bool:
    """Whether any compared method is vl on a layout whose virtual linkage is singular."""
    return any(s.vl_linkage_singular for s in summaries)


def _number(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.3f}"


def compare_table(summaries: list[MethodSummary], title: str | None = None) -> RenderableType:
    """The comparison as a rich Table (a terminal draws it in colour, a pipe gets plain text),
    followed by LINKAGE_NOTE where vl ran on a singular virtual linkage."""
    header, rows = table_rows(summaries)
    table = Table(title=Text(title) if title else None, title_justify="left", box=box.SIMPLE_HEAD,
                  pad_edge=False)
    table.add_column(header[0], style="bold")
    for name in header[1:]:
        table.add_column(Text(name), justify="right")
    for row in rows:
        table.add_row(*map(Text, row))    # Text: "[N]" is a unit, not rich markup
    return Group(table, Text(LINKAGE_NOTE)) if linkage_singular(summaries) else table


def compare_document(summaries: list[MethodSummary], title: str | None = None) -> Document:
    """The comparison in every form: the table as text (titled), one CSV row per method (numbers
    unformatted), a JSON list of the methods' rows."""
    pads = list(summaries[0].mean_cf) if summaries else []
    twists = [p for p in pads if any(s.mean_ct for s in summaries)]
    header = (["method", "samples", "decomposed", "empty", "virtual"] + [f"mean_fc_{p}" for p in pads]
              + [f"mean_fm_{p}" for p in pads] + ["us_per_sample", "vl_linkage_singular"]
              + [f"mean_tauc_{p}" for p in twists] + [f"mean_taum_{p}" for p in twists])
    rows = [[s.method, s.samples, s.decomposed, s.empty, s.virtual] + [s.mean_cf[p] for p in pads]
            + [s.mean_mf[p] for p in pads] + [s.us_per_sample, s.vl_linkage_singular]
            + [s.mean_ct.get(p) for p in twists] + [s.mean_mt.get(p) for p in twists] for s in summaries]
    return Document(text=compare_table(summaries, title), header=header, rows=rows,
                    data=[asdict(s) for s in summaries])


@dataclass(frozen=True)
class CompareRun:
    """What one compare run did: the summaries per method, the files written."""

    source: Path
    summaries: list[MethodSummary]
    output: Path
    figure: Path | None
    damage: str | None = None
    mcap: Path | None = None


def run_compare(log: str | Path, layout: str | Path | None = None, methods: list[str] | None = None,
                output_dir: str | Path | None = None, rate_hz: float | None = None,
                options: dict[str, Any] | None = None, figure: bool = True,
                progress: Progress | None = None, on_total: Callable[[int], None] | None = None,
                output: str | Path | None = None, max_chunk_bytes: int = MAX_CHUNK_BYTES,
                threads: int = 1, mcap: bool = False, parent_frame: str = WORLD_FRAME,
                length_m: float | None = None) -> CompareRun:
    """Run several methods on the same aligned samples; write <stem>.compare.parquet (+ .png).

    output: the results file instead (its folder must exist); the figure goes beside it;
    max_chunk_bytes, threads, length_m: as in RunPlan; mcap: also <results stem>.mcap beside the results,
    every method's topics under /ifdt/<method>/, the object in parent_frame. In memory: the
    comparison table and the figure need every sample of every method."""
    chosen = methods or ["vl", "yn", "ifdt"]
    for name in chosen:
        get_method(name)
    if (options or {}).get("solver") is not None:
        check_options("ifdt", {"solver": options["solver"]})
    if output is not None:
        check_output(Path(output))      # before the log is read (a FIFO, a full disk)
    trial = load_trial(log, layout, rate_hz, max_chunk_bytes)
    if trial.layout.reads_torques and not methods:
        chosen = [name for name in chosen if get_method(name).wrenches]   # yn takes point contacts only
    methods = chosen
    folder = Path(output_dir) if output_dir is not None else trial.source.parent
    if output is None and not folder.exists():        # as decompose does for several logs
        try:
            folder.mkdir(parents=True)
        except OSError as err:
            raise OutputError(f"cannot create the output folder ({err.strerror})", source=str(folder),
                              fix="give a new or existing folder with -o.") from err
    out = check_output(Path(output) if output is not None
                       else default_output(trial.source, ".compare.parquet", folder))
    refuse_clashes([trial.source], [out], layout)
    mcap_out = None
    if mcap:
        require_foxglove()
        mcap_out = check_output(out.with_suffix(".mcap"))
        refuse_clashes([trial.source], [mcap_out], layout)
    if on_total is not None:
        on_total(trial.n_samples * len(methods))
    results = [decompose_trial(trial, name, options, progress=progress, threads=threads, length_m=length_m)
               for name in methods]
    batches = result_batches(trial, results)
    frame = results_frame(batches)
    settings = {"methods": methods, "options": {r.method: recorded_options(r.method, r.options) for r in results},
                **wrench_settings(trial.layout, length_m)}
    meta = provenance(trial.source, trial.layout, trial.layout_origin, rate_hz, settings, trial.damage)
    write_results(out, frame, meta)
    if mcap_out is not None:
        write_compare_mcap(mcap_out, meta, trial, batches, parent_frame, max_chunk_bytes)
    picture = None
    if figure:
        from .plots import plot_compare

        picture = plot_compare(frame, out.with_suffix(".png"), methods=methods, layout=trial.layout,
                               title=trial.source.name)
    return CompareRun(source=trial.source, summaries=[method_summary(r, trial.layout.pad_ids) for r in results],
                      output=out, figure=picture, damage=trial.damage, mcap=mcap_out)


def write_compare_mcap(path: Path, meta: Provenance, trial: Trial, batches: list[pa.RecordBatch],
                       parent_frame: str, max_chunk_bytes: int) -> None:
    """A comparison's MCAP: the recording (a log that is not MCAP read again for its readings),
    then each method's results (its result batch) CHUNK samples at a time."""
    pad_ids = trial.layout.pad_ids
    with mcap_result_file(path, meta, trial.layout, parent_frame, per_method=True,
                          max_chunk_bytes=max_chunk_bytes) as sink:
        if not sink.copies_recording:
            for block in open_log(trial.source, max_chunk_bytes).blocks(trial.layout):
                sink.readings(block)
        rows = CHUNK * len(pad_ids)
        for batch in batches:
            for start in range(0, batch.num_rows, rows):
                sink.write(batch.slice(start, rows))
        sink.close(trial.damage)
