"""`make bench`, online part: per-sample latency of OnlineDecomposer.step, and `ifdt stream` end to end.

1. step: simulated 1 kHz trials (the symmetric tripod, the uneven tripod of bench_solver.py, the
   dyad) decomposed one sample at a time, each call timed: p50, p99 and max [ms] of the wall
   clock and p50, p99 of the thread's CPU time (what a loaded machine's other processes do not
   add), certified share.
2. stream: a 1 kHz dyad sent in real time into `ifdt stream` on the loopback, through stdin and
   through LSL (where pylsl is installed), with the stream's own figures: latency from the
   arrival of the reading that completes a sample to the sample decomposed (its row then
   handed to the outputs), p50/p99/max [ms], after the start (the aligner holds the first align.PERIOD_WINDOW readings per pad to
   measure the pads' periods, then gives those samples at once) and over everything; dropped;
   and the stream process's CPU time per second streamed (all its threads: one interpreter
   lock, so above about 1.0 it cannot keep up however idle the machine). --tree PATH runs the
   streams from another checkout of ifdt (e.g. a baseline worktree of main) beside this one's.

    python scripts/bench_online.py [--samples 10000] [--seconds 60] [--warmup N] [--no-stream] [--no-step]
                                   [--tree PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from bench_solver import GRASPS, trial_forces  # noqa: E402  (the same trials as the solver bench)

DYAD = "dyad-120-60-120-60"


def step_latency(grasp: str, samples: int) -> dict:
    """Each OnlineDecomposer.step of a simulated 1 kHz trial timed [s]."""
    from ifdt_cli.layout import load_layout, parse_layout
    from ifdt_cli.online import OnlineDecomposer

    text = GRASPS[grasp]
    layout = parse_layout(text, source=grasp) if "\n" in text else load_layout(text)
    forces, _ = trial_forces(grasp, samples)
    warm = OnlineDecomposer(layout)
    for f in forces[:50]:            # compile or load the kernels outside the timing
        warm.step(f)
    online = OnlineDecomposer(layout)
    seconds = np.empty(len(forces))
    cpu = np.empty(len(forces))
    certified = np.empty(len(forces), dtype=bool)
    for k, f in enumerate(forces):
        start, start_cpu = time.perf_counter(), time.thread_time()
        step = online.step(f)
        seconds[k], cpu[k] = time.perf_counter() - start, time.thread_time() - start_cpu
        certified[k] = bool(step.decomposition.diagnostics["certified"][0])
    p50, p99 = np.percentile(seconds, [50, 99])
    cpu50, cpu99 = np.percentile(cpu, [50, 99])
    return {"grasp": grasp, "samples": len(forces), "p50_ms": p50 * 1e3, "p99_ms": p99 * 1e3,
            "max_ms": seconds.max() * 1e3, "certified": float(certified.mean()),
            "over_1ms": int(np.sum(seconds > 1e-3)), "cpu_p50_ms": cpu50 * 1e3, "cpu_p99_ms": cpu99 * 1e3}


#: readings per pad the stream's aligner measures the periods on (--warmup); None: its default
WARMUP: list[int | None] = [None]
#: the checkout the stream processes import ifdt_cli from (None: the installed one)
TREE: list[Path | None] = [None]


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    if TREE[0] is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(TREE[0]), env.get("PYTHONPATH", "")])
    return env


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _stream_command(source: str, output: Path) -> list[str]:
    warmup = [] if WARMUP[0] is None else ["--warmup", str(WARMUP[0])]
    return [sys.executable, "-c", "from ifdt_cli.cli import main; main()", "stream", "--layout", DYAD,
            "--source", source, "-o", str(output), "--format", "json", *warmup]


def _listening(process: subprocess.Popen) -> None:
    for raw in process.stderr:
        if raw.startswith(b"listening:"):
            threading.Thread(target=process.stderr.read, daemon=True).start()   # keep the pipe drained
            return
    raise RuntimeError("ifdt stream ended before it listened")


def stream_stdin(seconds: float, folder: Path) -> dict:
    from ifdt_cli.layout import load_layout
    from ifdt_cli.live.messages import replay
    from ifdt_cli.simulate import simulate_trial

    trial = simulate_trial(load_layout(DYAD), duration_s=seconds, rate_hz=1000.0, mass_kg=10.0, seed=11)
    cpu = _children_cpu()
    process = subprocess.Popen(_stream_command("-", folder / "stdin.parquet"), stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_environment())
    _listening(process)
    replay(trial.streams, process.stdin, realtime=True)
    process.stdin.close()
    summary = json.loads(process.stdout.read())
    process.wait()
    return {**summary, "cpu_per_s": (_children_cpu() - cpu) / seconds}


def stream_lsl(seconds: float, folder: Path) -> dict | None:
    try:
        import pylsl
    except ImportError:
        return None
    from ifdt_cli.align import align_streams
    from ifdt_cli.layout import load_layout
    from ifdt_cli.simulate import simulate_trial

    layout = load_layout(DYAD)
    trial = simulate_trial(layout, duration_s=seconds, rate_hz=1000.0, mass_kg=10.0, seed=11, clock_jitter=False)
    aligned = align_streams(trial.streams, layout.pad_ids)
    values = aligned.readings.reshape(len(aligned.t_ns), -1)
    name = f"ifdt-bench-{os.getpid()}"
    outlet = pylsl.StreamOutlet(pylsl.StreamInfo(name, "Force", values.shape[1], 1000.0, pylsl.cf_double64, name))
    cpu = _children_cpu()
    process = subprocess.Popen(_stream_command(f"lsl:{name}", folder / "lsl.parquet") + ["--idle", "2"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_environment())
    _listening(process)
    time.sleep(0.5)
    start = time.monotonic()
    for k in range(len(values)):
        due = start + (aligned.t_ns[k] - aligned.t_ns[0]) / 1e9
        pause = due - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        outlet.push_sample(values[k].tolist(), pylsl.local_clock())
    summary = json.loads(process.stdout.read())
    process.wait()
    del outlet
    return {**summary, "cpu_per_s": (_children_cpu() - cpu) / seconds}


def main() -> None:
    from rich.console import Console
    from rich.table import Table

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=10000, help="samples per trial for the step latency")
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the streamed dyad [s]")
    parser.add_argument("--no-stream", action="store_true", help="only the step latency")
    parser.add_argument("--warmup", type=int, help="ifdt stream --warmup N (default: the stream's, 4,096)")
    parser.add_argument("--no-step", action="store_true", help="only the streams")
    parser.add_argument("--tree", type=Path, help="also stream with the ifdt_cli of this checkout (a baseline)")
    args = parser.parse_args()
    WARMUP[0] = args.warmup
    # piped (make bench, a log file) rich would cut the tables to 80 columns: the figures would lose digits
    console = Console() if sys.stdout.isatty() else Console(width=200)
    table = Table(title=f"OnlineDecomposer.step, simulated 1 kHz trials ({args.samples:,} samples)")
    for column in ("grasp", "p50 [ms]", "p99 [ms]", "max [ms]", "> 1 ms", "CPU p50 [ms]", "CPU p99 [ms]",
                   "certified"):
        table.add_column(column, justify="left" if column == "grasp" else "right")
    for grasp in [] if args.no_step else GRASPS:
        r = step_latency(grasp, args.samples)
        table.add_row(grasp, f"{r['p50_ms']:.3f}", f"{r['p99_ms']:.3f}", f"{r['max_ms']:.2f}", str(r["over_1ms"]),
                      f"{r['cpu_p50_ms']:.3f}", f"{r['cpu_p99_ms']:.3f}", f"{r['certified']:.2%}")
    if not args.no_step:
        console.print(table)
    if args.no_stream:
        return
    table = Table(title=f"ifdt stream, a {args.seconds:g} s dyad at 1 kHz in real time on the loopback"
                        + (f", --warmup {args.warmup}" if args.warmup else ""))
    for column in ("tree", "source", "samples", "p50 [ms]", "p99 [ms]", "max [ms]", "after start p50",
                   "after start p99", "dropped", "uncertified", "CPU [s/s]"):
        table.add_column(column, justify="left" if column in ("tree", "source") else "right")
    trees = [None] + ([args.tree] if args.tree else [])
    with tempfile.TemporaryDirectory() as folder:
        for source, run in (("stdin", stream_stdin), ("lsl", stream_lsl)):
            for tree in trees:
                TREE[0] = tree
                summary = run(args.seconds, Path(folder))
                name = "this" if tree is None else str(tree)
                if summary is None:
                    table.add_row(name, source, "pylsl not installed", *[""] * 8)
                    continue
                latency, after = summary["latency_ms"], summary["latency_after_start_ms"]
                table.add_row(name, source, f"{summary['samples']:,}", f"{latency['p50']:.2f}",
                              f"{latency['p99']:.2f}", f"{latency['max']:.1f}", f"{after['p50']:.2f}",
                              f"{after['p99']:.2f}", str(summary["dropped"]), str(summary["uncertified"]),
                              f"{summary['cpu_per_s']:.2f}")
    console.print(table)


if __name__ == "__main__":
    main()
