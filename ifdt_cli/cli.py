"""The `ifdt` command: parses arguments, calls the library, prints; computes nothing itself.

Results go to stdout, everything else (progress, "wrote ...", warnings) to stderr. Errors a user
can fix are IfdtError, turned into one paragraph and exit code 2 by the app's error handler
(cli_core.App). The library is imported inside the commands, so that `ifdt --help`, `layouts`
and shell completion stay fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from .version import VERSION
from .cli_core import (App, Encoding, Format, Method, Invocation, SimulateFormat, Solver, Target, handle_stop_signals,
                       ignore_stop_signals, output_target, report_error, report_warning, invocation, show_traceback)
from .errors import IfdtError, OutputError
from .limits import MAX_CHUNK_BYTES, MIB

MAX_CHUNK_MIB = MAX_CHUNK_BYTES // MIB

app = typer.Typer(
    cls=App,
    help="Decompose measured interaction forces on a rigid object into manipulating forces (MF, "
         "they move it) and compensating forces (CF, they only squeeze it): IFDT, Virtual Linkage, "
         "Yoshikawa-Nagai. Forces in N, positions in m, object frame.\n\n"
         "Example: ifdt decompose sample_logs/dyad.mcap",
    no_args_is_help=True, rich_markup_mode=None, pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]})


def _complete_layout(incomplete: str) -> list[str]:
    from .layout import preset_names

    return [name for name in preset_names() if name.startswith(incomplete)]


# --- Options shared by several commands (one definition each) ----------------------------------
LayoutOption = Annotated[str | None, typer.Option(
    "--layout", "-l", autocompletion=_complete_layout, show_default=False, metavar="LAYOUT",
    help="Sensor layout: a preset name (see `ifdt layouts`) or a YAML file. Default: the log's "
         "embedded ifdt.layout metadata, else <log stem>.layout.yaml beside it.")]
RateOption = Annotated[float | None, typer.Option(
    "--rate", show_default=False, metavar="HZ", help="Resample all pads to this rate [Hz]. Default: the first pad's clock.")]
LengthOption = Annotated[float | None, typer.Option(
    "--length", show_default=False, metavar="M",
    help="Characteristic length L [m] of the wrench metric |f|^2 + |tau|^2 / L^2, for contacts that transmit "
         "torques. Default: the layout's characteristic_length_m, else the pads' RMS distance from their centroid.")]
MuOption = Annotated[float | None, typer.Option(
    "--mu", show_default=False, metavar="MU", help="Friction coefficient for yn. Default: the layout's.")]
SolverOption = Annotated[Solver | None, typer.Option(
    "--solver", parser=Solver.parse, show_default=False, help="IFDT solver. Default: batch.")]
ProgressOption = Annotated[bool, typer.Option("--progress/--no-progress", help="Progress bar on stderr.")]
FormatOption = Annotated[Format, typer.Option(
    "--format", "-f", parser=Format.parse,
    help="Results on stdout: text (a table), json (one document) or csv.")]
MaxChunkOption = Annotated[int, typer.Option(
    "--max-chunk-mb", min=1, metavar="MIB",
    help="Refuse an MCAP chunk that declares more than this many MiB uncompressed (a chunk is read whole; "
         "none is decompressed past what it declares).")]
def _parent_frame(value: str) -> str:
    from .foxglove_scene import OBJECT_FRAME   # its own name would make it its own parent

    if not value.strip() or value == OBJECT_FRAME:
        raise typer.BadParameter(f"{value!r} is not a frame to place the object frame in: give a frame id "
                                 "such as world (the default) or the name of your recording's fixed frame.")
    return value


ParentFrameOption = Annotated[str, typer.Option(
    "--parent-frame", metavar="FRAME", callback=_parent_frame,
    help="In MCAP results, the frame the object frame is placed in.")]
OUTPUT_RULE = "A file for one input, a folder for several (an existing folder, or a new name without a suffix, " \
              "is a folder; it is created)."


def _version(value: bool) -> None:
    if value:
        typer.echo(f"ifdt {VERSION}")
        raise typer.Exit()


@app.callback()
def _main(ctx: typer.Context,
          debug: Annotated[bool, typer.Option("--debug", help="Show a traceback with errors.")] = False,
          version: Annotated[bool, typer.Option("--version", "-V", callback=_version, is_eager=True,
                                                help="Print the version and exit.")] = False) -> None:
    ctx.obj = Invocation(debug=debug)


# --- The call sites into the batch runner (pipeline / parallel): one place -------------------
def _run_logs(paths: list[Path], layout: str | None, method: str, target: Target, rate: float | None,
              options: dict[str, Any], jobs: int | None, dask_scheduler: str | None, reporter,
              max_chunk_mb: int, mcap: bool, parent_frame: str, length: float | None = None) -> list:
    """Decompose the logs; a RunSummary or a Failure per log, in order."""
    from .machine import usable_cores
    from .parallel import local_executor, run_batch, run_on_dask, threads_per_log
    from .pipeline import RunPlan

    jobs = jobs or usable_cores()
    plan = RunPlan(method=method, layout=layout, options=options, rate_hz=rate, output_dir=target.folder,
                   max_chunk_bytes=max_chunk_mb * MIB, threads=1 if dask_scheduler else threads_per_log(jobs, len(paths)),
                   mcap=mcap, parent_frame=parent_frame, length_m=length)
    outputs = [target.file] if target.file is not None else None
    if dask_scheduler:
        return run_on_dask(dask_scheduler, paths, plan, outputs=outputs, progress=reporter)
    with local_executor(jobs, len(paths)) as executor:
        return run_batch(paths, plan, executor, outputs=outputs, progress=reporter, on_total=reporter.set_total)


def _record(summary):
    """The printed record of a log's RunSummary or Failure."""
    from .parallel import Failure
    from .report import LogRecord

    if isinstance(summary, Failure):
        return LogRecord(path=str(summary.source), samples=summary.samples, error=summary.message)
    return LogRecord(path=str(summary.source), output=str(summary.output), method=summary.method,
                     samples=summary.samples, statuses=dict(summary.statuses), certified=summary.certified,
                     largest_gap=summary.largest_gap,
                     wall_s=round(summary.seconds, 6), method_s=round(summary.solve_seconds, 6), damage=summary.damage)


