"""`make bench`, the corpus: certified IFDT over trials that vary what a user's trials vary.

Each trial of CORPUS is simulated (`ifdt_cli.simulate`, seeds fixed) and written as an MCAP log;
then `ifdt decompose LOG --jobs 1` runs on it as a process of its own, once with this tree and once
with the package as it was at git revision --baseline (exported into a folder of the temporary
directory, kept between runs so that numba's cache of its kernels is too), alternating which goes
first. The layouts: the two presets, the dyad turned by 30 degrees (pads at 30, 90, 210, 270) and
on a square, perturbed dyads and tripods (angles and heights off by a few degrees and mm); the
scenarios of the simulator (press, pinch, disagreement, all of them, the leader switching twice
per circle); rates 100 Hz to 2 kHz (one 100 Hz trial ten times as long, as many samples as the
1 kHz ones), masses 5 to 15 kg, noise 0.01 to 0.1 N.

Per trial and tree: certified samples/s of the whole process (start, reading, solving and
writing), per second of wall time and per second of the process's CPU time (user and system: on
a machine shared with other jobs the wall rate falls with the load, the CPU rate much less), the
certified share, the largest gap, the median / p99 / largest per-sample cost (the result's
`solve_us`), the basin switches, and the branch-and-bound nodes per sample the root relaxation
left open. Then the worst and the median dyad and tripod by certified samples/s, and per trial the slowest
0.1% of samples: their share of the solving time and what they spent (iterations, the nodes
among them, how many lie within 3 samples of a basin switch).

    python scripts/bench_corpus.py [--baseline REV] [--duration 60] [--only NAME ...] [--quick]
"""

from __future__ import annotations

