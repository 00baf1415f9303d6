"""What every `ifdt` command shares: the choices it offers, the invocation it runs in, the one place
where errors become messages and exit codes, and the rule for ``-o``.

Kept apart from cli.py so that the commands there read as "parse, call the library, print".
"""

from __future__ import annotations

import signal
import sys
import traceback
import warnings
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from typer.core import TyperGroup

from .errors import IfdtError, IfdtWarning, OutputError
from .printable import printable

#: exit codes: 2 for anything the user can fix (bad input, usage, environment), 130 for Ctrl-C
EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130


class Choice(str, Enum):
    """A fixed set of names for an option; help and shell completion list them.

    Used with ``typer.Option(parser=TheChoice.parse)`` so that an unknown name is our one-line
    error (naming the option and the choices), not a usage box.
    """

    @classmethod
    def parse(cls, value: Any) -> Choice:
        if isinstance(value, cls):
            return value
        try:
            return cls(value)
        except ValueError:
            raise IfdtError(cls.unknown(str(value)), fix=f"use one of: {cls.names()}.") from None

    @classmethod
    def names(cls) -> str:
        return ", ".join(c.value for c in cls)

    @classmethod
    def unknown(cls, value: str) -> str:
        """The message for a name that is not one of the choices."""
        return UNKNOWN.get(cls.__name__, "'{}' is not a known " + cls.__name__.lower()).format(value)


class Method(Choice):
    """The decomposition methods (the registry in ifdt_cli.methods has one entry per value)."""

    ifdt = "ifdt"
    vl = "vl"
    yn = "yn"
    two_finger = "two-finger"


class Solver(Choice):
    """The IFDT solvers (ifdt_cli.solvers.engine.SOLVERS)."""

    batch = "batch"
    ipopt = "ipopt"


class Encoding(Choice):
    """Message encodings of `ifdt simulate`: the first four for .mcap, the last two for .csv."""

    json = "json"
    json_nested = "json-nested"
    ros2 = "ros2"
    ros2_vector3 = "ros2-vector3"
    wide = "wide"
    long = "long"


class Format(Choice):
    """How a command prints its results on stdout."""

    text = "text"
    json = "json"
    csv = "csv"


class SimulateFormat(Choice):
    """What `ifdt simulate` writes: a log file, or JSON lines of readings (a live source's)."""

    log = "log"
    jsonl = "jsonl"


#: what an unknown name is called, per choice ({} is the name given)
UNKNOWN = {
    "Method": "unknown method '{}'",
    "Solver": "--solver {} is not an IFDT solver",
    "Encoding": "--encoding {} is not known",
    "Format": "--format {} is not known",
    "SimulateFormat": "--format {} is not known",
}


@dataclass
class Invocation:
    """The state of one `ifdt` invocation (on ``ctx.obj``): the global options and the console.

    Results go to ``out`` (stdout, sized to the terminal, 80 columns when piped); everything
    else -- progress, notes, warnings -- goes to stderr through :meth:`note` or the progress bar,
    in every mode of every command, so that stdout can be piped.
    """

    debug: bool = False
    out: Console = field(default_factory=lambda: Console(highlight=False, soft_wrap=False))

    def note(self, text: str) -> None:
        """One line on stderr, printed as is (no markup, no wrapping)."""
        typer.echo(text, err=True)


def invocation(ctx: typer.Context) -> Invocation:
    """The invocation's state (a default one when the app callback did not run, as in tests
    that call a command's function directly)."""
    if not isinstance(ctx.obj, Invocation):
        ctx.obj = Invocation()
    return ctx.obj


class App(TyperGroup):
    """The command group. Every command runs through :meth:`invoke`, which is therefore the one
    error handler: an IfdtError becomes one paragraph on stderr and exit code 2, Ctrl-C (or a
    kill, which main() turns into one) a short note and 130. Any other exception is a bug and
    shows with its traceback."""

    def invoke(self, ctx: typer.Context) -> Any:
        show_warnings_as_lines()
        try:
            return super().invoke(ctx)
        except IfdtError as err:
            if invocation(ctx).debug:
                traceback.print_exc()
            report_error(str(err))
            raise typer.Exit(EXIT_USER_ERROR) from None
        except KeyboardInterrupt:
            interrupted()
        except SystemError as err:
            # Ctrl-C landing inside a compiled (numba) call surfaces as a SystemError caused by it
            if not caused_by_interrupt(err):
                raise
            interrupted()


