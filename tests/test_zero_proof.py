"""The compiled proof that f_c = 0 is the only feasible point (kernels/zero.py): it bounds every
feasible point, and it certifies such samples without a tree and without the LP."""

import numpy as np

from ifdt_cli.contacts import Contacts
from ifdt_cli.grasp import wrench_null_space_basis
from ifdt_cli.methods import decompose
from ifdt_cli.solvers import engine
from ifdt_cli.solvers.engine import solve_ifdt
from ifdt_cli.solvers.kernels.local import ASCENT_ROUNDS, ascend, live_contacts_of, ray_point
from ifdt_cli.solvers.kernels.zero import zero_proof
from ifdt_cli.solvers.problem import split_groups


def best_ascent(blocks, forces, rng, starts=20):
    """The best local maximum of ascents from random directions (a feasible |z|^2)."""
    live = live_contacts_of(blocks)
    point = np.empty(blocks.shape[2])
    best = 0.0
    for _ in range(starts):
        ray_point(blocks, forces, rng.normal(size=blocks.shape[2]), point)
        value, _ = ascend(blocks, forces, live, point, ASCENT_ROUNDS)
        best = max(best, value)
    return best


def test_the_zero_proof_bounds_every_feasible_point():
    """On random grasps of point pads (2-D and 3-D) and of wrench contacts, the proof's bound is
    never below a feasible point that ascents find, nor below the certified optimum."""
    rng = np.random.default_rng(5)
    checked = 0
    for k in range(60):
        n, dims = 2 + k % 4, 2 + k % 2
        r = rng.normal(size=(n, dims)) * 0.05
        f = rng.normal(size=(1, n, dims)) * 3.0
        if k % 3 == 2:
            models = tuple(("wrench", "soft_finger", "point")[(k + i) % 3] for i in range(n))
            normals = rng.normal(size=(n, 3))
            normals /= np.linalg.norm(normals, axis=1, keepdims=True)
            contacts = Contacts(models=models, normals=normals, length_m=0.05, dims=dims)
            tau = rng.normal(size=(1, n, 3)) * 0.1
            y = contacts.metric(f, contacts.transmitted(tau))
            basis = wrench_null_space_basis(r, contacts.models, contacts.normals, contacts.length_m)
            group = split_groups(y, r, basis)[0]
            d = solve_ifdt(y, r, np.zeros(1, dtype=bool), basis=basis)
        else:
            group = split_groups(f, r)[0]
            d = solve_ifdt(f, r, np.zeros(1, dtype=bool))
        if group.blocks.shape[2] == 0:
            continue
        proof = zero_proof(group.blocks, group.forces[0])
        found = best_ascent(group.blocks, group.forces[0], rng)
        optimum = float(np.sum(d.compensating[0] ** 2)) / group.scale[0] ** 2
        assert proof >= found * (1 - 1e-12), (k, proof, found)
        assert proof >= optimum * (1 - 1e-12), (k, proof, optimum)
        checked += found > 0
    assert checked > 30


def test_a_sample_whose_only_feasible_point_is_zero_needs_no_tree(monkeypatch):
    """Two pads both pushing along the line from the first to the second (and a wrench case of the
    same kind, a point contact and a soft finger): any compensating pair along that line breaks
    one pad's bound, so f_c = 0. Certified at f_c = 0 without a node, with the LP of the engine
    disabled (before the proof the tree spent its whole budget, its bound tending to 0)."""
    monkeypatch.setattr(engine, "zero_bound", lambda blocks, forces: None)
    r = np.array([[0.0, 0.0], [0.1, 0.0]])
    f = np.array([[[2.0, 1.0], [1.5, -0.5]]])
    d = decompose(f, r, "ifdt")
    assert d.diagnostics["certified"][0]
    assert d.diagnostics["nodes"][0] == 0
    assert np.all(d.compensating[0] == 0.0)
    # a 3-D point pad and soft finger whose forces and torques leave only f_c = 0 as well
    r3 = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    contacts = Contacts(models=("point", "soft_finger"), normals=np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
                        length_m=0.05)
    f3 = np.array([[[2.0, 1.0, 0.5], [1.5, -0.5, 0.2]]])
    tau = np.array([[[0.0, 0.0, 0.0], [0.04, 0.0, 0.0]]])
    d3 = decompose(f3, r3, "ifdt", torques=tau, contacts=contacts)
    assert d3.diagnostics["certified"][0]
    assert d3.diagnostics["nodes"][0] == 0