def _prepare_solver(methods: list[str], state: Invocation, quiet: bool, stepping: bool = False) -> None:
    """Load the IFDT kernels before the work; on a first run (a cold cache) they compile, in
    parallel processes, and the CLI says so, so that neither the progress bar nor any timing sits
    silently through it. stepping: a stream's, with their stepping variants."""
    if "ifdt" not in methods:
        return
    from .solvers.compiled import prepare, prepare_stepping

    say = None if quiet else state.note
    if stepping:
        prepare_stepping(say)
    else:
        prepare(("shor_path", "track_basins"), say)


# --- Commands ----------------------------------------------------------------------------------
@app.command()
def decompose(
    ctx: typer.Context,
    logs: Annotated[list[str], typer.Argument(help="MCAP or CSV logs, folders of logs, or glob patterns.",
                                              metavar="LOG", show_default=False)],
    layout: LayoutOption = None,
    method: Annotated[Method, typer.Option("--method", "-m", parser=Method.parse,
                                           help="Decomposition method.")] = Method.ifdt,
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", show_default=False, metavar="PATH",
        help=f"Where results go: a .parquet table, or a .mcap file for Foxglove. {OUTPUT_RULE} "
             "Default: <log stem>.ifdt.parquet beside each log.")] = None,
    rate: RateOption = None,
    solver: SolverOption = None,
    mu: MuOption = None,
    length: LengthOption = None,
    mcap: Annotated[bool, typer.Option("--mcap/--no-mcap", help="Name the results <log stem>.ifdt.mcap: the recording "
                                       "and the decomposition in one MCAP file for Foxglove (needs the foxglove "
                                       "extra; see docs/foxglove.md).")] = False,
    parent_frame: ParentFrameOption = "world",
    plot: Annotated[bool, typer.Option("--plot/--no-plot", help="Also write <result>.png beside each result.")] = False,
    jobs: Annotated[int | None, typer.Option("--jobs", "-j", min=1, show_default=False, metavar="N",
                                             help="Cores to use: logs run in parallel processes, the chunks of a "
                                                  "single log in parallel threads (IFDT's batch solver). "
                                                  "Default: the number of cores.")] = None,
    dask_scheduler: Annotated[str | None, typer.Option(
        "--dask-scheduler", show_default=False, metavar="ADDRESS",
        help="Run on this Dask cluster (e.g. tcp://host:8786), one task per log.")] = None,
    fmt: FormatOption = Format.text,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing but errors.")] = False,
    progress: ProgressOption = True,
    max_chunk_mb: MaxChunkOption = MAX_CHUNK_MIB,
) -> None:
    """Decompose each sample of a log into CF and MF per contact; write a tidy Parquet table (or, -o X.mcap,
    an MCAP file for Foxglove with the recording).

    Prints per log the samples and the count of each status (text, json or csv); with several
    logs a table. Progress and the files written go to stderr.

    Examples:

    \b
      ifdt decompose sample_logs/dyad.mcap
      ifdt decompose trial.csv --layout tripod-120 --method vl -o out/trial.vl.parquet
      ifdt decompose trials/ -o results/ --jobs 2 --format json > runs.json
      ifdt decompose sample_logs/dyad.mcap -o dyad.ifdt.mcap
    """
    from .parallel import expand_inputs
    from .pipeline import check_options
    from .progress import RunClock, progress_bar

    state = invocation(ctx)
    options = {"solver": solver.value if solver else None, "mu": mu}
    check_options(method.value, options)   # before any log is read
    paths = expand_inputs(logs)
    target = output_target(output, len(paths))
    if plot and target.file is not None and target.file.suffix.lower() == ".png":
        raise OutputError("the figure (<result>.png) would replace the result itself", source=str(target.file),
                          fix="give -o a .parquet name; the figure is written beside it.")
    if mcap and target.file is not None and target.file.suffix.lower() != ".mcap":
        raise OutputError("--mcap writes MCAP results, and -o names another kind of file", source=str(target.file),
                          fix="name the output .mcap, or leave out --mcap for Parquet.")
    writes_mcap = mcap if target.file is None else target.file.suffix.lower() == ".mcap"
    if writes_mcap:
        from .foxglove_scene import require_foxglove

        require_foxglove(str(target.file or target.folder or "MCAP results"))
        if plot:
            raise OutputError("--plot draws a Parquet result, and this run writes MCAP", source=str(target.file or ""),
                              fix="leave out --plot, or decompose to .parquet and run `ifdt plot` on it.")
    clock = RunClock()
    if not dask_scheduler:      # on a cluster the workers compile their own
        _prepare_solver([method.value], state, quiet)
    with progress_bar("decompose", progress and not quiet) as reporter:
        summaries = _run_logs(paths, layout, method.value, target, rate, options, jobs, dask_scheduler,
                              reporter, max_chunk_mb, mcap, parent_frame, length)
    records = [_record(s) for s in summaries]
    for summary, record in zip(summaries, records):
        if record.failed:
            show_traceback(ctx, summary.error)
    if len(records) == 1 and records[0].failed:
        raise IfdtError(records[0].error)
    for record in records:
        if record.failed:
            report_error(record.error)
    figures = _draw_results(records) if plot else {}
    timing = clock.stop()
    if not quiet:
        _print_decompose(state, records, fmt, timing, figures)
    if any(r.failed for r in records):
        raise typer.Exit(2)


