"""Grasp matrix and its null space (paper eqs. 2-3), for point contacts and for contacts that
transmit a torque.

Positions are contact points in the object frame [m], shape (N, d) with d = 2 (planar) or 3.
Force vectors are stacked contact by contact: f = [f_1, ..., f_N], shape (N*d,). Contacts that
transmit a torque use metric coordinates y_i = (f_i, tau_i / L) per contact (docs/design.md,
section 10): D = 6 values in space, 3 in the plane (fx, fy, tau_z / L).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np


def grasp_matrix(contact_positions: np.ndarray) -> np.ndarray:
    """W = [I ... I; R_1 ... R_N] (eq. 2), shape (3, 2N) for d = 2 or (6, 3N) for d = 3."""
    r = np.asarray(contact_positions, dtype=float)
    n, d = r.shape
    # built at once, not block by block: a cold call of the solver builds one (docs/performance.md,
    # Cold samples and the anchors)
    # (the identity blocks set by slices: np.tile costs as much as all the rest)
    if d == 2:
        w = np.zeros((3, 2 * n))
        w[0, 0::2] = w[1, 1::2] = 1.0
        w[2, 0::2], w[2, 1::2] = -r[:, 1], r[:, 0]  # tau_z = x f_y - y f_x
        return w
    w = np.zeros((6, 3 * n))
    force = w[0:3].reshape(3, n, 3)
    force[0, :, 0] = force[1, :, 1] = force[2, :, 2] = 1.0
    torque = w[3:6].reshape(3, n, 3)  # torque[:, i] is r_i's cross-product matrix
    x, y, z = r.T
    torque[0, :, 1], torque[0, :, 2] = -z, y
    torque[1, :, 0], torque[1, :, 2] = z, -x
    torque[2, :, 0], torque[2, :, 1] = -y, x
    return w


def normalised_positions(contact_positions: np.ndarray) -> tuple[np.ndarray, float]:
    """Positions centred on their mean and divided by their RMS distance to it.

    The null space of W is invariant under a shift of the object frame (the CFs sum to zero),
    and scaling lengths only rescales the torque rows, so this changes no decomposition while
    keeping W well conditioned whatever the units.
    """
    r = np.asarray(contact_positions, dtype=float)
    centred = r - r.mean(axis=0)
    scale = float(np.sqrt((centred**2).sum(axis=1).mean()))
    return centred / (scale if scale > 0 else 1.0), scale


def null_space_basis(contact_positions: np.ndarray, rtol: float = 1e-10) -> np.ndarray:
    """Orthonormal basis of {f_c : W f_c = 0}, shape (N*d, m).

    m = d*N - rank(W): e.g. 3 for three contacts in the plane or in space, 6 for four in space,
    1 for two contacts (the CF pair along the line joining them).
    """
    r, _ = normalised_positions(contact_positions)
    w = grasp_matrix(r)
    _, s, vt = np.linalg.svd(w)
    rank = int(np.sum(s > rtol * max(s[0], 1.0)))
    return vt[rank:].T.copy()


def contact_blocks(basis: np.ndarray, dims: int) -> np.ndarray:
    """The rows of the basis that belong to each contact: A_i with f_c,i = A_i z, shape (N, d, m)."""
    return basis.reshape(basis.shape[0] // dims, dims, basis.shape[1])


def pair_tensions(contact_positions: np.ndarray, pairs: Sequence[tuple[int, int]] | None = None) -> np.ndarray:
    """The pair tension directions as contact forces, shape (N*d, P), one column per pair.

    Column p of pair (i, j) holds e_ij = (r_j - r_i) / |r_j - r_i| at contact i and -e_ij at
    contact j: equal and opposite forces on the line through the two contacts, so W @ column = 0.
    pairs: 0-based (i, j); default every pair i < j in lexicographic order. Coincident contacts
    give a zero column (their line is undefined).
    """
    r = np.asarray(contact_positions, dtype=float)
    n, d = r.shape
    if pairs is None:
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    columns = np.zeros((n, d, len(pairs)))
    for p, (i, j) in enumerate(pairs):
        gap = r[j] - r[i]
        length = float(np.linalg.norm(gap))
        if length > 1e-9 * max(float(np.abs(r).max()), 1e-300):
            columns[i, :, p] = gap / length
            columns[j, :, p] = -gap / length
    return columns.reshape(n * d, len(pairs))


def linkage_singular(contact_positions: np.ndarray, rtol: float = 1e-9) -> bool:
    """Whether the Virtual Linkage grasp description of Williams and Khatib is singular.

    That description stacks the resultant wrench (W) and one tension per pair of contacts
    (E^T, see :func:`pair_tensions`). The tensions are internal forces (W E = 0), so [W; E^T] has
    full rank d N exactly when the tensions span the whole null space of W, i.e. every internal
    force of the layout is a combination of pair tensions. They do not, and this returns True,
    when rank(E) < d N - rank(W): four coplanar contacts in space (the tensions stay in the
    plane, missing the out-of-plane squeeze, rank 5 < 6), collinear or coincident contacts.
    Geometry only; positions are normalised first, so the answer does not depend on units.
    """
    r, _ = normalised_positions(contact_positions)
    internal = null_space_basis(r).shape[1]
    if internal == 0:           # a single contact: no internal force to represent
        return False
    s = np.linalg.svd(pair_tensions(r), compute_uv=False)
    rank = int(np.sum(s > rtol * s[0])) if s[0] > 0 else 0
    return rank < internal


#: layouts whose null-space basis :func:`layout_basis` keeps (a process sees a few at a time)
BASIS_CACHE = 64


def layout_basis(contact_positions: np.ndarray, models: Sequence[str] | None = None,
                 normals: np.ndarray | None = None, length_m: float | None = None) -> np.ndarray:
    """The null-space basis of a layout, computed once per distinct layout and copied out.

    Parameters
    ----------
    contact_positions : (N, d) ndarray
        Contact points [m, object frame].
    models, normals, length_m : optional
        The contact models (N,), their inward normals (N, 3) [object frame] and the metric's
        length [m] where contacts transmit torques; None: point contacts.

    Returns
    -------
    (N*d, m) or (N*D, m) ndarray
        :func:`null_space_basis`, or :func:`wrench_null_space_basis` where models is given: the
        same values, a fresh array the caller may change. A decomposition call of one sample
        would otherwise spend a sixth of its time on this SVD (docs/performance.md, Cold
        samples and the anchors; Online decomposition).
    """
    r = np.ascontiguousarray(contact_positions, dtype=float)
    if models is None:
        return _basis(r.tobytes(), r.shape, None, None, None).copy()
    n = np.ascontiguousarray(normals, dtype=float)
    return _basis(r.tobytes(), r.shape, tuple(models), n.tobytes(), float(length_m)).copy()


@lru_cache(maxsize=BASIS_CACHE)
def _basis(positions: bytes, shape: tuple[int, ...], models: tuple[str, ...] | None, normals: bytes | None,
           length_m: float | None) -> np.ndarray:
    r = np.frombuffer(positions).reshape(shape)
    if models is None:
        return null_space_basis(r)
    return wrench_null_space_basis(r, models, np.frombuffer(normals).reshape(-1, 3), length_m)


#: the contact models of a layout's pads: what each can transmit besides its force
CONTACT_MODELS = ("point", "soft_finger", "wrench")


def torque_axes(model: str, normal: np.ndarray, dims: int) -> np.ndarray:
    """Orthonormal columns spanning the torques a contact of this model can transmit.

    Shape (3, k) in space, (1, k) in the plane (tau_z only): k = 0 for a point contact, 1 for a
    soft finger in space (its normal), 3 (1 planar) for a wrench contact. In the plane a soft
    finger's normal lies in the plane, so it transmits no moment about z: like a point contact.
    """
    rows = 3 if dims == 3 else 1
    if model == "wrench":
        return np.eye(rows)
    if model == "soft_finger" and dims == 3:
        n = np.asarray(normal, dtype=float)[:3]
        return (n / np.linalg.norm(n))[:, None]
    return np.zeros((rows, 0))


def wrench_embedding(models: Sequence[str], normals: np.ndarray, dims: int) -> np.ndarray:
    """E with y = E x: the metric coordinates (N*D,) of the wrenches the contacts can transmit,
    from free coordinates x (the force, then one per torque axis of :func:`torque_axes`).
    Orthonormal columns, block diagonal by contact; shape (N*D, K)."""
    size = 6 if dims == 3 else 3
    blocks = []
    for model, normal in zip(models, np.asarray(normals, dtype=float)):
        axes = torque_axes(model, normal, dims)
        block = np.zeros((size, dims + axes.shape[1]))
        block[:dims, :dims] = np.eye(dims)
        block[dims:, dims:] = axes
        blocks.append(block)
    rows = sum(b.shape[0] for b in blocks)
    embedding = np.zeros((rows, sum(b.shape[1] for b in blocks)))
    r = c = 0
    for block in blocks:
        embedding[r:r + block.shape[0], c:c + block.shape[1]] = block
        r, c = r + block.shape[0], c + block.shape[1]
    return embedding


def wrench_grasp_matrix(scaled_positions: np.ndarray) -> np.ndarray:
    """The object wrench (sum f_i, sum p_i x f_i + tau_i / L) in metric coordinates y_i =
    (f_i, tau_i / L), from positions p_i = r_i / L; shape (6, 6N) in space, (3, 3N) planar
    (rows fx, fy, tau_z / L). Its torque rows are those of the wrench divided by L."""
    p = np.asarray(scaled_positions, dtype=float)
    n, d = p.shape
    forces = grasp_matrix(p)                   # (3 or 6, N*d): the forces' resultant and moment
    size = 6 if d == 3 else 3
    w = np.zeros((size, size * n))
    for i in range(n):
        w[:, size * i: size * i + d] = forces[:, d * i: d * i + d]
        w[d:, size * i + d: size * (i + 1)] = np.eye(size - d)
    return w


def wrench_null_space_basis(contact_positions: np.ndarray, models: Sequence[str], normals: np.ndarray,
                            length_m: float, rtol: float = 1e-10) -> np.ndarray:
    """Orthonormal basis of the compensating wrenches in metric coordinates, shape (N*D, m).

    Its columns y satisfy W y = 0 (no net force, no net moment) and the contact models (no
    torque at a point contact, only along the normal at a soft finger): y = E x with E from
    :func:`wrench_embedding` and W E x = 0. The rows of a torque a contact cannot transmit are
    exactly zero. Positions are centred (the null space does not depend on the origin) and
    divided by length_m [m], the characteristic length L of the metric.
    """
    r = np.asarray(contact_positions, dtype=float)
    dims = r.shape[1]
    embedding = wrench_embedding(models, normals, dims)
    w = wrench_grasp_matrix((r - r.mean(axis=0)) / length_m) @ embedding
    _, s, vt = np.linalg.svd(w)
    rank = int(np.sum(s > rtol * max(s[0], 1.0)))
    return embedding @ vt[rank:].T