import argparse
import hashlib
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: the pads of a dyad at the angles [deg] and heights [m] given (4-pad layouts: partner one holds
#: pads 1-2, partner two pads 3-4) or of a tripod
LAYOUT = """
name: {name}
object: {{shape: cylinder, radius_m: 0.025}}
friction_coefficient: 0.9
dims: 3
pads:
{pads}
"""

LAYOUTS = {
    "dyad": ((0, 60, 180, 240), (0, 0, 0, 0)),
    "dyad-30": ((30, 90, 210, 270), (0, 0, 0, 0)),
    "dyad-square": ((0, 90, 180, 270), (0, 0, 0, 0)),
    "dyad-perturbed": ((4, 63, 176, 245), (0.004, -0.003, 0.006, -0.005)),
    "dyad-30-perturbed": ((27, 94, 213, 266), (-0.006, 0.002, 0.005, -0.004)),
    "tripod": ((90, 210, 330), (0, 0, 0)),
    "tripod-uneven": ((10, 145, 250), (0.004, -0.006, 0.01)),
    "tripod-turned": ((47, 161, 292), (-0.008, 0.003, 0.006)),
}


@dataclass(frozen=True)
class Trial:
    """One corpus trial: a layout of LAYOUTS, a scenario of the simulator and its settings."""

    name: str
    layout: str
    scenario: str = "circle"
    rate_hz: float = 1000.0
    mass_kg: float = 10.0
    noise_n: float | None = None        # None: the scenario's (0.02 N unless it says otherwise)
    seed: int = 1
    extra: dict = field(default_factory=dict)
    #: times --duration: a longer 100 Hz trial holds as many samples as the 1 kHz ones, so that
    #: the process's fixed start weighs in it as it does in them
    length: float = 1.0


CORPUS = [
    Trial("dyad circle", "dyad"),
    Trial("dyad human", "dyad", "human"),
    Trial("dyad-30 human", "dyad-30", "human"),
    Trial("dyad-30 human s2", "dyad-30", "human", seed=2, extra={"leader_laps": 0.5}),
    Trial("dyad-30 press", "dyad-30", "press"),
    Trial("dyad-30 pinch", "dyad-30", "pinch"),
    Trial("dyad-30 disagree", "dyad-30", "disagree"),
    Trial("dyad-30 human 2k", "dyad-30", "human", rate_hz=2000.0),
    Trial("dyad-30 human 500 5kg", "dyad-30", "human", rate_hz=500.0, mass_kg=5.0),
    Trial("dyad human 100", "dyad", "human", rate_hz=100.0),
    Trial("dyad human 100 x10", "dyad", "human", rate_hz=100.0, length=10.0),
    Trial("dyad human n0.1", "dyad", "human", noise_n=0.1, extra={"leader_laps": 0.5}),
    Trial("dyad circle 200 5kg", "dyad", rate_hz=200.0, mass_kg=5.0, noise_n=0.01),
    Trial("dyad-perturbed human", "dyad-perturbed", "human", noise_n=0.05),
    Trial("dyad-perturbed press", "dyad-perturbed", "press", noise_n=0.01, mass_kg=15.0),
    Trial("dyad-30-perturbed human", "dyad-30-perturbed", "human", seed=3),
    Trial("dyad-square human", "dyad-square", "human"),
    Trial("dyad-square disagree 2k", "dyad-square", "disagree", rate_hz=2000.0, noise_n=0.05),
    Trial("tripod circle", "tripod"),
    Trial("tripod 500 n0.05", "tripod", rate_hz=500.0, mass_kg=5.0, noise_n=0.05),
    Trial("tripod-uneven circle", "tripod-uneven"),
    Trial("tripod-uneven 2k n0.1", "tripod-uneven", rate_hz=2000.0, noise_n=0.1),
    Trial("tripod-turned 100", "tripod-turned", rate_hz=100.0, mass_kg=15.0),
]

#: run as its own process with the tree to measure first on sys.path: `ifdt decompose` on one log,
#: the nodes of every sample kept from the solver's output on the way
WORKER = """
import sys
tree, log, layout, out, nodes_file = sys.argv[1:6]
sys.path.insert(0, tree)
import numpy as np
import ifdt_cli.methods.ifdt as method
spent = []
solve = method.solve_ifdt
def counted(*args, **kwargs):
    result = solve(*args, **kwargs)
    spent.append(result.diagnostics["nodes"])
    return result
method.solve_ifdt = counted
from ifdt_cli.cli import app
app(["decompose", log, "--layout", layout, "-o", out, "--jobs", "1", "--quiet", "--no-progress"],
    standalone_mode=False)
np.save(nodes_file, np.concatenate(spent) if spent else np.zeros(0, dtype=np.int64))
"""


def layout_text(name: str) -> str:
    angles, heights = LAYOUTS[name]
    pads = "\n".join(f"  - {{id: {k + 1}, angle_deg: {a}, height_m: {h}}}" for k, (a, h) in
                     enumerate(zip(angles, heights)))
    return LAYOUT.format(name=name, pads=pads)


def settings_of(trial: Trial, duration_s: float) -> dict:
    """The keyword arguments of simulate_trial for the trial."""
    sys.path.insert(0, str(ROOT))
    from ifdt_cli.simulate import scenario_settings

    settings = {"noise_n": 0.02, **scenario_settings(trial.scenario), **trial.extra}
    if trial.noise_n is not None:
        settings["noise_n"] = trial.noise_n
    return {"duration_s": duration_s, "rate_hz": trial.rate_hz, "mass_kg": trial.mass_kg, "period_s": 2.0,
            "seed": trial.seed, **settings}


def write_trial(trial: Trial, duration_s: float, folder: Path) -> tuple[Path, Path]:
    """The trial's log and layout file in folder; a log simulated with the same settings before
    is reused."""
    from ifdt_cli.io import write_log
    from ifdt_cli.layout import parse_layout
    from ifdt_cli.simulate import simulate_trial

    settings = settings_of(trial, duration_s)
    text = layout_text(trial.layout)
    stem = f"{trial.name.replace(' ', '_')}.{hashlib.sha1(repr((text, settings)).encode()).hexdigest()[:8]}"
    layout_file, log = folder / f"{stem}.layout.yaml", folder / f"{stem}.mcap"
    layout_file.write_text(text)
    if not log.exists():
        layout = parse_layout(text, source=str(layout_file))
        write_log(log, simulate_trial(layout, **settings), layout)
    return log, layout_file


def baseline_tree(revision: str) -> Path:
    """The package at revision, exported once into a folder of the temporary directory."""
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", revision], capture_output=True, text=True,
                            check=True).stdout.strip()
    tree = Path(tempfile.gettempdir()) / f"ifdt-bench-baseline-{commit[:12]}"
    if not (tree / "ifdt_cli").is_dir():
        tree.mkdir(parents=True, exist_ok=True)
        subprocess.run(f"git -C {ROOT} archive {commit} | tar -x -C {tree}", shell=True, check=True)
    return tree