def _print_document(state: Invocation, document, fmt: Format) -> None:
    """A command's result on stdout in the chosen format (ifdt_cli.tables): a line or a document
    as it is, a rich table through the console (colour on a terminal, plain text in a pipe)."""
    from .tables import render

    shown = render(document, fmt.value)
    if isinstance(shown, str):
        typer.echo(shown)
    else:
        state.out.print(shown)


def _draw_results(records) -> dict[str, Path]:
    from .plots import plot_results

    return {r.output: plot_results(r.output, Path(r.output).with_suffix(".png"))
            for r in records if not r.failed}


def _print_decompose(state: Invocation, records, fmt: Format, timing, figures: dict[str, Path]) -> None:
    """Results on stdout in the chosen format; what was written, warnings and timing on stderr."""
    from .report import run_document

    _print_document(state, run_document(records, timing), fmt)
    for record in records:
        if record.failed:
            continue
        state.note(record.timing_line())
        if record.output in figures:
            state.note(f"wrote {figures[record.output]}")
        if record.damage:
            report_warning(record.damage)
    state.note(f"{len(records)} log{'s' if len(records) > 1 else ''}: {timing.line()}")


@app.command()
def compare(
    ctx: typer.Context,
    log: Annotated[Path, typer.Argument(help="MCAP or CSV log.", metavar="LOG", show_default=False)],
    layout: LayoutOption = None,
    methods: Annotated[str | None, typer.Option("--methods", show_default=False,
                                                help="Comma-separated methods to compare: "
                                                     f"{Method.names()}. Default: vl,yn,ifdt (vl,ifdt where "
                                                     "contacts transmit torques).")] = None,
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", show_default=False, metavar="PATH",
        help=f"The results file (the figure goes beside it, .png), or a folder for "
             f"<stem>.compare.parquet and .png. {OUTPUT_RULE} Default: beside the log.")] = None,
    rate: RateOption = None,
    mu: MuOption = None,
    solver: SolverOption = None,
    length: LengthOption = None,
    fmt: FormatOption = Format.text,
    plot: Annotated[bool, typer.Option("--plot/--no-plot", help="Write the compare figure.")] = True,
    mcap: Annotated[bool, typer.Option("--mcap/--no-mcap", help="Also write <stem>.compare.mcap beside the results: "
                                       "the recording and every method's decomposition (topics /ifdt/<method>/...) "
                                       "for Foxglove (needs the foxglove extra).")] = False,
    parent_frame: ParentFrameOption = "world",
    jobs: Annotated[int | None, typer.Option("--jobs", "-j", min=1, show_default=False, metavar="N",
                                             help="Cores to use: the log's chunks in parallel threads "
                                                  "(IFDT's batch solver). Default: the number of cores.")] = None,
    progress: ProgressOption = True,
    max_chunk_mb: MaxChunkOption = MAX_CHUNK_MIB,
) -> None:
    """Run several methods on the same samples and print, per method: samples decomposed,
    empty-set rate, share with virtual forces, mean |f_c| and |f_m| per contact, time per sample.

    Example:

    \b
      ifdt compare sample_logs/tripod_fast.mcap --methods vl,yn,ifdt -o out/
    """
    from .compare import compare_document, run_compare
    from .machine import usable_cores
    from .progress import RunClock, progress_bar

    state = invocation(ctx)
    names = [Method.parse(m.strip()).value for m in (methods or "vl,yn,ifdt").split(",") if m.strip()]
    if not names:
        raise IfdtError("--methods is empty", fix=f"give e.g. --methods vl,yn,ifdt (known: {Method.names()}).")
    target = output_target(output, 1)
    clock = RunClock()
    _prepare_solver(names, state, quiet=False)
    with progress_bar("compare", progress) as reporter:
        # compare's one call site into the pipeline
        run = run_compare(log, layout, names if methods else None, target.folder, rate,
                          {"mu": mu, "solver": solver.value if solver else None}, figure=plot,
                          progress=reporter, on_total=reporter.set_total, output=target.file,
                          max_chunk_bytes=max_chunk_mb * MIB, threads=jobs or usable_cores(), mcap=mcap,
                          parent_frame=parent_frame, length_m=length)
    _print_document(state, compare_document(run.summaries, title=run.source.name), fmt)
    state.note(f"wrote {run.output}")
    if run.mcap:
        state.note(f"wrote {run.mcap}")
    if run.figure:
        state.note(f"wrote {run.figure}")
    if run.damage:
        report_warning(run.damage)
    state.note(clock.stop().line())


