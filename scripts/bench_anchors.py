"""`make bench-anchors`: certified IFDT beside two global solvers, SCIP and Gurobi, in one run.

Samples of a simulated 1 kHz dyad (4 coplanar pads, simulated as scripts/bench_solver.py does) are
solved three ways: ours (`solve_ifdt` on the whole batch, kernels compiled beforehand), and each
sample as its own nonconvex QCQP by SCIP (pyscipopt) and by Gurobi (gurobipy, NonConvex=2), one
thread, relative gap 1e-6. The QCQP is in the contact forces f_c (N*d variables): W f_c = 0 (the
grasp matrix at normalised positions, the same null space), |f_ci|^2 - f_i . f_ci <= 0 at every
contact, maximise |f_c|^2; each variable gets the bounds implied by its contact's ball, f_ci,a in
[f_i,a/2 - |f_i|/2, f_i,a/2 + |f_i|/2]. Their times are the solve calls alone, model building timed
apart; ours is the whole batch call.

Per solver the table gives the share of samples optimal within the gap (ours: certified), and the
worst sample's objective and upper bound relative to ours, signed so that a positive number means
that solver did better (a higher |f_c|^2, a lower bound). Their points hold the constraints to
their feasibility tolerance only, so each is first made exactly feasible the way ours are
(projected onto W f_c = 0, then taken along its ray to the boundary of the feasible set); a line
under the table gives how far they were off and whether any such point lies above our certified
bound. Needs the `anchors` extra; a solver that cannot be imported or run is left out with a line
saying why. With --random the samples are random configurations instead (random_configurations):
3 to 5 contacts on a cylinder (3-D) or a circle (2-D), each sample a grasp of its own, so ours
solves each one cold, as a call of its own.

``--layout handles-2`` or ``soft-fingers-3`` takes the samples of a simulated 1 kHz wrench trial
instead: the same QCQP in the metric coordinates y_i = (f_i, tau_i / L) (docs/design.md, section
10), whose equality rows are the wrench grasp matrix and the contact models' (a soft
finger's torque along its normal), the objective and bound in the metric [N^2].

    python scripts/bench_anchors.py [--samples 300] [--time-limit 10] [--stride 66] [--random 3 | --layout L]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_solver import ROOT, trial_forces  # noqa: E402 - after the sys.path line

sys.path.insert(0, str(ROOT))

from ifdt_cli.grasp import (  # noqa: E402
    contact_blocks,
    grasp_matrix,
    normalised_positions,
    null_space_basis,
    wrench_embedding,
    wrench_grasp_matrix,
    wrench_null_space_basis,
)
from ifdt_cli.solvers.problem import ray_to_boundary  # noqa: E402

GAP = 1e-6

#: a solver's answer for one sample: (upper bound [N^2], optimal within the gap, f_c (N*d,) [N])
Answer = tuple[float, bool, np.ndarray]


def ball_bounds(force: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of each component of f_c,i implied by |f_ci|^2 <= f_i . f_ci: the ball about f_i / 2."""
    half = force / 2
    radius = np.linalg.norm(force, axis=1, keepdims=True) / 2
    return (half - radius).ravel(), (half + radius).ravel()


def solve_scip(force: np.ndarray, w: np.ndarray, time_limit: float) -> tuple[Answer, float]:
    """One sample with SCIP; returns the answer and the model-building time [s]."""
    from pyscipopt import Model, quicksum

    start = time.perf_counter()
    n, d = force.shape
    model = Model()
    model.hideOutput()
    model.setParam("limits/gap", GAP)
    model.setParam("limits/time", time_limit)
    model.setParam("parallel/maxnthreads", 1)
    model.setParam("lp/threads", 1)
    lower, upper = ball_bounds(force)
    x = [model.addVar(lb=lower[k], ub=upper[k]) for k in range(n * d)]
    for row in w:
        model.addCons(quicksum(row[k] * x[k] for k in range(n * d) if row[k] != 0.0) == 0)
    for i in range(n):
        xi = x[i * d:(i + 1) * d]
        model.addCons(quicksum(v * v for v in xi) - quicksum(force[i, a] * xi[a] for a in range(d)) <= 0)
    # SCIP takes linear objectives only: maximise t with t <= |f_c|^2 (a nonconvex constraint)
    t = model.addVar(lb=0.0, ub=float(np.sum(force**2)))
    model.addCons(t <= quicksum(v * v for v in x))
    model.setObjective(t, "maximize")
    built = time.perf_counter() - start
    model.optimize()
    point = np.array([model.getVal(v) for v in x]) if model.getNSols() > 0 else np.zeros(n * d)
    return (model.getDualbound(), model.getStatus() in ("optimal", "gaplimit"), point), built


