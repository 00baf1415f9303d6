"""`make bench`: speed of the IFDT solvers and of parallel jobs, measured in one run.

Builds 20,000-sample 3-pad and 4-pad trials with the simulator (20 s at 1 kHz), decomposes them
with every IFDT solver and prints one table: samples/s, median iterations, certified share, the
largest objective difference to the best of all solvers (relative), and the real-time factor at
1 kHz. Then the compiled relaxation kernel against its numpy reference, and `--jobs 1` against
`--jobs 2` on the bundled logs. Ratios are what to read: the machines are shared and noisy.

    python scripts/bench.py [--samples 20000] [--ipopt-samples 2000] [--quick]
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
from ifdt_cli.methods import decompose  # noqa: E402
from ifdt_cli.simulate import simulate_trial  # noqa: E402
from ifdt_cli.solvers.problem import split_groups  # noqa: E402
from ifdt_cli.solvers.relaxation import shor_bound, shor_bound_numpy  # noqa: E402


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
    widths = [max(len(str(r[k])) for r in [header, *rows]) for k in range(len(header))]
    return "\n".join("  ".join(str(c).rjust(w) if k else str(c).ljust(w) for k, (c, w) in enumerate(zip(r, widths)))
                     for r in [header, *rows])


def solver_table(samples: int, ipopt_samples: int) -> str:
    rows = []
    for layout_name in ("tripod-120", "dyad-120-60-120-60"):
        forces, positions = trial_forces(layout_name, samples)
        decompose(forces[:50], positions, "ifdt")          # compile the kernel outside the timing
        runs = {}
        for solver, count in (("batch", len(forces)), ("ipopt", min(ipopt_samples, len(forces)))):
            start = time.perf_counter()
            result = decompose(forces[:count], positions, "ifdt", solver=solver)
            runs[solver] = (result, time.perf_counter() - start)
        common = min(r.n_samples for r, _ in runs.values())
        best = np.max([r.objective[:common] for r, _ in runs.values()], axis=0)
        for solver, (result, seconds) in runs.items():
            rate = result.n_samples / seconds
            diff = np.max(np.abs(result.objective[:common] - best) / np.maximum(best, 1e-300))
            rows.append([f"{len(positions)} pads", solver, result.n_samples, f"{rate:,.0f}",
                         f"{np.median(result.iterations):.0f}",
                         f"{np.mean(result.diagnostics['certified']):.2%}", f"{diff:.1e}", f"{rate / 1000:.1f}x"])
    return table(["log", "solver", "samples", "samples/s", "median it", "certified", "max obj diff",
                  "real-time @1kHz"], rows)


def kernel_table(samples: int) -> str:
    rows = []
    for layout_name in ("tripod-120", "dyad-120-60-120-60"):
        forces, positions = trial_forces(layout_name, samples)
        group = split_groups(forces, positions)[0]
        shor_bound(group.blocks, group.forces[:10], polish=False)
        timings = {}
        for name, run in (("numba, polish", lambda: shor_bound(group.blocks, group.forces)),
                          ("numba, no polish", lambda: shor_bound(group.blocks, group.forces, polish=False)),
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
    from ifdt_cli.parallel import run_batch

    logs = sorted((ROOT / "sample_logs").glob("*.mcap")) + sorted((ROOT / "sample_logs").glob("*.csv"))
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        timings = {}
        for jobs in (1, 2):
            for solver in ("batch", "ipopt"):
                start = time.perf_counter()
                summaries = run_batch(logs, output_dir=Path(folder), options={"solver": solver}, jobs=jobs)
                timings[jobs, solver] = (time.perf_counter() - start, sum(s.samples for s in summaries))
        for solver in ("batch", "ipopt"):
            base = timings[1, solver][0]
            for jobs in (1, 2):
                seconds, count = timings[jobs, solver]
                rows.append([solver, jobs, count, f"{count / seconds:,.0f}", f"{base / seconds:.2f}x"])
    return table(["solver", "jobs", "samples", "samples/s", "speed-up"], rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--ipopt-samples", type=int, default=2000,
                        help="samples given to the (slow) ipopt solver; the batch solver gets all")
    parser.add_argument("--quick", action="store_true", help="2,000 samples, for a smoke test")
    args = parser.parse_args()
    if args.quick:
        args.samples = args.ipopt_samples = 2000
    print(f"IFDT solvers on simulated 1 kHz trials ({args.samples:,} samples; ipopt on {args.ipopt_samples:,})")
    print(solver_table(args.samples, args.ipopt_samples), flush=True)
    print("\nShor relaxation, compiled kernel against its numpy reference (same Newton path)")
    print(kernel_table(args.samples), flush=True)
    print("\nParallel jobs on the bundled sample logs (ifdt, all logs in one call)")
    print(jobs_table())


if __name__ == "__main__":
    main()