@app.command()
def summary(
    ctx: typer.Context,
    results: Annotated[list[str], typer.Argument(
        help="Results of `ifdt decompose` or `ifdt compare` (.parquet), or folders of them.",
        metavar="RESULTS", show_default=False)],
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", show_default=False, metavar="FILE",
        help="Also write the table to FILE: .csv, .json or .parquet, by its suffix.")] = None,
    fmt: FormatOption = Format.text,
) -> None:
    """Per-trial statistics: one row per (log, method, contact) and, where the layout names
    partners, per (log, method, partner): samples, ok, certified share (ifdt), mean and 95th
    percentile of |f_m| and |f_c| [N], share of the total |f_m|, share of samples it leads (the
    largest |f_m|), switches (ifdt). The same columns for every file, so a folder of results is
    one table.

    Examples:

    \b
      ifdt summary sample_logs/dyad.ifdt.parquet
      ifdt summary results/ -o study.csv
      ifdt summary results/ --format json > study.json
    """
    from .summary import check_table_output, results_files, statistics_of_files, summary_document, write_table

    paths = results_files(results)
    kind = check_table_output(output, paths) if output is not None else None
    table = statistics_of_files(paths)
    _print_document(invocation(ctx), summary_document(table), fmt)
    if output is not None:
        invocation(ctx).note(f"wrote {write_table(table, output, kind)}")


