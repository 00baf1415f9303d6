"""The `ifdt` command: parses arguments and calls the library; prints, never computes."""

from __future__ import annotations

import functools
import sys
import time
import traceback
from pathlib import Path
from typing import Callable, List, Optional

import typer

from . import __version__
from .errors import IfdtError

app = typer.Typer(
    help="Decompose measured interaction forces on a rigid object into manipulating forces (MF, "
         "they move it) and compensating forces (CF, they only squeeze it): IFDT, Virtual Linkage, "
         "Yoshikawa-Nagai. Forces in N, positions in m, object frame.",
    no_args_is_help=True, add_completion=False, rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]})

_state = {"debug": False}


def _version(value: bool) -> None:
    if value:
        typer.echo(f"ifdt {__version__}")
        raise typer.Exit()


@app.callback()
def _main(debug: bool = typer.Option(False, "--debug", help="Show a traceback with errors."),
          version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    _state["debug"] = debug


def fail(message: str) -> None:
    """Print one error paragraph on stderr and exit 2."""
    typer.echo(f"ifdt: error: {message}", err=True)
    raise typer.Exit(2)


def user_errors(command: Callable) -> Callable:
    """Turn IfdtError into a message and exit code 2; Ctrl-C into a short note and exit 130."""
    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except IfdtError as err:
            if _state["debug"]:
                traceback.print_exc()
            fail(str(err))
        except KeyboardInterrupt:
            _interrupted()
        except SystemError as err:
            # Ctrl-C landing inside a compiled (numba) call surfaces as a SystemError caused by it
            if not _caused_by_interrupt(err):
                raise
            _interrupted()
    return wrapper


def _interrupted() -> None:
    typer.echo("ifdt: interrupted; no result was written under its final name.", err=True)
    raise typer.Exit(130)


def _caused_by_interrupt(err: BaseException) -> bool:
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


LAYOUT_HELP = "Sensor layout: a preset name (see `ifdt layouts`) or a YAML file. Default: the log's " \
              "embedded ifdt.layout metadata, else <log stem>.layout.yaml beside it."


@app.command()
@user_errors
def decompose(
    logs: List[str] = typer.Argument(..., help="MCAP or CSV logs, folders of logs, or glob patterns."),
    layout: Optional[str] = typer.Option(None, "--layout", "-l", help=LAYOUT_HELP),
    method: str = typer.Option("ifdt", "--method", "-m", help="ifdt, vl, yn or two-finger."),
    output: Optional[Path] = typer.Option(None, "--output", "-o",
                                          help="Result file (one log) or folder (several). "
                                               "Default: <log stem>.ifdt.parquet beside each log."),
    rate: Optional[float] = typer.Option(None, "--rate", help="Resample all pads to this rate [Hz]. "
                                         "Default: the first pad's clock."),
    solver: Optional[str] = typer.Option(None, "--solver", help="IFDT solver: batch (default) or ipopt."),
    mu: Optional[float] = typer.Option(None, "--mu", help="Friction coefficient for yn (default: the layout's)."),
    plot: bool = typer.Option(False, "--plot/--no-plot", help="Also write <result>.png beside each result."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1,
                                       help="Parallel processes (default: the number of cores)."),
    dask_scheduler: Optional[str] = typer.Option(None, "--dask-scheduler",
                                                 help="Run on this Dask cluster (e.g. tcp://host:8786), one task per log."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar on stderr."),
) -> None:
    """Decompose each sample of a log into CF and MF per contact; write a tidy Parquet table.

    Examples:

      ifdt decompose sample_logs/dyad.mcap

      ifdt decompose trial.csv --layout tripod-120 --method vl -o out/trial.vl.parquet

      ifdt decompose trials/ -o results/ --jobs 2
    """
    from .parallel import Failure, default_jobs, expand_inputs, local_executor, run_batch, run_on_dask
    from .pipeline import RunPlan, check_options
    from .progress import progress_bar

    check_options(method, {"solver": solver, "mu": mu})   # before any log is read
    paths = expand_inputs(logs)
    outputs = None
    folder = None
    if output is not None:
        if len(paths) == 1 and not output.is_dir():
            outputs = [output]
        else:
            if output.suffix == ".parquet":
                fail(f"{output}: -o names one file but {len(paths)} logs were given. Fix: give a folder.")
            try:
                output.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                why = "a file of that name exists" if output.exists() else err.strerror
                fail(f"{output}: cannot create the output folder for {len(paths)} logs ({why}). "
                     "Fix: give a new or existing folder with -o.")
            folder = output
    plan = RunPlan(method=method, layout=layout, options={"solver": solver, "mu": mu}, rate_hz=rate,
                   output_dir=folder)
    started = time.perf_counter()
    with progress_bar("decompose", progress) as reporter:
        if dask_scheduler:
            summaries = run_on_dask(dask_scheduler, paths, plan, outputs=outputs, progress=reporter)
        else:
            with local_executor(jobs or default_jobs(), len(paths)) as executor:
                summaries = run_batch(paths, plan, executor, outputs=outputs, progress=reporter)
    failures = [s for s in summaries if isinstance(s, Failure)]
    if len(paths) == 1 and failures:
        _debug_traceback(failures[0])
        fail(failures[0].message)
    for summary in summaries:
        if isinstance(summary, Failure):
            _debug_traceback(summary)
            typer.echo(f"ifdt: error: {summary.message}", err=True)
            continue
        typer.echo(f"{summary.source}: {summary.status_line()}")
        typer.echo(f"  wrote {summary.output} (method: {summary.solve_seconds:.2f} s, "
                   f"{summary.solve_seconds / max(summary.samples, 1) * 1e6:.0f} us per sample)")
        if summary.damage:
            typer.echo(f"  warning: {summary.damage}", err=True)
        if plot:
            from .plots import plot_results

            figure = plot_results(summary.output, summary.output.with_suffix(".png"))
            typer.echo(f"  wrote {figure}")
    if len(paths) > 1:
        typer.echo(_batch_table(summaries))
        typer.echo(f"{len(paths)} logs in {time.perf_counter() - started:.2f} s")
    if failures:
        raise typer.Exit(2)


def _debug_traceback(failure) -> None:
    """With --debug, the traceback of a log's error (run_batch returns errors as data)."""
    if _state["debug"] and failure.error is not None:
        traceback.print_exception(failure.error, file=sys.stderr)


def _batch_table(summaries) -> str:
    from .parallel import Failure

    # per log the time its method took (in parallel runs the logs share the wall clock)
    rows = [["file", "samples", "statuses", "method s"]]
    for s in summaries:
        if isinstance(s, Failure):
            rows.append([s.source.name, "-", "FAILED (see above)", "-"])
        else:
            rows.append([s.source.name, str(s.samples), ", ".join(f"{n} {k}" for k, n in s.statuses.items()),
                         f"{s.solve_seconds:.2f}"])
    widths = [max(len(r[k]) for r in rows) for k in range(4)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows)


@app.command()
@user_errors
def compare(
    log: Path = typer.Argument(..., help="MCAP or CSV log."),
    layout: Optional[str] = typer.Option(None, "--layout", "-l", help=LAYOUT_HELP),
    methods: str = typer.Option("vl,yn,ifdt", "--methods", help="Comma-separated methods to compare."),
    output: Optional[Path] = typer.Option(None, "--output", "-o", help="Folder for <stem>.compare.parquet "
                                          "and <stem>.compare.png. Default: beside the log."),
    rate: Optional[float] = typer.Option(None, "--rate", help="Resample all pads to this rate [Hz]."),
    mu: Optional[float] = typer.Option(None, "--mu", help="Friction coefficient for yn (default: the layout's)."),
    solver: Optional[str] = typer.Option(None, "--solver", help="IFDT solver: batch (default) or ipopt."),
    fmt: Optional[str] = typer.Option(None, "--format", help="table (default on a terminal), text, csv or json."),
    plot: bool = typer.Option(True, "--plot/--no-plot", help="Write the compare figure."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar on stderr."),
) -> None:
    """Run several methods on the same samples and print one row per method: samples decomposed,
    empty-set rate, share with virtual forces, mean |f_c| and |f_m| per contact, time per sample.

    Example:

      ifdt compare sample_logs/tripod_fast.mcap --methods vl,yn,ifdt
    """
    from .compare import RENDERERS, render_rich
    from .methods import get_method
    from .pipeline import run_compare
    from .progress import progress_bar

    names = [m.strip() for m in methods.split(",") if m.strip()]
    if not names:
        fail("--methods is empty. Fix: give e.g. --methods vl,yn,ifdt.")
    for name in names:
        get_method(name)
    choice = fmt or ("table" if sys.stdout.isatty() else "text")
    if choice not in ("table", *RENDERERS):
        fail(f"--format {choice} is not known. Fix: use table, text, csv or json.")
    with progress_bar("compare", progress) as reporter:
        run = run_compare(log, layout, names, output, rate, {"mu": mu, "solver": solver},
                          figure=plot, progress=reporter, on_total=reporter.set_total)
    if choice == "table":
        from rich.console import Console

        Console().print(render_rich(run.summaries))
    else:
        typer.echo(RENDERERS[choice](run.summaries))
    notes = [f"wrote {run.output}"] + ([f"wrote {run.figure}"] if run.figure else [])
    typer.echo("\n".join(notes), err=choice in ("csv", "json"))
    if run.damage:
        typer.echo(f"warning: {run.damage}", err=True)


@app.command()
@user_errors
def plot(
    results: Path = typer.Argument(..., help="A .parquet file written by `ifdt decompose` or `ifdt compare`."),
    output: Optional[Path] = typer.Option(None, "--output", "-o", help="PNG, PDF or SVG to write. "
                                          "Default: the results file with .png."),
    method: Optional[str] = typer.Option(None, "--method", "-m", help="Method to draw (default: ifdt if present)."),
    contacts: Optional[str] = typer.Option(None, "--contacts", help="Pad ids to draw, e.g. 1,2."),
    start: Optional[float] = typer.Option(None, "--start", help="First time to draw [s]."),
    end: Optional[float] = typer.Option(None, "--end", help="Last time to draw [s]."),
) -> None:
    """Draw |f|, |f_m| and |f_c| of every contact over time, under the object seen from above
    with the measured forces at the pads (like the paper's Fig. 8).

    Example:

      ifdt plot sample_logs/dyad.ifdt.parquet -o dyad.pdf --contacts 1,2 --start 1 --end 3
    """
    from .plots import plot_results

    pads = None
    if contacts:
        try:
            pads = [int(c) for c in contacts.split(",") if c.strip()]
        except ValueError:
            fail(f"--contacts {contacts}: not a list of pad ids. Fix: give e.g. --contacts 1,2.")
    target = output or results.with_suffix(".png")
    figure = plot_results(results, target, method=method, contacts=pads, start=start, end=end)
    typer.echo(f"wrote {figure}")


@app.command()
@user_errors
def layouts() -> None:
    """List the layout presets shipped with ifdt, with their pads."""
    from .layout import load_layout, preset_names

    for name in preset_names():
        lay = load_layout(name)
        pads = ", ".join(f"{p.id}@({p.position[0]:+.4f}, {p.position[1]:+.4f}, {p.position[2]:+.4f}) m"
                         for p in lay.pads)
        typer.echo(f"{name}: {len(lay.pads)} pads, dims {lay.dims}, mu {lay.friction_coefficient}: {pads}")
    typer.echo("Use one with --layout NAME, or write your own YAML (see README, 'Layouts').")


@app.command()
@user_errors
def info(log: Path = typer.Argument(..., help="MCAP or CSV log."),
         layout: Optional[str] = typer.Option(None, "--layout", "-l", help=LAYOUT_HELP)) -> None:
    """Print a log's topics (or columns), message counts, rates, duration, and the layout it would use."""
    from .layout import layout_to_yaml
    from .pipeline import resolve_layout
    from .readers import describe_log

    description = describe_log(log)
    typer.echo("\n".join(description.lines()))
    try:
        lay, origin = resolve_layout(log, layout)
    except IfdtError as err:
        typer.echo(f"layout: none ({err})")
        return
    typer.echo(f"layout: {lay.name} ({origin}), {len(lay.pads)} pads, dims {lay.dims}")
    typer.echo("  " + layout_to_yaml(lay).strip().replace("\n", "\n  "))
    unused = description.unused_by(lay)
    if unused:
        typer.echo(f"not read with this layout: {', '.join(unused)}")


@app.command()
@user_errors
def simulate(
    output: Path = typer.Option(..., "--output", "-o", help="LOG.mcap or LOG.csv to write."),
    layout: str = typer.Option("tripod-120", "--layout", "-l", help="Preset name or YAML file."),
    duration: float = typer.Option(5.0, "--duration", help="Trial length [s]."),
    rate: float = typer.Option(100.0, "--rate", help="Nominal sensor rate [Hz]."),
    mass: float = typer.Option(5.0, "--mass", help="Simulated inertia of the object [kg] (paper: 5 or 10)."),
    period: float = typer.Option(2.5, "--period", help="Time for one clockwise circle [s]."),
    seed: int = typer.Option(0, "--seed", help="Random seed (noise, clocks)."),
    circle: float = typer.Option(0.1, "--circle-radius", help="Radius of the circle the object follows [m]."),
    grip: float = typer.Option(2.0, "--grip", help="Squeeze per pad [N] (raised where a pad would slip)."),
    noise: float = typer.Option(0.02, "--noise", help="Sensor noise, standard deviation per component [N]."),
    jitter: bool = typer.Option(True, "--clock-jitter/--shared-clock",
                                help="Each sensor on its own clock, or all on one."),
    encoding: Optional[str] = typer.Option(None, "--encoding",
                                           help="MCAP: json (default), json-nested, ros2 or ros2-vector3; "
                                                "CSV: wide (default) or long."),
) -> None:
    """Write a synthetic trial like the paper's experiments: a 5 cm cylinder driven clockwise
    along a horizontal circle by the pads, with grip squeeze, sensor noise and per-pad clocks.

    Example:

      ifdt simulate --layout dyad-120-60-120-60 --duration 5 --rate 200 --mass 10 -o dyad.mcap
    """
    from .layout import load_layout
    from .simulate import simulate_trial
    from .io import write_log

    lay = load_layout(layout)
    for name, value in (("--duration", duration), ("--rate", rate), ("--mass", mass), ("--period", period),
                        ("--circle-radius", circle)):
        if not value > 0:
            fail(f"{name} must be positive, got {value}. Fix: give a value > 0.")
    trial = simulate_trial(lay, duration_s=duration, rate_hz=rate, mass_kg=mass, period_s=period, seed=seed,
                           circle_radius_m=circle, grip_n=grip, noise_n=noise, clock_jitter=jitter)
    path = write_log(output, trial, lay, encoding=encoding)
    typer.echo(f"wrote {path}: {lay.name}, {duration:g} s at {rate:g} Hz, {mass:g} kg")


def _terminated(signum, frame) -> None:
    # a kill (SIGTERM) unwinds like Ctrl-C, so temporary files are removed and the user is told
    raise KeyboardInterrupt


def main() -> None:
    """Console-script entry point."""
    import signal

    signal.signal(signal.SIGTERM, _terminated)
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
