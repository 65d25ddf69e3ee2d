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

import numpy as np

__all__ = ["astar", "lazy_astar"]

logger = logging.getLogger(__name__)


def _edge(u: int, v: int) -> tuple[int, int]:
    return (u, v) if u < v else (v, u)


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
    adjacency : sequence
        ``adjacency[i]`` is an iterable of the neighbours of node ``i`` (edges
        are undirected).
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
    for it in range(max_iterations):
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
                break
        else:
            logger.debug("lazy A*: path of %d nodes after %d searches", len(path), it + 1)
            return path
    return None