@app.command()
def plot(
    results: Annotated[Path, typer.Argument(help="A .parquet file written by `ifdt decompose` or `ifdt compare`.", metavar="RESULTS",
                                            show_default=False)],
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", show_default=False, metavar="PATH",
        help=f"PNG, PDF or SVG to write, or a folder for <results stem>.png. {OUTPUT_RULE} "
             "Default: the results file with .png.")] = None,
    method: Annotated[Method | None, typer.Option("--method", "-m", parser=Method.parse, show_default=False,
                                                  help="Method to draw. Default: ifdt if present.")] = None,
    contacts: Annotated[list[int] | None, typer.Option(
        "--contacts", "-c", show_default=False, metavar="PAD", help="A pad id to draw; repeat for several. Default: all.")] = None,
    start: Annotated[float | None, typer.Option("--start", help="First time to draw [s].", show_default=False)] = None,
    end: Annotated[float | None, typer.Option("--end", help="Last time to draw [s].", show_default=False)] = None,
) -> None:
    """Draw |f|, |f_m| and |f_c| of every contact over time, under the object seen from above
    with the measured forces at the pads (like the paper's Fig. 8).

    Example:

    \b
      ifdt plot sample_logs/dyad.ifdt.parquet -o dyad.pdf -c 1 -c 2 --start 1 --end 3
    """
    from .plots import plot_results

    target = output_target(output, 1)
    figure = target.file or (target.folder or results.parent) / f"{results.stem}.png"
    written = plot_results(results, figure, method=method.value if method else None,
                           contacts=contacts or None, start=start, end=end)
    typer.echo(f"wrote {written}", err=True)


@app.command()
def layouts(ctx: typer.Context) -> None:
    """List the layout presets shipped with ifdt: pads, positions [m], contact models, dims, friction.

    Example:

    \b
      ifdt layouts
    """
    from rich import box
    from rich.table import Table
    from rich.text import Text

    from .layout import load_layout, preset_names

    table = Table(title="layout presets (use one with --layout NAME)", title_justify="left",
                  box=box.SIMPLE_HEAD, pad_edge=False)
    for column in ("preset", "dims", "mu", "pad", "x [m]", "y [m]", "z [m]", "contact"):
        table.add_column(Text(column), justify="left" if column in ("preset", "contact") else "right",
                         no_wrap=column == "preset")
    for name in preset_names():
        lay = load_layout(name)
        for k, pad in enumerate(lay.pads):
            head = [name, str(lay.dims), f"{lay.friction_coefficient:g}"] if k == 0 else ["", "", ""]
            table.add_row(*head, str(pad.id), *(f"{v:+.4f}" for v in pad.position[:3]), pad.contact,
                          end_section=k == len(lay.pads) - 1)
    invocation(ctx).out.print(table)
    invocation(ctx).note("Write your own layout as YAML: see README, 'Layouts'.")


