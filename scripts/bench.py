"""`make bench`, solver internals and parallel jobs: the compiled relaxation kernel against its
numpy reference, `--jobs 1` against `--jobs 2` on the bundled logs, and one long log's chunks in
1 and 2 threads (`make bench` runs
scripts/bench_solver.py and scripts/bench_io.py first). Ratios are what to read: the machines
are shared and noisy.

    python scripts/bench.py [--samples 20000] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ifdt_cli.align import align_streams  # noqa: E402
from ifdt_cli.layout import load_layout  # noqa: E402
from ifdt_cli.simulate import simulate_trial  # noqa: E402
from ifdt_cli.solvers.problem import split_groups  # noqa: E402
from ifdt_cli.solvers.relaxation import MAX_ITER, shor_bound, shor_bound_numpy  # noqa: E402


def trial_forces(layout_name: str, samples: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Object-frame forces (S, N, d) [N] and positions of a simulated 1 kHz trial."""
    layout = load_layout(layout_name)
    trial = simulate_trial(layout, duration_s=samples / 1000.0, rate_hz=1000.0, mass_kg=10.0,
                           period_s=2.0, seed=seed)
    aligned = align_streams(trial.streams, layout.pad_ids)
    forces = layout.to_object_frame(aligned.readings)
    keep = np.all(np.isfinite(forces), axis=(1, 2))
    return forces[keep][:samples], layout.contact_positions


def table(header: list[str], rows: list[list[str]]) -> str:
    """A rich table as text: first column left-aligned, the rest right-aligned."""
    import io

    from rich.console import Console
    from rich.table import Table

    shown = Table(*header)
    for k in range(1, len(header)):
        shown.columns[k].justify = "right"
    for row in rows:
        shown.add_row(*(str(cell) for cell in row))
    out = io.StringIO()
    Console(file=out, width=120).print(shown)
    return out.getvalue().rstrip()


def kernel_table(samples: int) -> str:
    rows = []
    for layout_name in ("tripod-120", "dyad-120-60-120-60"):
        forces, positions = trial_forces(layout_name, samples)
        group = split_groups(forces, positions)[0]
        shor_bound(group.blocks, group.forces[:10], polish=False)
        shor_bound(group.blocks, group.forces[:10], polish=False, logdet=False)
        timings = {}
        # the first row is what `ifdt` runs; the next two the numpy reference's own path compiled
        for name, run in (("numba, log det, 30 steps", lambda: shor_bound(group.blocks, group.forces)),
                          ("numba, same path, polish",
                           lambda: shor_bound(group.blocks, group.forces, logdet=False, max_iter=MAX_ITER)),
                          ("numba, same path", lambda: shor_bound(group.blocks, group.forces, polish=False,
                                                                  logdet=False, max_iter=MAX_ITER)),
                          ("numpy reference", lambda: shor_bound_numpy(group.blocks, group.forces))):
            start = time.perf_counter()
            out = run()
            timings[name] = (time.perf_counter() - start, out)
        reference = timings["numpy reference"][0]
        for name, (seconds, out) in timings.items():
            rows.append([f"{len(positions)} pads", name, f"{len(forces) / seconds:,.0f}",
                         f"{np.median(out.iterations):.0f}", f"{reference / seconds:.1f}x"])
    return table(["log", "relaxation", "samples/s", "median it", "vs numpy"], rows)


def jobs_table() -> str:
    from ifdt_cli.parallel import local_executor, run_batch
    from ifdt_cli.pipeline import RunPlan

    logs = sorted((ROOT / "sample_logs").glob("*.mcap")) + sorted((ROOT / "sample_logs").glob("*.csv"))
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        timings = {}
        for jobs in (1, 2):
            for solver in ("batch", "ipopt"):
                plan = RunPlan(options={"solver": solver}, output_dir=Path(folder))
                start = time.perf_counter()
                with local_executor(jobs, len(logs)) as executor:
                    summaries = run_batch(logs, plan, executor)
                timings[jobs, solver] = (time.perf_counter() - start, sum(s.samples for s in summaries))
        for solver in ("batch", "ipopt"):
            base = timings[1, solver][0]
            for jobs in (1, 2):
                seconds, count = timings[jobs, solver]
                rows.append([solver, jobs, count, f"{count / seconds:,.0f}", f"{base / seconds:.2f}x"])
    return table(["solver", "jobs", "samples", "samples/s", "speed-up"], rows)


def threads_table(samples: int) -> str:
    """One simulated 1 kHz dyad log, its chunks in 1 and in 2 threads of this process (what
    `--jobs 1` and `--jobs 2` give a single log), alternating, the best of two runs each."""
    from ifdt_cli.io import write_log
    from ifdt_cli.pipeline import RunPlan, process_log

    layout = load_layout("dyad-120-60-120-60")
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "dyad.mcap"
        write_log(log, simulate_trial(layout, duration_s=samples / 1000.0, rate_hz=1000.0, mass_kg=10.0, seed=1),
                  layout)
        best: dict[int, float] = {}
        for _ in range(2):
            for threads in (1, 2):
                start = time.perf_counter()
                summary = process_log(log, RunPlan(threads=threads), Path(folder) / f"out{threads}.parquet")
                best[threads] = min(best.get(threads, np.inf), time.perf_counter() - start)
        for threads in (1, 2):
            rows.append([threads, summary.samples, f"{summary.samples / best[threads]:,.0f}",
                         f"{best[1] / best[threads]:.2f}x"])
    return table(["threads", "samples", "samples/s", "speed-up"], rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--quick", action="store_true", help="2,000 samples, for a smoke test")
    args = parser.parse_args()
    if args.quick:
        args.samples = 2000
    print(f"Shor relaxation on simulated 1 kHz trials ({args.samples:,} samples), compiled kernel against "
          "its numpy reference")
    print(kernel_table(args.samples), flush=True)
    print("\nParallel jobs on the bundled sample logs (ifdt, all logs in one call)")
    print(jobs_table(), flush=True)
    print(f"\nOne log in threads: a simulated dyad ({args.samples:,} samples), ifdt, read to written")
    print(threads_table(args.samples))


if __name__ == "__main__":
    main()