def report_error(message: str) -> None:
    """One error paragraph on stderr (cut to a readable length, control characters escaped:
    messages quote what files hold)."""
    typer.echo(f"ifdt: error: {printable(message)}", err=True)


def report_warning(message: str) -> None:
    """One warning line on stderr, made printable like an error."""
    typer.echo(f"warning: {printable(message)}", err=True)


def show_warnings_as_lines() -> None:
    """Print IfdtWarnings (from the library, e.g. a layout that cannot recover a torque) with
    :func:`report_warning`; any other warning keeps Python's format. Installed per invocation,
    because a caller (pytest, an embedding program) may have swapped the hook since."""
    shown = warnings.showwarning
    if getattr(shown, "ifdt_lines", False):
        return

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, IfdtWarning):
            report_warning(str(message))
        else:
            shown(message, category, filename, lineno, file, line)

    show.ifdt_lines = True
    warnings.showwarning = show


def show_traceback(ctx: typer.Context, error: BaseException | None) -> None:
    """With --debug, the traceback of an error that was returned as data (a failed log of a batch)."""
    if invocation(ctx).debug and error is not None:
        traceback.print_exception(error, file=sys.stderr)


#: the signals that stop a run: Ctrl-C, a kill, a closed terminal (SIGHUP is POSIX only)
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


def handle_stop_signals() -> None:
    """Let the first of STOP_SIGNALS stop the run cleanly, as Ctrl-C does (KeyboardInterrupt:
    the threads and worker processes are stopped, temporary files removed, exit 130), and
    ignore every later one, so that a second Ctrl-C or a scheduler's TERM after TERM cannot cut
    that clean-up short. A signal ignored from the start (nohup) stays ignored. Main thread only."""
    for signum in STOP_SIGNALS:
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, _stop)


def _stop(signum, frame) -> None:
    # later signals reach a handler that does nothing (not SIG_IGN: a signal already on its way
    # to Python would then raise "Signal N ignored due to race condition" inside the clean-up)
    for other in STOP_SIGNALS:
        signal.signal(other, _ignore)
    raise KeyboardInterrupt


def _ignore(signum, frame) -> None:
    pass


def ignore_stop_signals() -> None:
    """From now to the end of the process, STOP_SIGNALS are ignored by the system: once the
    interpreter shuts down it restores the default handlers, and a late signal would end the
    process with its own code instead of the run's."""
    try:
        for signum in STOP_SIGNALS:
            signal.signal(signum, signal.SIG_IGN)
        signal.getsignal(signal.SIGINT)     # where a signal that arrived just before is handled
    except OSError:                         # "ignored due to race condition": it was, as meant
        pass


def interrupted() -> None:
    typer.echo("ifdt: interrupted; no result was written under its final name.", err=True)
    raise typer.Exit(EXIT_INTERRUPTED)


def caused_by_interrupt(err: BaseException | None) -> bool:
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


@dataclass(frozen=True)
class Target:
    """Where ``-o`` sends a command's results: one file, or a folder that receives each result
    under its default name; neither means beside each input."""

    file: Path | None = None
    folder: Path | None = None


def output_target(output: Path | None, inputs: int, noun: str = "logs") -> Target:
    """The one meaning of ``-o`` for every command: a file for one input, a folder for several.

    An existing folder, or a new name without a suffix, is a folder for one input too; a folder
    that does not exist yet is created. A file's folder must exist (nothing is guessed there).
    """
    if output is None:
        return Target()
    several = inputs > 1
    if not (several or output.is_dir() or (not output.exists() and not output.suffix)):
        return Target(file=output)
    if several and output.suffix.lower() in (".parquet", ".mcap"):
        raise OutputError(f"-o names one file but {inputs} {noun} were given", source=str(output),
                          fix="give a folder.")
    try:
        output.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        why = "a file of that name exists" if output.exists() else (err.strerror or str(err))
        count = f" for {inputs} {noun}" if several else ""
        raise OutputError(f"cannot create the output folder{count} ({why})", source=str(output),
                          fix="give a new or existing folder with -o.") from err
    return Target(folder=output)