@app.command()
def info(ctx: typer.Context,
         log: Annotated[Path, typer.Argument(help="MCAP or CSV log.", metavar="LOG", show_default=False)],
         layout: LayoutOption = None, max_chunk_mb: MaxChunkOption = MAX_CHUNK_MIB) -> None:
    """Print a log's topics (or columns), message counts, rates, duration, and the layout it would use.

    Example:

    \b
      ifdt info sample_logs/dyad.mcap --layout dyad-120-60-120-60
    """
    from .layout import layout_to_yaml
    from .io import open_log, resolve_layout
    from .printable import escape, printable

    # names and the layout text come from the file: escaped, so that they cannot drive the terminal
    reader = open_log(log, max_chunk_mb * MIB)
    description = reader.describe()
    typer.echo("\n".join(map(escape, description.lines())))
    try:
        lay, origin = resolve_layout(log, layout, reader)
    except IfdtError as err:
        typer.echo(f"layout: none ({printable(str(err))})")
        return
    typer.echo(escape(f"layout: {lay.name} ({origin}), {len(lay.pads)} pads, dims {lay.dims}"))
    typer.echo("\n".join("  " + escape(line) for line in layout_to_yaml(lay).strip().split("\n")))
    unused = description.unused_by(lay)
    if unused:
        typer.echo(escape(f"not read with this layout: {', '.join(unused)}"))


@app.command()
def simulate(
    output: Annotated[Path | None, typer.Option("--output", "-o", show_default=False, metavar="PATH",
                                                help="LOG.mcap or LOG.csv to write; with --format jsonl a file, "
                                                     "default stdout.")] = None,
    layout: Annotated[str, typer.Option("--layout", "-l", autocompletion=_complete_layout,
                                        help="Preset name or YAML file.")] = "tripod-120",
    duration: Annotated[float, typer.Option("--duration", help="Trial length [s].")] = 5.0,
    rate: Annotated[float, typer.Option("--rate", help="Nominal sensor rate [Hz].")] = 100.0,
    mass: Annotated[float, typer.Option("--mass", help="Simulated inertia of the object [kg] (paper: 5 or 10).")] = 5.0,
    period: Annotated[float, typer.Option("--period", help="Time for one clockwise circle [s].")] = 2.5,
    seed: Annotated[int, typer.Option("--seed", help="Random seed (noise, clocks).")] = 0,
    circle: Annotated[float, typer.Option("--circle-radius", help="Radius of the circle the object follows [m].")] = 0.1,
    grip: Annotated[float, typer.Option("--grip", help="Squeeze per pad [N] (raised where a pad would slip).")] = 2.0,
    noise: Annotated[float | None, typer.Option("--noise", show_default=False,
                                                help="Sensor noise, standard deviation per component [N]. "
                                                     "Default: the scenario's, else 0.02.")] = None,
    scenario: Annotated[str, typer.Option("--scenario", help="Preset of the partners' behaviours: circle (none), "
                                                             "press, pinch, disagree or human (all three, noise "
                                                             "0.03 N); the options below override it.")] = "circle",
    press: Annotated[float | None, typer.Option("--press", show_default=False,
                                                help="One partner presses down along the cylinder axis [N].")] = None,
    pinch: Annotated[float | None, typer.Option("--pinch", show_default=False,
                                                help="Each partner pinches its pads along their chord [N].")] = None,
    disagreement: Annotated[float | None, typer.Option(
        "--disagreement", show_default=False,
        help="Amplitude of a slow tension and compression between the partners [N].")] = None,
    leader_laps: Annotated[float, typer.Option("--leader-laps",
                                               help="Circles between the dyad's swaps of the leader.")] = 1.0,
    jitter: Annotated[bool, typer.Option("--clock-jitter/--shared-clock",
                                         help="Each sensor on its own clock, or all on one.")] = True,
    encoding: Annotated[Encoding | None, typer.Option(
        "--encoding", parser=Encoding.parse, show_default=False,
        help="MCAP: json (default), json-nested, ros2 or ros2-vector3; CSV: wide (default) or long.")] = None,
    fmt: Annotated[SimulateFormat, typer.Option(
        "--format", "-f", parser=SimulateFormat.parse,
        help="log: the file -o names (by its suffix); jsonl: one JSON reading a line in time order, what "
             "`ifdt stream --source -` reads.")] = SimulateFormat.log,
    realtime: Annotated[bool, typer.Option("--realtime", help="jsonl: each reading at its own time after the "
                                                              "first, as a live sensor sends it.")] = False,
) -> None:
    """Write a synthetic trial like the paper's experiments: a 5 cm cylinder driven clockwise
    along a horizontal circle by the pads, with grip squeeze, sensor noise and per-pad clocks.

    Example:

    \b
      ifdt simulate --layout dyad-120-60-120-60 --duration 5 --rate 200 --mass 10 -o dyad.mcap
      ifdt simulate --layout dyad-120-60-120-60 --scenario human --rate 1000 -o human.mcap
      ifdt simulate --layout tripod-120 --rate 1000 --format jsonl | ifdt stream -l tripod-120 --source -
    """
    from .layout import load_layout
    from .simulate import scenario_settings, simulate_trial
    from .io import write_log

    lay = load_layout(layout)
    for name, value in (("--duration", duration), ("--rate", rate), ("--mass", mass), ("--period", period),
                        ("--circle-radius", circle), ("--leader-laps", leader_laps)):
        if not value > 0:
            raise IfdtError(f"{name} must be positive, got {value}", fix="give a value > 0.")
    behaviour = {"noise_n": 0.02, **scenario_settings(scenario)}
    for key, value in (("noise_n", noise), ("press_n", press), ("pinch_n", pinch), ("disagreement_n", disagreement)):
        if value is not None:
            behaviour[key] = value
    trial = simulate_trial(lay, duration_s=duration, rate_hz=rate, mass_kg=mass, period_s=period, seed=seed,
                           circle_radius_m=circle, grip_n=grip, clock_jitter=jitter, leader_laps=leader_laps,
                           **behaviour)
    if fmt is SimulateFormat.jsonl:
        _write_jsonl(trial, output, realtime)
        return
    if output is None:
        raise IfdtError("simulate needs -o LOG.mcap or LOG.csv", fix="give -o, or --format jsonl for stdout.")
    path = write_log(output, trial, lay, encoding=encoding.value if encoding else None)
    typer.echo(f"wrote {path}: {lay.name}, {duration:g} s at {rate:g} Hz, {mass:g} kg", err=True)


