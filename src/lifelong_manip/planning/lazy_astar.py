"""Lazy A* over a roadmap: the shortest path first, its edges checked afterwards.

The search treats every edge that is not known to be invalid as free. Once a
shortest path is found, its edges are checked in order from the start; the
first invalid one is removed from the graph (recorded in ``invalid``) and the
search runs again. The loop ends with a path whose edges were all checked, or
with none when the goal can no longer be reached. Edge costs are Euclidean
distances between the nodes' configurations and the heuristic is the
Euclidean distance to the goal, which is admissible and consistent, so each
search returns a shortest path of the remaining graph.
"""

from __future__ import annotations

import heapq
import logging
from collections.abc import Callable, Sequence

import numba as nb
import numpy as np

__all__ = ["astar", "astar_csr", "lazy_astar"]

logger = logging.getLogger(__name__)


def _edge(u: int, v: int) -> tuple[int, int]:
    return (u, v) if u < v else (v, u)


@nb.njit(cache=True)
def _heap_push(keys, vals, size, k, v):
    i = size
    keys[i] = k
    vals[i] = v
    while i > 0:
        p = (i - 1) // 2
        if keys[p] <= keys[i]:
            break
        keys[p], keys[i] = keys[i], keys[p]
        vals[p], vals[i] = vals[i], vals[p]
        i = p
    return size + 1


@nb.njit(cache=True)
def _heap_pop(keys, vals, size):
    v = vals[0]
    size -= 1
    keys[0] = keys[size]
    vals[0] = vals[size]
    i = 0
    while True:
        a, b, m = 2 * i + 1, 2 * i + 2, i
        if a < size and keys[a] < keys[m]:
            m = a
        if b < size and keys[b] < keys[m]:
            m = b
        if m == i:
            break
        keys[m], keys[i] = keys[i], keys[m]
        vals[m], vals[i] = vals[i], vals[m]
        i = m
    return v, size


@nb.njit(cache=True)
def _dist(nodes, a, b):
    s = 0.0
    for k in range(nodes.shape[1]):
        d = nodes[a, k] - nodes[b, k]
        s += d * d
    return np.sqrt(s)


@nb.njit(cache=True)
def astar_csr(nodes, indptr, indices, blocked, start, goal):
    """A* on a CSR graph: the shortest path ``(m,) int64`` from start to goal, empty if none.

    Parameters
    ----------
    nodes : (n, d) float64
        Node configurations; edge costs and the heuristic are Euclidean.
    indptr : (n + 1,) int64
    indices : (e,) int64
        Neighbours of node ``i``: ``indices[indptr[i]:indptr[i + 1]]``.
    blocked : (e,) bool
        Entries of ``indices`` to ignore (both directions of an invalid edge).
    start, goal : int
    """
    n = nodes.shape[0]
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    cap = indices.shape[0] + 2
    keys = np.empty(cap)
    vals = np.empty(cap, dtype=np.int64)
    g[start] = 0.0
    size = _heap_push(keys, vals, 0, _dist(nodes, start, goal), start)
    found = False
    while size > 0:
        u, size = _heap_pop(keys, vals, size)
        if closed[u]:
            continue
        if u == goal:
            found = True
            break
        closed[u] = True
        for e in range(indptr[u], indptr[u + 1]):
            if blocked[e]:
                continue
            v = indices[e]
            if closed[v]:
                continue
            c = g[u] + _dist(nodes, u, v)
            if c < g[v]:
                g[v] = c
                parent[v] = u
                size = _heap_push(keys, vals, size, c + _dist(nodes, v, goal), v)
    if not found:
        return np.empty(0, dtype=np.int64)
    m = 1
    v = goal
    while v != start:
        v = parent[v]
        m += 1
    path = np.empty(m, dtype=np.int64)
    v = goal
    for i in range(m - 1, -1, -1):
        path[i] = v
        v = parent[v]
    return path


def _block(indptr: np.ndarray, indices: np.ndarray, blocked: np.ndarray, u: int, v: int) -> None:
    for a, b in ((u, v), (v, u)):
        row = indices[indptr[a] : indptr[a + 1]]
        blocked[indptr[a] + np.flatnonzero(row == b)] = True


