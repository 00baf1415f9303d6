"""`make bench`, wrench contacts: certified samples per second of whole `ifdt decompose --jobs 1`
processes on simulated 60 s trials at 1 kHz, the wrench layouts beside the force layouts, and
the certified share on random configurations of every contact model.

Each trial is simulated (`ifdt simulate`, MCAP, 5 kg) into a temporary folder, then decomposed
by a fresh process; its wall time, its CPU time (user + system of the child) and the certified
share of its samples are read back. The random configurations are 2 to 4 contacts of random
models (point, soft_finger, wrench) at random places with random normals, forces and torques,
decomposed in one process (`ifdt_cli.decompose`), one call per configuration. A second table
says where each trial's CPU time goes in this tree: the start (a whole process on a 200-sample
log), reading, the method and writing Parquet (timed apart in this process). With --baseline
REV the package as it was at that git revision (exported as scripts/bench_corpus.py does, its
kernels compiled by an untimed first run) decomposes the same logs and configurations, each
trial's two processes alternating which goes first.

    python scripts/bench_wrench.py [--baseline REV] [--duration 60] [--configurations 600] [--quick]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from bench_corpus import baseline_tree  # noqa: E402
from ifdt_cli.contacts import Contacts  # noqa: E402
from ifdt_cli.methods import decompose  # noqa: E402

IFDT = [str(Path(sys.executable).parent / "ifdt")]     # the console script of this environment
#: `ifdt` of the package in the folder argv[1] (a baseline tree), given the arguments after it
TREE_IFDT = "import sys; sys.path.insert(0, sys.argv.pop(1)); from ifdt_cli.cli import main; main()"
#: random_configurations(argv[3]) with the package of the folder argv[1], printed as JSON
TREE_RANDOM = ("import json, sys; sys.path.insert(0, sys.argv[1]); import ifdt_cli; sys.path.insert(0, sys.argv[2]); "
               "import bench_wrench; print(json.dumps(bench_wrench.random_configurations(int(sys.argv[3]))))")
LAYOUTS = ("handles-2", "soft-fingers-3", "tripod-120", "dyad-120-60-120-60")
MODELS = ("point", "soft_finger", "wrench")


def child_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def simulated(layout: str, duration_s: float, folder: Path) -> Path:
    """A simulated trial of the layout at 1 kHz, 5 kg, written by this tree as MCAP."""
    log = folder / f"{layout}.mcap"
    subprocess.run([*IFDT, "simulate", "--layout", layout, "--duration", str(duration_s), "--rate", "1000",
                    "--mass", "5", "-o", str(log)], check=True, capture_output=True)
    return log


def ifdt_of(tree: Path | None) -> list[str]:
    """The `ifdt` command of this tree (None) or of the package in a baseline tree."""
    return IFDT if tree is None else [sys.executable, "-c", TREE_IFDT, str(tree)]


def whole_process(log: Path, tree: Path | None, tag: str) -> list[str]:
    """One log decomposed by `ifdt decompose --jobs 1` of a tree: the table's row."""
    import pandas as pd

    out = log.with_suffix(f".{tag.replace('/', '_')}.parquet")
    cpu, start = child_cpu(), time.perf_counter()
    subprocess.run([*ifdt_of(tree), "decompose", str(log), "--jobs", "1", "--no-progress", "-o", str(out)],
                   check=True, capture_output=True)
    wall, cpu = time.perf_counter() - start, child_cpu() - cpu
    table = pd.read_parquet(out, columns=["sample", "status", "certified"]).drop_duplicates("sample")
    out.unlink()
    certified = int(table.certified.fillna(False).astype(bool).sum())
    ok = int((table.status == "ok").sum())
    return [log.stem, tag, f"{len(table):,}", f"{certified / max(ok, 1):.2%}", f"{wall:.2f}", f"{cpu:.2f}",
            f"{certified / wall:,.0f}", f"{certified / cpu:,.0f}"]


def phases(log: Path, start_s: float) -> list[str]:
    """CPU seconds of reading a log (load_trial), decomposing it (decompose_trial) and writing its
    results (result_file) in this process, beside start_s, a whole process's start."""
    from ifdt_cli.pipeline import decompose_trial, load_trial, provenance
    from ifdt_cli.results import result_batch, result_file

    clock = time.process_time
    begin = clock()
    trial = load_trial(log)
    read = clock()
    d = decompose_trial(trial)
    solved = clock()
    meta = provenance(trial.source, trial.layout, trial.layout_origin, None, {"method": "ifdt"})
    with result_file(log.with_suffix(".phases.parquet"), meta) as sink:
        sink.write(result_batch(d, trial.t_ns, trial.layout.pad_ids, trial.layout.contact_positions))
        sink.close(None)
    written = clock()
    log.with_suffix(".phases.parquet").unlink()
    seconds = [start_s, read - begin, solved - read, written - solved]
    return [log.stem, *(f"{x:.2f}" for x in seconds), f"{(seconds[1] + seconds[3]) / sum(seconds):.0%}"]