def _write_jsonl(trial, output: Path | None, realtime: bool) -> None:
    """The readings as JSON lines on stdout or into a file (written whole, then renamed)."""
    import sys

    from .atomic import replaced_atomically
    from .live.messages import replay

    if output is None or str(output) == "-":
        try:
            replay(trial.streams, sys.stdout.buffer, realtime)
        except BrokenPipeError:      # the reader ended first (e.g. `| head`): nothing to say
            sys.stderr.close()
        return
    with replaced_atomically(output, "readings") as temp, open(temp, "wb") as handle:
        count = replay(trial.streams, handle, realtime)
    typer.echo(f"wrote {output}: {count} readings", err=True)


@app.command()
def stream(
    ctx: typer.Context,
    source: Annotated[str, typer.Option(
        "--source", "-s", show_default=False, metavar="SRC",
        help="Where readings come from: - (JSON lines on stdin), lsl:NAME (an LSL stream, 3 or 6 channels per "
             "pad in layout order), zmq:tcp://HOST:PORT (a ZeroMQ publisher of JSON lines), udp:PORT or "
             "udp:HOST:PORT (one JSON message per datagram). lsl and zmq need the live extra.")],
    layout: Annotated[str, typer.Option("--layout", "-l", autocompletion=_complete_layout, show_default=False,
                                        metavar="LAYOUT", help="Sensor layout: a preset name or a YAML file.")],
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", show_default=False, metavar="FILE",
        help="Results file: .parquet, or .mcap for Foxglove (the topics of `decompose -o X.mcap`, the foxglove "
             "extra), written as the samples come (at least every second) and finished at the end. Default: "
             "none (the summary only).")] = None,
    foxglove: Annotated[str | None, typer.Option(
        "--foxglove", show_default=False, metavar="[HOST:]PORT",
        help="Serve the results live to Foxglove on a WebSocket (the topics of an MCAP result; the foxglove "
             "extra). HOST: default 127.0.0.1 (0.0.0.0 for other machines); PORT 0: a free one.")] = None,
    method: Annotated[Method, typer.Option("--method", "-m", parser=Method.parse,
                                           help="Decomposition method.")] = Method.ifdt,
    rate: RateOption = None,
    mu: MuOption = None,
    length: LengthOption = None,
    duration: Annotated[float | None, typer.Option("--duration", min=0.0, show_default=False, metavar="S",
                                                   help="Stop after S seconds. Default: at the end of the "
                                                        "input, or Ctrl-C.")] = None,
    idle: Annotated[float | None, typer.Option("--idle", min=0.0, show_default=False, metavar="S",
                                               help="Stop once nothing has come for S seconds (after the first message).")] = None,
    warmup: Annotated[int, typer.Option(
        "--warmup", min=2, metavar="N",
        help="Readings per pad the alignment measures the pads' periods on before the first sample (as "
             "`ifdt decompose`, which gives the same samples). Fewer start sooner; the samples then differ "
             "from decompose's only near a gap.")] = 4096,
    max_behind: Annotated[int, typer.Option(
        "--max-behind", min=1, metavar="N",
        help="Samples that may wait for the solver; beyond, samples are written undecomposed with status "
             "dropped.")] = 8192,
    fmt: Annotated[Format, typer.Option("--format", "-f", parser=Format.parse,
                                        help="The summary on stdout: text or json.")] = Format.text,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No status line, no summary.")] = False,
) -> None:
    """Decompose a live stream of readings sample by sample, as `ifdt decompose` decomposes a log.

    stderr shows a status line (samples/s, latency, samples behind, uncertified) and each bad
    message (rate-limited); the stream ends at the end of the input, after --duration or --idle,
    or on Ctrl-C or SIGTERM, and finishes its file in every case.

    Examples:

    \b
      ifdt simulate --layout dyad-120-60-120-60 --rate 1000 --format jsonl --realtime | \\
          ifdt stream --layout dyad-120-60-120-60 --source - -o live.parquet
      ifdt stream --layout tripod-120 --source lsl:ForcePads -o trial.mcap --foxglove 8765
    """
    from .live.foxglove_live import describe
    from .live.runner import StreamPlan, stream as run_stream
    from .live.status import BadReport
    from .live.view import StatusView
    from .pipeline import check_options

    state = invocation(ctx)
    if fmt is Format.csv:
        raise IfdtError("--format csv is not a stream summary", fix="use --format text or json.")
    options = {"mu": mu}
    check_options(method.value, options)
    _prepare_solver([method.value], state, quiet, stepping=True)
    view = StatusView(enabled=not quiet)
    plan = StreamPlan(source=source, layout=layout, output=output, foxglove=foxglove, length_m=length,
                      method=method.value, options={k: v for k, v in options.items() if v is not None}, rate_hz=rate,
                      period_window=warmup, duration_s=duration, idle_s=idle, max_behind=max_behind,
                      on_ready=lambda src: view.say(f"listening: {src.description}"),
                      on_serving=lambda live: view.say(describe(live)), on_bad=BadReport(view.say))
    with view:
        run, stats = run_stream(plan, view.update)
    if quiet:
        return
    summary = {**stats.summary(), "ended": run.ended, "output": str(output) if output else None}
    if fmt is Format.json:
        import json

        typer.echo(json.dumps(summary, indent=2))
    else:
        typer.echo(view.summary_line(summary))
    if output is not None:
        state.note(f"wrote {output}")