def astar(
    nodes: np.ndarray,
    adjacency: Sequence,
    start: int,
    goal: int,
    invalid: set | None = None,
) -> list[int] | None:
    """Shortest path from ``start`` to ``goal`` avoiding the ``invalid`` edges, or None.

    Parameters
    ----------
    nodes : (n, d) float64
        Configurations of the nodes (joint space, rad).
    adjacency : sequence
        ``adjacency[i]`` is an iterable of the neighbours of node ``i``.
    start, goal : int
        Node indices.
    invalid : set of (int, int), optional
        Edges ``(min, max)`` to leave out.

    Returns
    -------
    list of int or None
        Node indices from ``start`` to ``goal``.
    """
    invalid = invalid if invalid is not None else set()
    goal_q = nodes[goal]
    g = {start: 0.0}
    parent = {start: -1}
    closed: set[int] = set()
    h0 = float(np.linalg.norm(nodes[start] - goal_q))
    heap = [(h0, 0.0, start)]
    while heap:
        _, gu, u = heapq.heappop(heap)
        if u in closed:
            continue
        if u == goal:
            path = [u]
            while parent[path[-1]] >= 0:
                path.append(parent[path[-1]])
            return path[::-1]
        closed.add(u)
        nbrs = np.asarray(adjacency[u], dtype=np.int64)
        if len(nbrs) == 0:
            continue
        q = nodes[nbrs]
        costs = gu + np.linalg.norm(q - nodes[u], axis=1)
        heur = np.linalg.norm(q - goal_q, axis=1)
        for v, c, h in zip(nbrs.tolist(), costs.tolist(), heur.tolist(), strict=True):
            if v in closed or c >= g.get(v, np.inf):
                continue
            if invalid and _edge(u, v) in invalid:
                continue
            g[v] = c
            parent[v] = u
            heapq.heappush(heap, (c + h, c, v))
    return None


def lazy_astar(
    nodes: np.ndarray,
    adjacency: Sequence,
    start: int,
    goal: int,
    edge_valid: Callable[[int, int], bool],
    invalid: set | None = None,
    valid: set | None = None,
    max_iterations: int = 10_000,
) -> list[int] | None:
    """Lazy A*: shortest path, then its edges checked; an invalid edge removed and search again.

    Parameters
    ----------
    nodes : (n, d) float64
        Configurations of the nodes (joint space, rad).
    adjacency : sequence or (indptr, indices)
        ``adjacency[i]`` is an iterable of the neighbours of node ``i`` (edges
        are undirected); or the graph in CSR form, two int arrays ``(n + 1,)``
        and ``(e,)`` with every edge listed in both directions, searched by the
        compiled :func:`astar_csr`.
    start, goal : int
        Node indices.
    edge_valid : callable
        ``edge_valid(u, v) -> bool``, the (costly) check of one edge.
    invalid : set of (int, int), optional
        Edges ``(min(u, v), max(u, v))`` known to be invalid; the edges found
        invalid here are added to it, so the caller can reuse it.
    valid : set of (int, int), optional
        Edges known to be valid (not checked again); the edges found valid are added.
    max_iterations : int
        Most searches before giving up (returns None).

    Returns
    -------
    list of int or None
        A path ``[start, ..., goal]`` whose edges all passed ``edge_valid``, or
        None if none is left.
    """
    n = len(nodes)
    for name, i in (("start", start), ("goal", goal)):
        if not 0 <= int(i) < n:
            raise ValueError(f"{name} must be a node index in [0, {n}), got {i}")
    invalid = invalid if invalid is not None else set()
    valid = valid if valid is not None else set()
    csr = isinstance(adjacency, tuple) and len(adjacency) == 2
    if csr:
        indptr = np.asarray(adjacency[0], dtype=np.int64)
        indices = np.asarray(adjacency[1], dtype=np.int64)
        if indptr.shape != (n + 1,):
            raise ValueError(f"CSR indptr must have shape ({n + 1},), got {indptr.shape}")
        blocked = np.zeros(len(indices), dtype=np.bool_)
        for u, v in invalid:
            _block(indptr, indices, blocked, u, v)
        q = np.ascontiguousarray(nodes, dtype=np.float64)
    for it in range(max_iterations):
        if csr:
            found = astar_csr(q, indptr, indices, blocked, int(start), int(goal))
            path = found.tolist() if len(found) else None
        else:
            path = astar(nodes, adjacency, start, goal, invalid)
        if path is None:
            logger.debug("lazy A*: no path after %d searches", it + 1)
            return None
        for u, v in zip(path[:-1], path[1:], strict=True):
            e = _edge(u, v)
            if e in valid:
                continue
            if edge_valid(u, v):
                valid.add(e)
            else:
                invalid.add(e)
                if csr:
                    _block(indptr, indices, blocked, u, v)
                break
        else:
            logger.debug("lazy A*: path of %d nodes after %d searches", len(path), it + 1)
            return path
    return None
