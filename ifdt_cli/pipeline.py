"""From a log file to results: read -> align -> map to the object frame -> decompose -> write.

These are the functions the CLI calls and a user can import:

>>> trial = load_trial("sample_logs/dyad.mcap")                  # doctest: +SKIP
>>> result = decompose_trial(trial, "ifdt")                      # doctest: +SKIP
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from .align import align_streams
from .errors import InputError, LayoutError, MethodError
from .layout import Layout, layout_to_yaml, load_layout, parse_layout, preset_names
from .methods import Decomposition, decompose, get_method
from .readers import embedded_layout_text, read_streams, sidecar_layout_path
from .results import Provenance, check_output, to_frame, write_results

#: samples per call to a method: the unit of progress reports and of parallel work
CHUNK = 2000
Progress = Callable[[int], None]


@dataclass(frozen=True)
class Trial:
    """One recorded trial on one clock, in the object frame.

    t_ns: (S,) int64 [ns, the log's clock]; forces: (S, N, d) [N, object frame], NaN where a pad
    had no reading; contact_positions: (N, d) [m]; layout_origin says where the layout came from.
    """

    source: Path
    layout: Layout
    t_ns: np.ndarray
    forces: np.ndarray
    layout_origin: str
    damage: str | None = None
    rate_hz: float | None = None

    @property
    def contact_positions(self) -> np.ndarray:
        return self.layout.contact_positions

    @property
    def n_samples(self) -> int:
        return int(self.t_ns.size)


def resolve_layout(log: str | Path, layout: str | Path | Layout | None = None) -> tuple[Layout, str]:
    """The layout to use for a log and where it came from (in the order of docs/design.md, section 3)."""
    log = Path(log)
    if isinstance(layout, Layout):
        return layout, "given"
    if layout is not None:
        return load_layout(layout), f"--layout {layout}"
    text = embedded_layout_text(log)
    if text is not None:
        return parse_layout(text, source=f"{log} (metadata ifdt.layout)"), "embedded in the log"
    sidecar = sidecar_layout_path(log)
    if sidecar.exists():
        return load_layout(sidecar), f"sidecar {sidecar.name}"
    raise LayoutError(
        "no sensor layout: the log carries no 'ifdt.layout' metadata and there is no sidecar "
        f"{sidecar.name}", source=str(log),
        fix=f"pass --layout with a YAML file or a preset ({', '.join(preset_names())}).")


def load_trial(log: str | Path, layout: str | Path | Layout | None = None,
               rate_hz: float | None = None) -> Trial:
    """Read a log, align its pads onto one clock and map the readings to the object frame."""
    log = Path(log)
    if not log.exists():
        raise InputError("no such file", source=str(log), fix="check the path of the log.")
    resolved, origin = resolve_layout(log, layout)
    if rate_hz is not None and not (np.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"--rate must be a positive number of Hz, got {rate_hz}", source=str(log),
                         fix="give e.g. --rate 100, or leave it out to keep the first pad's clock.")
    streams = read_streams(log, resolved)
    # a saturated reading is unknown, not a value to interpolate from: NaN before aligning
    # makes every sample that depends on it missing
    pads = {p.id: p for p in resolved.pads}
    raw = {pid: replace(s, values=np.where(pads[pid].saturated(s.values)[:, None], np.nan, s.values))
           for pid, s in streams.streams.items()}
    aligned = align_streams(raw, resolved.pad_ids, rate_hz=rate_hz, source=str(log))
    forces = resolved.to_object_frame(aligned.readings)
    return Trial(source=log, layout=resolved, t_ns=aligned.t_ns, forces=forces,
                 layout_origin=origin, damage=streams.damage, rate_hz=rate_hz)


def method_options(method: str, layout: Layout, overrides: dict[str, Any] | None = None,
                   strict: bool = False) -> dict[str, Any]:
    """A method's options: what it takes from the layout, then the user's overrides (None = unset).

    strict: an override the method does not take is an error (for one method, as in decompose);
    otherwise it is left out (several methods share the overrides, as in compare)."""
    impl = get_method(method)
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    if strict:
        check_options(method, given)
    options = impl.layout_options(layout)
    options.update({k: v for k, v in given.items() if k in impl.defaults})
    return options


def check_options(method: str, overrides: dict[str, Any]) -> None:
    """Fail early, before any log is read, on a method or an option value that cannot work."""
    from .solvers.engine import SOLVERS

    impl = get_method(method)
    given = {k: v for k, v in overrides.items() if v is not None}
    foreign = sorted(set(given) - set(impl.defaults))
    if foreign:
        raise MethodError(f"--{foreign[0]} does not apply to the method '{method}'",
                          fix=f"leave it out, or choose a method that takes it ({_takers(foreign[0])}).")
    if given.get("solver") is not None and given["solver"] not in SOLVERS:
        raise MethodError(f"--solver {given['solver']} is not an IFDT solver",
                          fix=f"use one of: {', '.join(SOLVERS)}.")


def _takers(option: str) -> str:
    from .methods import METHODS

    return ", ".join(name for name, m in sorted(METHODS.items()) if option in m.defaults) or "none"


def decompose_trial(trial: Trial, method: str = "ifdt", options: dict[str, Any] | None = None,
                    progress: Progress | None = None, chunk: int | None = None, strict: bool = False) -> Decomposition:
    """Decompose every sample of a trial, CHUNK samples at a time (each chunk starts cold)."""
    opts = method_options(method, trial.layout, options, strict)
    parts = []
    for piece in chunk_slices(trial.n_samples, chunk):
        parts.append(decompose(trial.forces[piece], trial.contact_positions, method, **opts))
        if progress is not None:
            progress(parts[-1].n_samples)
    return Decomposition.concatenate(parts)


def chunk_slices(samples: int, chunk: int | None = None) -> list[slice]:
    """The pieces a trial is decomposed in (CHUNK samples), the same for one process or many (at
    least one, so that an empty trial still yields its empty result)."""
    chunk = chunk or CHUNK
    return [slice(start, start + chunk) for start in range(0, max(samples, 1), chunk)]


def results_frame(trial: Trial, decompositions: list[Decomposition]) -> pd.DataFrame:
    """The tidy table of one or more methods on the same trial."""
    frames = [to_frame(d, trial.t_ns, trial.layout.pad_ids, trial.contact_positions) for d in decompositions]
    frame = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    if "certified" in frame:   # null, not False, on the rows of methods that certify nothing
        frame["certified"] = frame["certified"].astype("boolean")
    return frame


def recorded_options(decomposition: Decomposition) -> dict[str, Any]:
    """A method's options as the file metadata records them (the normals are in the layout)."""
    return {k: v for k, v in decomposition.options.items() if k != "normals"}


def provenance(trial: Trial, settings: dict[str, Any]) -> Provenance:
    """The file metadata of a trial's results: layout, settings, source, damage."""
    return Provenance(layout_yaml=layout_to_yaml(trial.layout), source=trial.source, damage=trial.damage,
                      settings={"rate_hz": trial.rate_hz, "layout": trial.layout_origin, **settings})


@dataclass(frozen=True)
class RunSummary:
    """What one decompose run did: output file, per-status counts, timings [s]."""

    source: Path
    output: Path
    method: str
    samples: int
    statuses: dict[str, int]
    seconds: float
    solve_seconds: float
    certified: int | None = None
    damage: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def status_line(self) -> str:
        counts = ", ".join(f"{n} {s}" for s, n in self.statuses.items()) or "no samples"
        line = f"{self.samples} samples: {counts}"
        if self.certified is not None:
            line += f"; {self.certified} certified globally optimal"
        return line


def default_output(log: Path, suffix: str = ".ifdt.parquet", folder: Path | None = None) -> Path:
    """`<stem>.ifdt.parquet` beside the log, or in the given folder."""
    return (folder or log.parent) / f"{log.stem}{suffix}"


def write_decomposition(trial: Trial, result: Decomposition, target: str | Path,
                        started: float | None = None) -> RunSummary:
    """Write one method's results for a trial and say what was written."""
    target = Path(target)
    frame = results_frame(trial, [result])
    settings = {"method": result.method, "options": recorded_options(result)}
    write_results(target, frame, provenance(trial, settings))
    certified = int(np.sum(result.diagnostics["certified"])) if "certified" in result.diagnostics else None
    return RunSummary(source=trial.source, output=target, method=result.method, samples=trial.n_samples,
                      statuses=result.status_counts(),
                      seconds=time.perf_counter() - started if started is not None else 0.0,
                      solve_seconds=float(np.sum(result.solve_us)) / 1e6, certified=certified,
                      damage=trial.damage)


def run_decompose(log: str | Path, layout: str | Path | None = None, method: str = "ifdt",
                  output: str | Path | None = None, rate_hz: float | None = None,
                  options: dict[str, Any] | None = None, progress: Progress | None = None) -> RunSummary:
    """Decompose one log and write its results file."""
    start = time.perf_counter()
    trial = load_trial(log, layout, rate_hz)
    out = check_output(Path(output) if output is not None else default_output(trial.source))
    result = decompose_trial(trial, method, options, progress=progress, strict=True)
    return write_decomposition(trial, result, out, start)


@dataclass(frozen=True)
class CompareRun:
    """What one compare run did: the summaries per method, the files written."""

    source: Path
    summaries: list
    output: Path
    figure: Path | None
    damage: str | None = None


def run_compare(log: str | Path, layout: str | Path | None = None, methods: list[str] | None = None,
                output_dir: str | Path | None = None, rate_hz: float | None = None,
                options: dict[str, Any] | None = None, figure: bool = True,
                progress: Progress | None = None, on_total: Callable[[int], None] | None = None,
                output: str | Path | None = None) -> CompareRun:
    """Run several methods on the same aligned samples; write <stem>.compare.parquet (+ .png).

    output: the results file instead (its folder must exist); the figure goes beside it."""
    from .compare import summarise

    methods = methods or ["vl", "yn", "ifdt"]
    for name in methods:
        get_method(name)
    if (options or {}).get("solver") is not None:
        check_options("ifdt", {"solver": options["solver"]})
    trial = load_trial(log, layout, rate_hz)
    folder = Path(output_dir) if output_dir is not None else trial.source.parent
    if output is None and not folder.exists():        # as decompose does for several logs
        try:
            folder.mkdir(parents=True)
        except OSError as err:
            from .errors import OutputError

            raise OutputError(f"cannot create the output folder ({err.strerror})", source=str(folder),
                              fix="give a new or existing folder with -o.") from err
    out = check_output(Path(output) if output is not None
                       else default_output(trial.source, ".compare.parquet", folder))
    if on_total is not None:
        on_total(trial.n_samples * len(methods))
    results = [decompose_trial(trial, name, options, progress=progress) for name in methods]
    frame = results_frame(trial, results)
    settings = {"methods": methods,
                "options": {r.method: recorded_options(r) for r in results}}
    write_results(out, frame, provenance(trial, settings))
    picture = None
    if figure:
        from .plots import plot_compare

        picture = plot_compare(frame, out.with_suffix(".png"), methods=methods, layout=trial.layout,
                               title=trial.source.name)
    return CompareRun(source=trial.source, summaries=[summarise(r, trial.layout.pad_ids) for r in results],
                      output=out, figure=picture, damage=trial.damage)