def run(tree: Path, log: Path, layout: Path, folder: Path, tag: str) -> dict:
    """One whole `ifdt decompose` process; its seconds and the per-sample columns of its result."""
    import pyarrow.parquet as pq

    out, nodes_file = folder / f"{log.stem}.{tag}.parquet", folder / f"{log.stem}.{tag}.nodes.npy"
    start, used = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run([sys.executable, "-c", WORKER, str(tree), str(log), str(layout), str(out), str(nodes_file)],
                          capture_output=True, text=True)
    seconds = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - used.ru_utime - used.ru_stime
    if done.returncode != 0:
        raise RuntimeError(f"{tag} on {log.name} failed:\n{done.stderr[-2000:]}")
    table = pq.read_table(out, columns=["sample", "contact", "solve_us", "iterations", "gap", "certified", "switch"])
    contact = table["contact"].to_numpy()
    first = contact == contact[0]
    columns = {key: table[key].to_numpy(zero_copy_only=False)[first]
               for key in ("solve_us", "iterations", "gap", "certified", "switch")}
    valid = np.isfinite(columns["gap"])
    columns = {key: value[valid] for key, value in columns.items()}
    nodes = np.load(nodes_file)
    out.unlink()
    return {"seconds": seconds, "cpu": cpu, "samples": int(valid.size), "nodes": nodes, **columns}


def row_of(trial: Trial, tag: str, result: dict) -> dict:
    cost = result["solve_us"]
    opened = result["nodes"][result["nodes"] > 0]
    count = cost.size
    certified = np.mean(result["certified"].astype(bool)) if count else np.nan
    return {"trial": trial.name, "tree": tag, "samples": count, "rate": count / result["seconds"],
            "certified_rate": count * certified / result["seconds"],
            "cpu_rate": count * certified / max(result["cpu"], 1e-9), "certified": certified,
            "uncertified": int(count - np.sum(result["certified"].astype(bool))), "gap": float(np.max(result["gap"])),
            "median": float(np.median(cost)), "p99": float(np.percentile(cost, 99)), "max": float(np.max(cost)),
            "switches": int(np.sum(result["switch"].astype(bool))),
            "nodes": float(np.mean(opened)) if opened.size else 0.0, "tail": tail_of(result)}


def tail_of(result: dict) -> str:
    """The slowest 0.1% of samples: count, share of the solving time, median iterations and
    nodes, how many lie within 3 samples of a basin switch."""
    cost, iterations, nodes = result["solve_us"], result["iterations"], result["nodes"]
    count = max(1, int(np.ceil(0.001 * cost.size)))
    slow = np.argsort(cost)[-count:]
    near = np.zeros(cost.size, dtype=bool)
    for shift in range(-3, 4):
        near |= np.roll(result["switch"].astype(bool), shift)
    aligned = nodes.size == cost.size
    spent = f", nodes median {np.median(nodes[slow]):.0f} max {np.max(nodes[slow])}" if aligned else ""
    return (f"{count} samples, {np.sum(cost[slow]) / max(np.sum(cost), 1e-300):.1%} of the solve time, "
            f"{np.median(cost[slow]) / 1e3:.1f}-{np.max(cost[slow]) / 1e3:.1f} ms, iterations median "
            f"{np.median(iterations[slow]):.0f}{spent}, {np.sum(near[slow])} near a switch")


