"""I/O bench: the readers and the streaming pipeline beside the plain libraries, and peak memory.

Writes logs with `ifdt simulate` into a temporary folder, then prints two tables:

- throughput: MCAP with JSON and with ROS 2 CDR messages (4 pads) in messages/s, a wide CSV
  (3 pads) in rows/s; for each, `ifdt decompose --method vl --jobs 1` as a whole process and
  the reader alone, beside the library baselines measured in the same run: the mcap reader's
  `iter_messages` without decoding and its raw record stream, `pandas.read_csv`, and pandas
  reading the CSV plus writing a table of the same rows to Parquet;
- memory: peak RSS of a child process running `ifdt decompose --method vl --jobs 1` on 1, 10 and
  60 minutes of a 4-pad log (MCAP, JSON, 1 kHz).

Usage: python scripts/bench_io.py [--quick] [--keep DIR]
(--quick: 1-minute MCAPs, a 2-minute CSV and 0.5/1/2 minutes for the memory table).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import pandas as pd  # noqa: E402 - after the sys.path line
from mcap.reader import make_reader  # noqa: E402 - after the sys.path line
from mcap.stream_reader import StreamReader  # noqa: E402 - after the sys.path line

from ifdt_cli.io import open_log  # noqa: E402 - after the sys.path line
from ifdt_cli.layout import load_layout  # noqa: E402 - after the sys.path line

DYAD = "dyad-120-60-120-60"
TRIPOD = "tripod-120"
RATE_HZ = 1000


def ifdt(*args: str) -> list[str]:
    """The command line of the CLI in this interpreter."""
    return [sys.executable, "-m", "ifdt_cli.cli", *args]


def simulate(folder: Path, name: str, layout: str, minutes: float, encoding: str | None = None) -> Path:
    path = folder / name
    if not path.exists():
        extra = ["--encoding", encoding] if encoding else []
        subprocess.run(ifdt("simulate", "--layout", layout, "--duration", str(minutes * 60), "--rate",
                            str(RATE_HZ), "-o", str(path), *extra), check=True, capture_output=True)
    return path


#: runs a command and prints its wall time [s] and peak RSS [KiB]. Started as a fresh small
#: process, because Linux carries the high-water mark of the memory a child was forked with
#: (this bench holds a whole CSV in pandas) into the child's ru_maxrss across exec
LAUNCHER = """
import os, subprocess, sys, time
start = time.perf_counter()
child = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=sys.stderr)
_, status, usage = os.wait4(child.pid, 0)
print(time.perf_counter() - start, usage.ru_maxrss, os.waitstatus_to_exitcode(status))
"""


def run_child(command: list[str]) -> tuple[float, float]:
    """Wall time [s] and peak RSS [MB] of a child process."""
    with tempfile.TemporaryFile() as errors:
        out = subprocess.run([sys.executable, "-c", LAUNCHER, *command], stdout=subprocess.PIPE,
                             stderr=errors, text=True, check=True)
        wall, rss_kib, code = out.stdout.split()
        if int(code) != 0:
            errors.seek(0)
            raise SystemExit(f"failed: {' '.join(command)}\n{errors.read().decode()}")
    return float(wall), int(rss_kib) / 1024


def decompose(log: Path, folder: Path) -> tuple[float, float]:
    """Wall time [s] and peak RSS [MB] of `ifdt decompose --method vl --jobs 1` (best of REPEAT)."""
    command = ifdt("decompose", str(log), "--method", "vl", "--jobs", "1", "--no-progress",
                   "-o", str(folder / f"{log.stem}.bench.parquet"))
    return best(partial(run_child, command))


#: each timing is the best of this many runs (the machine may be shared)
REPEAT = 2


def best(work):
    """The fastest of REPEAT runs of ``work`` (which returns a tuple starting with seconds)."""
    return min((work() for _ in range(REPEAT)), key=lambda r: r[0])


def timed(work) -> tuple[float, int]:
    def once() -> tuple[float, int]:
        start = time.perf_counter()
        count = work()
        return time.perf_counter() - start, count
    return best(once)


def our_reader(log: Path, layout: str) -> int:
    """Readings delivered by our reader (decoded), all pads."""
    return sum(len(s) for block in open_log(log).blocks(load_layout(layout)) for s in block.values())


def message_count(log: Path) -> int:
    """The messages of an MCAP, from its summary."""
    with log.open("rb") as f:
        return make_reader(f).get_summary().statistics.message_count


def mcap_messages(log: Path) -> int:
    """The mcap library's indexed reader, messages not decoded."""
    with log.open("rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages())


def mcap_records(log: Path) -> int:
    """The mcap library's raw record stream (chunks decompressed, records parsed)."""
    with log.open("rb") as f:
        return sum(1 for _ in StreamReader(f).records)


def pandas_read(log: Path) -> int:
    return len(pd.read_csv(log))


def pandas_read_write(log: Path, folder: Path) -> int:
    frame = pd.read_csv(log)
    frame.to_parquet(folder / "pandas.parquet", compression="zstd")
    return len(frame)


def throughput(folder: Path, quick: bool) -> list[tuple[str, str, float, float]]:
    """(what, unit, count per second, seconds) rows."""
    mcap_minutes = 1 if quick else 10
    csv_minutes = 2 if quick else 20
    rows = []
    for encoding, label in (("json", "MCAP JSON"), ("ros2", "MCAP CDR")):
        log = simulate(folder, f"dyad-{mcap_minutes}min-{encoding}.mcap", DYAD, mcap_minutes, encoding)
        messages = message_count(log)
        wall, _ = decompose(log, folder)
        rows.append((f"{label}: ifdt decompose (whole process)", "messages/s", messages / wall, wall))
        seconds, count = timed(partial(our_reader, log, DYAD))
        rows.append((f"{label}: ifdt reader (decoded)", "messages/s", count / seconds, seconds))
        seconds, count = timed(partial(mcap_messages, log))
        rows.append((f"{label}: mcap iter_messages (not decoded)", "messages/s", count / seconds, seconds))
        seconds, count = timed(partial(mcap_records, log))
        rows.append((f"{label}: mcap raw record stream", "records/s", count / seconds, seconds))
    log = simulate(folder, f"tripod-{csv_minutes}min.csv", TRIPOD, csv_minutes)
    seconds, count = timed(lambda: pandas_read(log))
    wall, _ = decompose(log, folder)
    rows.append(("CSV: ifdt decompose (whole process)", "rows/s", count / wall, wall))
    reader_s, _ = timed(lambda: our_reader(log, TRIPOD))
    rows.append(("CSV: ifdt reader", "rows/s", count / reader_s, reader_s))
    rows.append(("CSV: pandas.read_csv", "rows/s", count / seconds, seconds))
    seconds, _ = timed(lambda: pandas_read_write(log, folder))
    rows.append(("CSV: pandas.read_csv + to_parquet", "rows/s", count / seconds, seconds))
    return rows


def memory(folder: Path, quick: bool) -> list[tuple[float, int, float, float]]:
    """(minutes, messages, wall s, peak RSS MB) per log length."""
    out = []
    for minutes in ((0.5, 1, 2) if quick else (1, 10, 60)):
        log = simulate(folder, f"dyad-{minutes:g}min-json.mcap", DYAD, minutes, "json")
        wall, rss = decompose(log, folder)
        out.append((minutes, message_count(log), wall, rss))
    return out


def main(argv: list[str] | None = None) -> int:
    global REPEAT
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter logs")
    parser.add_argument("--keep", type=Path, help="write (and reuse) the logs in this folder")
    parser.add_argument("--repeat", type=int, default=REPEAT, help="runs per timing, the best is kept")
    args = parser.parse_args(argv)
    REPEAT = max(1, args.repeat)
    with tempfile.TemporaryDirectory() as temp:
        folder = args.keep or Path(temp)
        folder.mkdir(parents=True, exist_ok=True)
        rows = throughput(folder, args.quick)
        print("| I/O | rate | unit | s |\n|---|---:|---|---:|")
        for what, unit, rate, seconds in rows:
            print(f"| {what} | {rate:,.0f} | {unit} | {seconds:.2f} |")
        print("\n| 4-pad MCAP (JSON, 1 kHz) | messages | wall s | peak RSS MB |\n|---|---:|---:|---:|")
        for minutes, messages, wall, rss in memory(folder, args.quick):
            print(f"| {minutes:g} min | {messages:,} | {wall:.1f} | {rss:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