def random_configurations(count: int, seed: int = 0) -> list[str]:
    """Certified share and rate on random configurations of every contact model (in this
    process, with the package it imported)."""
    rng = np.random.default_rng(seed)
    certified = samples = 0
    seconds = 0.0
    for _ in range(count):
        n = int(rng.integers(2, 5))
        models = tuple(rng.choice(MODELS, n))
        if all(m == "point" for m in models):
            models = ("wrench",) + models[1:]
        r = rng.normal(size=(n, 3)) * 0.05
        normals = rng.normal(size=(n, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        contacts = Contacts(models=models, normals=normals, length_m=float(rng.uniform(0.01, 0.2)))
        f = rng.normal(size=(20, n, 3)) * 5.0
        tau = rng.normal(size=(20, n, 3)) * 0.2
        start = time.perf_counter()
        d = decompose(f, r, "ifdt", torques=tau, contacts=contacts)
        seconds += time.perf_counter() - start
        certified += int(np.sum(d.diagnostics["certified"]))
        samples += d.n_samples
    return [f"random: {count:,} configurations x 20 samples", "", f"{samples:,}", f"{certified / samples:.2%}",
            f"{seconds:.2f}", "", f"{certified / seconds:,.0f}", ""]


def random_row(count: int, tree: Path | None, tag: str) -> list[str]:
    """random_configurations of this tree (in this process) or of a baseline tree (in a child)."""
    if tree is None:
        row = random_configurations(count)
    else:
        done = subprocess.run([sys.executable, "-c", TREE_RANDOM, str(tree), str(ROOT / "scripts"), str(count)],
                              check=True, capture_output=True, text=True)
        row = json.loads(done.stdout.strip().splitlines()[-1])
    row[1] = tag
    return row


def main() -> None:
    from rich.console import Console
    from rich.table import Table

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", help="git revision to measure beside this tree (e.g. the last release)")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of each simulated trial (1 kHz)")
    parser.add_argument("--configurations", type=int, default=600)
    parser.add_argument("--quick", action="store_true", help="10 s trials and 100 configurations")
    args = parser.parse_args()
    duration, configurations = (10.0, 100) if args.quick else (args.duration, args.configurations)
    decompose(np.ones((2, 2, 3)), np.eye(2, 3), "ifdt", torques=np.zeros((2, 2, 3)),
              contacts=Contacts(("wrench", "wrench"), np.eye(2, 3), 1.0))      # compile or load the kernels
    trees: dict[str, Path | None] = {"this": None}
    if args.baseline:
        trees[args.baseline] = baseline_tree(args.baseline)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / "warm").mkdir()
        warm = simulated(LAYOUTS[0], 0.2, Path(folder) / "warm")     # a baseline's first run compiles: untimed
        for tag, tree in trees.items():
            whole_process(warm, tree, tag)
        start = float(whole_process(warm, None, "this")[5])
        split = []
        for k, layout in enumerate(LAYOUTS):
            log = simulated(layout, duration, Path(folder))
            order = list(trees.items())[::-1 if k % 2 else 1]
            done = {tag: whole_process(log, tree, tag) for tag, tree in order}
            rows.extend(done[tag] for tag in trees)
            split.append(phases(log, start))
    rows.extend(random_row(configurations, tree, tag) for tag, tree in trees.items())
    table = Table(title=f"Wrench contacts beside force pads: `ifdt decompose --jobs 1` on simulated {duration:g} s "
                        "trials at 1 kHz (whole processes), and random configurations (in-process)")
    for column in ("log", "tree", "samples", "certified", "wall s", "CPU s", "certified/s wall", "certified/s CPU"):
        table.add_column(column, justify="left" if column in ("log", "tree") else "right")
    for row in rows:
        table.add_row(*row)
    console = Console(width=130)
    console.print(table)
    where = Table(title="Where a trial's CPU time goes (this tree, CPU s): the start of a whole process on a "
                        "200-sample log, then reading, the method and writing Parquet timed apart in one process")
    for column in ("log", "start", "reading", "method", "writing", "reading + writing"):
        where.add_column(column, justify="left" if column == "log" else "right")
    for row in split:
        where.add_row(*row)
    console.print(where)


if __name__ == "__main__":
    main()
