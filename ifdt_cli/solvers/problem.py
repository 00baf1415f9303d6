"""The IFDT problem in null-space coordinates, normalised, shared by every IFDT solver.

With f_c = N z (N an orthonormal basis of the null space of W, eq. 10) and A_i the rows of N that
belong to contact i, IFDT (eqs. 9-11) reads: maximise |z|^2 subject to
g_i(z) = |A_i z|^2 - f_i . A_i z <= 0 for every contact i (the ball of centre f_i/2, radius |f_i|/2).
Positions are centred and scaled (the null space does not change) and each sample's forces are
divided by their largest contact force (the problem is 2-homogeneous in f), so forces of 1e-150 N
and 1e150 N are solved alike. A contact whose force is zero (relative to the largest, below
ZERO_FORCE) can only take f_c,i = 0: it is eliminated from the basis. So is a contact whose force
is subnormal (below SUBNORMAL N, about 2.2e-308): such a number carries too few bits for a
compensating force of the same size to meet the constraints, and f_c,i = 0 meets them exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..grasp import contact_blocks, layout_basis

#: contact forces below this fraction of the sample's largest are treated as exactly zero
ZERO_FORCE = 1e-12
#: contact forces below this magnitude [N] are subnormal doubles, treated as exactly zero
SUBNORMAL = float(np.finfo(float).tiny)
#: gap at which a sample counts as certified (the `certified` column of the results)
CERTIFIED_GAP = 1e-6
#: the "tiny" of the gap's denominator, relative to the square of the largest contact force: a
#: bound below it is zero to rounding (the objective of a normalised sample is of order 1)
TINY_BOUND = 1e-12


@dataclass(frozen=True)
class Group:
    """Samples that share one reduced null-space basis (same set of zero-force contacts).

    index: (S,) positions of these samples in the batch. blocks: (N, d, m) A_i.
    forces: (S, N, d) normalised forces (largest contact force 1). scale: (S,) [N] the divisor.
    zero: (N,) bool, the contacts held at zero force (their forces are exactly 0).
    """

    index: np.ndarray
    basis: np.ndarray
    blocks: np.ndarray
    forces: np.ndarray
    scale: np.ndarray
    zero: np.ndarray


def contact_norms(forces: np.ndarray) -> np.ndarray:
    """|f_i| per sample and contact, (S, N) [N], without overflow or underflow in the squares
    (a plain norm is inf for components above ~1e154 N and 0 below ~1e-162 N)."""
    big = np.abs(forces).max(axis=2)
    safe = np.where(big > 0, big, 1.0)
    with np.errstate(over="ignore"):  # inf only for a norm beyond the float range (~1.8e308 N)
        unit = forces / safe[:, :, None]
        return big * np.sqrt((unit * unit).sum(axis=2))   # np.linalg.norm's own sum, without its checks


def force_scale(forces: np.ndarray, norms: np.ndarray | None = None) -> np.ndarray:
    """Largest contact force magnitude per sample, (S,) [N]; 1 where all forces are zero, the
    largest component where that magnitude is beyond the float range. norms: contact_norms of
    the forces, where known already."""
    scale = (contact_norms(forces) if norms is None else norms).max(axis=1)
    finite = np.isfinite(scale)
    if not finite.all():
        scale = np.where(finite, scale, np.abs(forces).max(axis=(1, 2)))
    return np.where(scale > 0, scale, 1.0)


def reduced_basis(basis: np.ndarray, dims: int, zero_contacts: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the null-space vectors whose blocks vanish at the given contacts."""
    if not zero_contacts.any():
        return basis
    blocks = contact_blocks(basis, dims)
    constraint = blocks[zero_contacts].reshape(-1, basis.shape[1])
    _, s, vt = np.linalg.svd(constraint)
    rank = int(np.sum(s > 1e-10))
    reduced = contact_blocks(basis @ vt[rank:].T, dims)
    reduced[zero_contacts] = 0.0  # exactly: such a contact can take no compensating force at all
    return reduced.reshape(basis.shape[0], -1)


def split_groups(forces: np.ndarray, contact_positions: np.ndarray,
                 basis: np.ndarray | None = None) -> list[Group]:
    """Normalise a batch and group its samples by their zero-force contacts.

    forces: (S, N, D) per contact; D is the spatial dimension for point contacts, whose basis is
    the null space of the grasp matrix of contact_positions (N, d) [m]. For contacts that
    transmit torques, forces are metric coordinates (f_i, tau_i / L) and basis (N*D, m) is
    :func:`ifdt_cli.grasp.wrench_null_space_basis`: norms, zero contacts and the scale are then
    in the metric, and nothing else changes.
    """
    dims = forces.shape[2]
    if basis is None:
        basis = layout_basis(contact_positions)
    norms = contact_norms(forces)
    scale = force_scale(forces, norms)
    normalised = forces / scale[:, None, None]
    zero = (norms <= ZERO_FORCE * scale[:, None]) | (norms < SUBNORMAL)
    if zero.any():
        normalised = np.where(zero[:, :, None], 0.0, normalised)
        patterns, inverse = np.unique(zero, axis=0, return_inverse=True)
        indices = [np.flatnonzero(inverse.ravel() == k) for k in range(len(patterns))]
    else:   # the usual batch: one group (np.unique alone costs a single-sample call ~10% of its time)
        patterns, indices = zero[:1], [np.arange(zero.shape[0])]
    groups = []
    for pattern, index in zip(patterns, indices):
        b = reduced_basis(basis, dims, pattern)
        every = index.size == scale.size   # the group is the batch: its arrays as they are (C order for the kernels)
        groups.append(Group(index=index, basis=b, blocks=contact_blocks(b, dims),
                            forces=np.ascontiguousarray(normalised) if every else normalised[index],
                            scale=scale if every else scale[index], zero=pattern))
    return groups


def ray_to_boundary(blocks: np.ndarray, forces: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The point of the feasible set farthest along the ray through z: t*(u) u, u = z/|z|.

    t*(u) = min_i (f_i . A_i u) / |A_i u|^2 over contacts with A_i u != 0, and 0 if any of
    those has f_i . A_i u < 0 (docs/design.md, section 6.2). The set is convex and contains 0, so the result
    is feasible and at least as good as z whenever z is feasible. Shape (S, m).
    """
    length = np.sqrt((z * z).sum(axis=1))
    u = z / np.where(length > 0, length, 1.0)[:, None]
    x = np.einsum("ndm,sm->snd", blocks, u)
    quad = (x * x).sum(axis=2)
    lin = (forces * x).sum(axis=2)
    counts = quad > 1e-24
    ratio = np.where(counts, lin / np.where(counts, quad, 1.0), np.inf)
    t = ratio.min(axis=1)
    t = np.where(np.isfinite(t) & (t > 0) & (length > 0), t, 0.0)
    return t[:, None] * u


def relative_gap(upper_bound: np.ndarray, objective: np.ndarray, scale: np.ndarray | float = 1.0) -> np.ndarray:
    """(upper_bound - objective) / max(upper_bound, tiny), clipped at 0; scale [N] is the largest
    contact force (1 for normalised samples)."""
    if isinstance(scale, float):   # the same doubles as below, without two array operations
        floor = max(TINY_BOUND * (scale * scale), 1e-300)
    else:
        floor = np.maximum(TINY_BOUND * np.asarray(scale, dtype=float) ** 2, 1e-300)
    return np.maximum(upper_bound - objective, 0.0) / np.maximum(upper_bound, floor)