def show(rows: list[dict], baseline: str | None) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=160)
    table = Table(title="Certified IFDT over the corpus: `ifdt decompose --jobs 1`, whole process")
    for column in ("trial", "tree", "samples", "cert. samples/s", "per CPU s", "certified", "largest gap", "median us",
                   "p99 us", "max ms", "switches", "nodes/open"):
        table.add_column(column, justify="left" if column in ("trial", "tree") else "right")
    for row in rows:
        table.add_row(row["trial"], row["tree"], f"{row['samples']:,}", f"{row['certified_rate']:,.0f}",
                      f"{row['cpu_rate']:,.0f}",
                      f"{row['certified']:.3%}" + (f" ({row['uncertified']} not)" if row["uncertified"] else ""),
                      f"{row['gap']:.1e}", f"{row['median']:.0f}", f"{row['p99']:.0f}", f"{row['max'] / 1e3:.1f}",
                      f"{row['switches']:,}", f"{row['nodes']:.0f}")
    console.print(table)
    for tag in ("this",) + ((baseline,) if baseline else ()):
        mine = [r for r in rows if r["tree"] == tag]
        if not mine:
            continue
        # rates are compared per kind of grasp: a tripod's root relaxation is tight, a dyad's mostly not
        for grasp in ("dyad", "tripod"):
            kind = [r for r in mine if r["trial"].startswith(grasp)]
            for clock, key in (("wall", "certified_rate"), ("CPU", "cpu_rate")):
                if not kind:
                    continue
                ranked = sorted(kind, key=lambda r: r[key])
                worst, median = ranked[0], ranked[(len(ranked) - 1) // 2]
                console.print(f"{tag}, {grasp}s, per {clock} s: worst {worst['trial']} {worst[key]:,.0f} certified "
                              f"samples/s; median {median['trial']} {median[key]:,.0f}/s")
        console.print(f"{tag}: uncertified samples {sum(r['uncertified'] for r in mine)}; largest sample "
                      f"{max(r['max'] for r in mine) / 1e3:.1f} ms")
    console.print("\nThe slowest 0.1% of samples per trial (this tree)")
    for row in rows:
        if row["tree"] == "this":
            console.print(f"  {row['trial']}: {row['tail']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", help="git revision to measure beside this tree (e.g. the last release)")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds per trial [s]")
    parser.add_argument("--only", nargs="*", help="trials whose name contains one of these")
    parser.add_argument("--quick", action="store_true", help="5 s trials, for a smoke test")
    parser.add_argument("--keep", type=Path, help="keep the logs in this folder (and reuse them)")
    args = parser.parse_args()
    duration = 5.0 if args.quick else args.duration
    trials = [t for t in CORPUS if not args.only or any(word in t.name for word in args.only)]
    trees = {"this": ROOT}
    if args.baseline:
        trees[args.baseline] = baseline_tree(args.baseline)
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.keep or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        # the first process of each tree may compile its kernels: a short trial first, untimed
        warm, warm_layout = write_trial(Trial("warm up", "dyad", "human"), 1.0, Path(scratch))
        for tag, tree in trees.items():
            run(tree, warm, warm_layout, Path(scratch), tag.replace("/", "_"))
        for k, trial in enumerate(trials):
            log, layout = write_trial(trial, duration * trial.length, folder)
            order = list(trees.items())
            if k % 2:
                order.reverse()
            results = {tag: run(tree, log, layout, Path(scratch), tag.replace("/", "_")) for tag, tree in order}
            for tag in trees:
                rows.append(row_of(trial, tag, results[tag]))
            print(f"{trial.name}: " + ", ".join(f"{tag} {rows[-len(trees) + j]['certified_rate']:,.0f}/s "
                                               f"({rows[-len(trees) + j]['cpu_rate']:,.0f} per CPU s)"
                                               for j, tag in enumerate(trees)), file=sys.stderr, flush=True)
    show(rows, args.baseline)


if __name__ == "__main__":
    main()
