"""The solver's two wrench-only steps: the root's warm dual polish from the previous sample, and
the basins' cold starts by corner_ascend (docs/design.md, section 10)."""

import numpy as np

from ifdt_cli.contacts import Contacts
from ifdt_cli.grasp import wrench_null_space_basis
from ifdt_cli.solvers.kernels.basins import corner_ascend
from ifdt_cli.solvers.kernels.local import ASCENT_ROUNDS, ascend, contact_terms, follow, live_contacts_of, ray_point
from ifdt_cli.solvers.problem import split_groups
from ifdt_cli.solvers.relaxation import shor_bound


def smooth_group(seed, models, samples=300):
    """A trial's normalised group: contacts of the given models at random places, their forces and
    torques moving smoothly (1 kHz, 0.5 Hz) under a little noise."""
    rng = np.random.default_rng(seed)
    n = len(models)
    r = rng.normal(size=(n, 3)) * 0.05
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    contacts = Contacts(models=tuple(models), normals=normals, length_m=float(np.sqrt(np.mean(
        np.sum((r - r.mean(axis=0)) ** 2, axis=1)))))
    t = np.arange(samples)[:, None, None] / 1000.0
    f = rng.normal(size=(n, 3)) * 5.0 + 2.0 * np.sin(np.pi * t + rng.uniform(0, 6, (n, 3)))
    tau = rng.normal(size=(n, 3)) * 0.2 + 0.05 * np.sin(np.pi * t + rng.uniform(0, 6, (n, 3)))
    f = f + rng.normal(size=f.shape) * 0.01
    y = contacts.metric(f, contacts.transmitted(tau))
    basis = wrench_null_space_basis(r, contacts.models, contacts.normals, contacts.length_m)
    return split_groups(y, r, basis)[0]


def test_the_warm_root_keeps_valid_bounds_and_the_tight_samples_in_fewer_steps():
    """Every warm bound lies above the cold path's feasible point (and the other way round), a
    sample the cold path makes tight is tight warm too, at the same point; and the warm polish
    does fire: far fewer Newton steps in all."""
    for seed, models in ((1, ("wrench", "wrench")), (2, ("soft_finger",) * 3), (3, ("wrench", "point", "soft_finger"))):
        group = smooth_group(seed, models)
        follows = np.r_[False, np.ones(group.forces.shape[0] - 1, dtype=bool)]
        cold = shor_bound(group.blocks, group.forces, follows=follows)
        warm = shor_bound(group.blocks, group.forces, follows=follows, warm=True)
        cold_value = np.sum(cold.candidate ** 2, axis=1)
        warm_value = np.sum(warm.candidate ** 2, axis=1)
        assert np.all(warm.upper_bound >= cold_value * (1 - 1e-12))
        assert np.all(cold.upper_bound >= warm_value * (1 - 1e-12))
        tight = cold.upper_bound - cold_value <= 1e-9 * cold.upper_bound
        assert tight.mean() > 0.9, models
        assert np.all(warm.upper_bound[tight] - warm_value[tight] <= 1e-9 * warm.upper_bound[tight])
        assert np.allclose(warm.candidate[tight], cold.candidate[tight], rtol=0, atol=1e-7)
        assert np.sum(warm.iterations) < 0.5 * np.sum(cold.iterations), models


def test_corner_ascend_ends_on_feasible_local_maxima_below_the_certified_bound():
    """From random starts (the root's point moved at random by its own length) on soft fingers
    and handles: every point corner_ascend calls a local maximum is feasible, is one Newton on its own active set confirms (local.follow, unmoved), and
    lies below the sample's proven bound; and it verifies at least as many starts as ascend."""
    rng = np.random.default_rng(7)
    verified = {"corner": 0, "ascend": 0}
    for seed, models in ((2, ("soft_finger",) * 3), (4, ("soft_finger",) * 3), (1, ("wrench", "wrench"))):
        group = smooth_group(seed, models, samples=40)
        root = shor_bound(group.blocks, group.forces)
        blocks = group.blocks
        n, _, m = blocks.shape
        live = live_contacts_of(blocks)
        for k in range(0, 40, 8):
            forces = np.ascontiguousarray(group.forces[k])
            size = np.linalg.norm(root.candidate[k])
            for _ in range(6):
                start = np.empty(m)
                ray_point(blocks, forces, root.candidate[k] + rng.normal(size=m) * size, start)
                point = start.copy()
                value, kkt = corner_ascend(blocks, forces, live, point, ASCENT_ROUNDS)
                verified["ascend"] += ascend(blocks, forces, live, start.copy(), ASCENT_ROUNDS)[1]
                if not kkt:
                    continue
                verified["corner"] += 1
                g, v = np.empty(n), np.empty((n, m))
                contact_terms(blocks, forces, point, g, v)
                assert np.all(g <= 1e-12 * value)
                assert value <= root.upper_bound[k] * (1 + 1e-9)
                again = point.copy()
                reached, confirmed = follow(blocks, forces, live, again, 0)
                assert confirmed and abs(reached - value) <= 1e-10 * value
                assert np.linalg.norm(again - point) <= 1e-7 * np.sqrt(value)
    assert verified["corner"] >= verified["ascend"] > 0