@app.command()
def recover(
    ctx: typer.Context,
    journal: Annotated[Path, typer.Argument(
        metavar="JOURNAL", show_default=False,
        help="The <output>.journal.arrows that a killed `ifdt stream` left beside its -o.")],
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", show_default=False, metavar="FILE",
        help="Results file to write: .parquet, or .mcap (the results' topics; a journal holds no readings). "
             "Default: the file the stream was writing.")] = None,
) -> None:
    """Write the results file of a stream that was killed (SIGKILL, a crash) from its journal:
    every sample it had flushed (at least every second), the damage recorded in the file's
    metadata; the journal is removed after. A stream that ends any other way leaves no journal.

    Example:

    \b
      ifdt recover live.parquet.journal.arrows
    """
    from .live.outputs import recover as recover_journal

    run = recover_journal(journal, output)
    cut = "; the batch being written when it was killed was cut off" if run.cut else ""
    invocation(ctx).note(f"wrote {run.output}: {run.samples} samples recovered{cut}")


def main() -> None:
    """Console-script entry point: the app, with a kill or a hang-up handled like Ctrl-C and
    the signals after the first one ignored (cli_core.handle_stop_signals)."""
    handle_stop_signals()
    try:
        app()
    finally:
        ignore_stop_signals()


if __name__ == "__main__":  # pragma: no cover
    main()
