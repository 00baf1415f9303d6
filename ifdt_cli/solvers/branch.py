"""Branch and bound on the Shor relaxation, for samples where the relaxation alone is not tight.

Where the Shor bound stays above the best point, its multipliers leave M - I singular: some
direction v has no curvature left to spend. A slab l <= v . z <= u implies the valid quadratic
constraint (v . z - l)(v . z - u) <= 0, whose multiplier adds curvature exactly along v, and the
narrower the slab the more. So the search space is cut into slabs (and slabs of slabs, along the
next deficient direction), each bounded by the same compiled Shor dual with the slab constraints
added; the best of all nodes' bounds is a proven bound, and the nodes' candidates are feasible
points. It stops when the bound meets the best point (certified) or after a budget of nodes.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from .problem import ray_to_boundary
from .relaxation import FLOOR, MAX_ITER, POLISH_BELOW, TAU_FACTOR, TAU_START

#: two slab directions closer than this (|cos|) are treated as the same one
SAME_DIRECTION = 0.95
#: nodes keep M - I inside its domain with a log det barrier too: their dual optima often lie on
#: its boundary, where the multiplier barrier alone stalls (measured: 37 of 37 hard dyad samples
#: certified with it, 28 without)
NODE_LOGDET = True
#: a node's bound is needed to well within the certificate's gap (1e-6), not to the root's 1e-10
NODE_PATH_GAP = 1e-8
#: a slab narrower than this fraction of the search radius is not cut again along its direction
THIN = 1e-3


@dataclass(frozen=True)
class Node:
    """A part of the search space: slabs (direction v (m,), lower, upper) on v . z."""

    slabs: tuple[tuple[np.ndarray, float, float], ...]


@dataclass(frozen=True)
class Sample:
    """One normalised sample's ball constraints in the kernel's form, built once."""

    blocks: np.ndarray
    forces: np.ndarray
    gram: np.ndarray      # (N, m, m) G_i
    lin: np.ndarray       # (N, m) c_i

    @classmethod
    def of(cls, blocks: np.ndarray, forces: np.ndarray) -> "Sample":
        return cls(blocks, forces, np.einsum("ndm,ndk->nmk", blocks, blocks), np.einsum("ndm,nd->nm", blocks, forces))


def _bound(sample: Sample, node: Node, radius: float):
    """Shor bound of the node, its candidate (feasible for the original problem) and the
    direction of least curvature left by its multipliers that is not cut thin already."""
    from .kernel import shor_path

    n, m = sample.lin.shape
    k = len(node.slabs)
    gram = np.empty((n + k, m, m))
    lin = np.empty((1, n + k, m))
    const = np.zeros((1, n + k))
    gram[:n], lin[0, :n] = sample.gram, sample.lin
    for j, (v, lower, upper) in enumerate(node.slabs):
        gram[n + j] = np.outer(v, v)
        lin[0, n + j] = (lower + upper) * v
        const[0, n + j] = lower * upper
    live = np.einsum("kmm->k", gram) > 1e-14
    phi, y, mu, _ = shor_path(gram, lin, const, live, MAX_ITER, NODE_PATH_GAP, FLOOR, TAU_FACTOR, TAU_START,
                              POLISH_BELOW, NODE_LOGDET)
    blocks, forces = sample.blocks, sample.forces
    candidate = ray_to_boundary(blocks, forces[None], y)[0]
    curvature = np.einsum("k,kmj->mj", mu[0], gram) - np.eye(m)
    if not np.all(np.isfinite(curvature)):    # the node's relaxation broke down: bound only
        return float(phi[0]), candidate, y[0], np.eye(m)[0]
    _, vectors = np.linalg.eigh(curvature)
    # the least-curved direction that is not already cut thin in this node
    thin = [v for v, lower, upper in node.slabs if upper - lower < THIN * radius]
    for k in range(m):
        if all(abs(vectors[:, k] @ v) < SAME_DIRECTION for v in thin):
            return float(phi[0]), candidate, y[0], vectors[:, k]
    return float(phi[0]), candidate, y[0], vectors[:, 0]


def _children(node: Node, direction: np.ndarray, at: np.ndarray, radius: float) -> list[Node]:
    """Split the node along `direction` (an existing slab if one is that way) at the point `at`."""
    for k, (v, lower, upper) in enumerate(node.slabs):
        if abs(v @ direction) > SAME_DIRECTION:
            cut = 0.5 * (lower + upper)
            rest = node.slabs[:k] + node.slabs[k + 1:]
            return [Node(rest + ((v, lower, cut),)), Node(rest + ((v, cut, upper),))]
    v = direction / np.linalg.norm(direction)
    cut = float(np.clip(v @ at, -0.9 * radius, 0.9 * radius))
    return [Node(node.slabs + ((v, -radius, cut),)), Node(node.slabs + ((v, cut, radius),))]


def branch_and_bound(blocks: np.ndarray, forces: np.ndarray, best: np.ndarray, upper_bound: float,
                     nodes: int, gap: float) -> tuple[np.ndarray, float, int]:
    """Tighten one normalised sample's bound and improve its point.

    blocks (N, d, m), forces (N, d), best (m,) a feasible point, upper_bound a proven bound.
    Returns the best point, a proven bound (never above upper_bound) and the nodes spent.
    """
    radius = float(np.sqrt(max(upper_bound, 0.0))) * (1 + 1e-9)   # |z| <= radius on the set
    best_value = float(best @ best)
    sample = Sample.of(blocks, forces)
    root = Node(())
    bound, candidate, y, direction = _bound(sample, root, radius)
    if candidate @ candidate > best_value:
        best, best_value = candidate, float(candidate @ candidate)
    open_nodes = [(-min(bound, upper_bound), 0, root, y, direction)]
    counter, spent, pruned = 1, 1, -np.inf
    while open_nodes and spent < nodes:
        top = -open_nodes[0][0]
        if top - best_value <= gap * max(top, FLOOR):
            break
        _, _, node, at, direction = heapq.heappop(open_nodes)
        for child in _children(node, direction, at, radius):
            bound, candidate, y, next_direction = _bound(sample, child, radius)
            spent += 1
            value = float(candidate @ candidate)
            if value > best_value:
                best, best_value = candidate, value
            if bound > best_value * (1 + 0.1 * gap):
                heapq.heappush(open_nodes, (-min(bound, top), counter, child, y, next_direction))
                counter += 1
            else:
                pruned = max(pruned, min(bound, top))   # closed, but its bound still counts
    proven = max([-entry[0] for entry in open_nodes] + [pruned, best_value])
    return best, min(proven, upper_bound), spent