def solve_gurobi(force: np.ndarray, w: np.ndarray, time_limit: float, env: object) -> tuple[Answer, float]:
    """One sample with Gurobi in env; returns the answer and the model-building time [s]."""
    import gurobipy as gp

    start = time.perf_counter()
    n, d = force.shape
    model = gp.Model(env=env)
    model.Params.NonConvex = 2
    model.Params.Threads = 1
    model.Params.MIPGap = GAP
    model.Params.TimeLimit = time_limit
    lower, upper = ball_bounds(force)
    x = model.addMVar(n * d, lb=lower, ub=upper)
    model.addConstr(w @ x == 0)
    for i in range(n):
        xi = x[i * d:(i + 1) * d]
        model.addConstr(xi @ xi - force[i] @ xi <= 0)
    model.setObjective(x @ x, gp.GRB.MAXIMIZE)
    built = time.perf_counter() - start
    model.optimize()
    point = np.asarray(x.X) if model.SolCount > 0 else np.zeros(n * d)
    answer = (float(model.ObjBound), model.Status == gp.GRB.OPTIMAL, point)
    model.dispose()
    return answer, built


def gurobi_solver() -> Callable[[np.ndarray, np.ndarray, float], tuple[Answer, float]]:
    """solve_gurobi with one quiet environment for every sample (the licence is read once)."""
    import gurobipy as gp

    env = gp.Env(empty=True)
    env.setParam("OutputFlag", 0)
    env.start()
    return lambda force, w, time_limit: solve_gurobi(force, w, time_limit, env)


def made_feasible(forces: np.ndarray, basis: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Solvers' points (S, N*d) projected onto W f_c = 0 (basis: its null space) and moved along
    their ray to the boundary of the feasible set, as ours are: |f_c|^2 per sample [N^2]."""
    z = ray_to_boundary(contact_blocks(basis, forces.shape[2]), forces, points @ basis)
    return np.sum(z**2, axis=1)


def wrench_samples(layout_name: str, samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A simulated 1 kHz wrench trial as metric coordinates (S, N, D) [N], its positions (N, 3)
    [m], the QCQP's equality rows (the wrench grasp matrix over the model rows) and the basis of
    their null space."""
    from ifdt_cli.layout import load_layout
    from ifdt_cli.pipeline import load_trial
    from ifdt_cli.simulate import simulate_trial

    layout = load_layout(layout_name)
    trial = simulate_trial(layout, duration_s=samples / 1000 + 0.05, rate_hz=1000, mass_kg=10.0, period_s=2.0, seed=1)
    import tempfile

    from ifdt_cli.io import write_log

    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "trial.csv"
        write_log(log, trial.streams, layout)
        read = load_trial(log, layout)
    keep = np.all(np.isfinite(read.forces), axis=(1, 2))
    contacts = layout.contacts()
    y = contacts.metric(read.forces[keep], read.torques[keep])[:samples]
    r = layout.contact_positions
    embedding = wrench_embedding(contacts.models, contacts.normals, layout.dims)
    _, s, vt = np.linalg.svd(embedding.T)
    model_rows = vt[int(np.sum(s > 1e-12)):]          # zero on what the contacts transmit
    w = np.vstack([wrench_grasp_matrix((r - r.mean(axis=0)) / contacts.length_m), model_rows])
    basis = wrench_null_space_basis(r, contacts.models, contacts.normals, contacts.length_m)
    return y, r, w, basis


def random_configurations(count: int, dims: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """count grasps of 3-5 contacts: positions (N, dims) [m] at random angles on a 2.5 cm cylinder
    (3-D: heights within +-1 cm) and forces (N, dims) [N] pressing inward (1-5 N) with tangential
    parts within a friction cone of 0.9. Seeds fixed."""
    rng = np.random.default_rng([seed, dims])
    out = []
    while len(out) < count:
        n = int(rng.integers(3, 6))
        angle = np.sort(rng.uniform(0.0, 2.0 * np.pi, n))
        if np.min(np.diff(np.r_[angle, angle[0] + 2.0 * np.pi])) < 0.3:
            continue        # pads that overlap
        radial = np.column_stack([np.cos(angle), np.sin(angle)])
        positions = 0.025 * radial
        inward = -radial
        if dims == 3:
            positions = np.column_stack([positions, rng.uniform(-0.01, 0.01, n)])
            inward = np.column_stack([inward, np.zeros(n)])
        press = rng.uniform(1.0, 5.0, n)
        tangent = rng.normal(size=(n, dims))
        tangent -= np.sum(tangent * inward, axis=1, keepdims=True) * inward
        tangent *= (0.9 * press * rng.uniform(0.0, 1.0, n) / np.linalg.norm(tangent, axis=1))[:, None]
        out.append((press[:, None] * inward + tangent, positions))
    return out


def ours_each(configurations: list[tuple[np.ndarray, np.ndarray]], repeats: int = 3) -> dict:
    """solve_ifdt on each configuration as a call of its own (each sample cold); the best of
    repeats passes."""
    from ifdt_cli.solvers.engine import solve_ifdt

    no_restart = np.zeros(1, dtype=bool)
    for forces, positions in configurations[:5]:
        solve_ifdt(forces[None], positions, no_restart)
    seconds = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        outs = [solve_ifdt(forces[None], positions, no_restart) for forces, positions in configurations]
        seconds = min(seconds, time.perf_counter() - start)
    found = {key: np.array([o.diagnostics[key][0] for o in outs]) for key in ("upper_bound", "certified", "nodes")}
    return {"seconds": seconds, "objective": np.array([np.sum(o.compensating**2) for o in outs]),
            "bound": found["upper_bound"], "optimal": found["certified"], "nodes": found["nodes"]}


def theirs_each(solve: Callable, configurations: list[tuple[np.ndarray, np.ndarray]], time_limit: float) -> dict:
    """theirs on each configuration, with its own grasp matrix."""
    parts = [theirs(solve, forces[None], grasp_matrix(normalised_positions(positions)[0]),
                    null_space_basis(positions), time_limit) for forces, positions in configurations]
    return {"seconds": sum(p["seconds"] for p in parts), "built": sum(p["built"] for p in parts),
            "objective": np.concatenate([p["objective"] for p in parts]),
            "bound": np.concatenate([p["bound"] for p in parts]),
            "optimal": np.concatenate([p["optimal"] for p in parts]),
            "violation": max(p["violation"] for p in parts)}


def ours(forces: np.ndarray, positions: np.ndarray, repeats: int = 3, basis: np.ndarray | None = None) -> dict:
    """solve_ifdt on the whole batch, a warm-up call first; the best of repeats calls (a call takes
    well under a second, where one run on a shared machine is noisy; theirs take minutes).
    basis: the wrench problem's null space (forces are then metric coordinates)."""
    from ifdt_cli.solvers.engine import solve_ifdt

    solve_ifdt(forces[:20], positions, np.zeros(20, dtype=bool), basis=basis)
    seconds = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        out = solve_ifdt(forces, positions, np.zeros(len(forces), dtype=bool), basis=basis)
        seconds = min(seconds, time.perf_counter() - start)
    return {"seconds": seconds, "objective": np.sum(out.compensating**2, axis=(1, 2)),
            "bound": out.diagnostics["upper_bound"], "optimal": out.diagnostics["certified"]}


def theirs(solve: Callable, forces: np.ndarray, w: np.ndarray, basis: np.ndarray, time_limit: float) -> dict:
    """Each sample as its own model; the solve calls timed, model building apart."""
    answers, built, seconds = [], 0.0, 0.0
    for force in forces:
        start = time.perf_counter()
        answer, build = solve(force, w, time_limit)
        seconds += time.perf_counter() - start - build
        built += build
        answers.append(answer)
    bound, optimal, points = (np.array(column) for column in zip(*answers))
    fc = points.reshape(forces.shape)
    violation = float(np.max(np.sum(fc**2, axis=2) - np.sum(forces * fc, axis=2)))
    return {"seconds": seconds, "built": built, "objective": made_feasible(forces, basis, points), "bound": bound,
            "optimal": optimal, "violation": max(violation, 0.0)}


def main() -> None:
    from rich.console import Console
    from rich.table import Table

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--time-limit", type=float, default=10.0, help="seconds per sample for SCIP and Gurobi")
    parser.add_argument("--stride", type=int, default=1,
                        help="every stride-th sample of a longer trial (ours then cannot follow one sample to the "
                             "next; the first 0.3 s of a trial is easier than its average)")
    parser.add_argument("--random", type=int, choices=(2, 3), help="random configurations of 3-5 contacts in 2-D or "
                        "3-D instead of the dyad's samples, each its own grasp")
    parser.add_argument("--layout", default=None, choices=("handles-2", "soft-fingers-3"),
                        help="wrench samples of this layout instead of the dyad's forces")
    args = parser.parse_args()
    if args.random:
        configurations = random_configurations(args.samples, args.random)
        count = len(configurations)
        mine = ours_each(configurations)

        def solve_all(solve: Callable) -> dict:
            return theirs_each(solve, configurations, args.time_limit)
        what = f"{count:,} random configurations of 3-5 contacts in {args.random}-D, each solved cold"
    else:
        wrench = None
        if args.layout:
            forces, positions, w, wrench = wrench_samples(args.layout, args.samples * args.stride)
            basis = wrench
        else:
            forces, positions = trial_forces("dyad", args.samples * args.stride)
            w, basis = grasp_matrix(normalised_positions(positions)[0]), null_space_basis(positions)
        forces = forces[::args.stride]
        count = len(forces)
        mine = ours(forces, positions, basis=wrench)

        def solve_all(solve: Callable) -> dict:
            return theirs(solve, forces, w, basis, args.time_limit)
        spread = f", every {args.stride}th" if args.stride > 1 else ""
        trial = f"{args.layout} wrenches" if args.layout else "dyad"
        what = f"simulated 1 kHz {trial} ({count:,} samples{spread})"
    table = Table(title=f"Certified IFDT, {what}, ours beside SCIP and Gurobi: "
                        f"one thread, gap {GAP:g}, at most {args.time_limit:g} s per sample; their seconds are the "
                        "solve calls alone, model building (build s) apart")
    for column in ("solver", "samples", "seconds", "build s", "samples/s", "optimal", "objective vs ours",
                   "bound vs ours", "ours faster"):
        table.add_column(column, justify="left" if column == "solver" else "right")
    table.add_row("ours", f"{count:,}", f"{mine['seconds']:.3f}", "", f"{count / mine['seconds']:,.1f}",
                  f"{np.mean(mine['optimal']):.1%}", "", "", "")
    notes = []
    for name, make in (("SCIP", lambda: solve_scip), ("Gurobi", gurobi_solver)):
        try:
            result = solve_all(make())
        except Exception as err:  # not installed, no licence, a failed solve: the row is left out, and why
            notes.append(f"{name} skipped: {type(err).__name__}: {err}")
            continue
        # relative to ours (a zero of ours, where no compensating force is possible, as 1e-12 N^2)
        better = np.max((result["objective"] - mine["objective"]) / np.maximum(mine["objective"], 1e-12))
        tighter = np.max((mine["bound"] - result["bound"]) / np.maximum(mine["bound"], 1e-12))
        above = np.max((result["objective"] - mine["bound"]) / np.maximum(mine["bound"], 1e-12))
        rate = count / result["seconds"]
        table.add_row(name, f"{count:,}", f"{result['seconds']:.2f}", f"{result['built']:.2f}", f"{rate:,.1f}",
                      f"{np.mean(result['optimal']):.1%}", f"{better:+.1e}", f"{tighter:+.1e}",
                      f"{count / mine['seconds'] / rate:,.0f}x")
        notes.append(f"{name}: its points exceed a ball by up to {result['violation']:.0e} N^2; made feasible, "
                     f"largest (|f_c|^2 - our bound) / our bound: {above:+.1e}")
    console = Console(width=120)
    console.print(table)
    for line in notes:
        console.print(line)


if __name__ == "__main__":
    main()
