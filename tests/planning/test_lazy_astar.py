"""Lazy A*: the shortest path first, then another once an edge on it is found invalid."""

import numpy as np
import pytest

from lifelong_manip.planning.lazy_astar import astar, lazy_astar


def _grid(n):
    """An n x n grid graph in the plane (4-connected), nodes numbered row by row."""
    xy = np.array([(i, j) for i in range(n) for j in range(n)], dtype=np.float64)
    adj = [[] for _ in range(n * n)]
    for i in range(n):
        for j in range(n):
            k = i * n + j
            if i + 1 < n:
                adj[k].append(k + n)
                adj[k + n].append(k)
            if j + 1 < n:
                adj[k].append(k + 1)
                adj[k + 1].append(k)
    return xy, adj


def _diamond():
    # 0 -> 1 -> 3 is the short way (via (1, 0.1)), 0 -> 2 -> 3 the long one (via (1, -1)).
    nodes = np.array([[0.0, 0.0], [1.0, 0.1], [1.0, -1.0], [2.0, 0.0]])
    adj = [[1, 2], [0, 3], [0, 3], [1, 2]]
    return nodes, adj


def test_astar_finds_the_shortest_path():
    nodes, adj = _diamond()
    assert astar(nodes, adj, 0, 3) == [0, 1, 3]


def test_lazy_astar_takes_the_other_path_after_an_edge_is_invalidated():
    nodes, adj = _diamond()
    checked = []

    def valid(u, v):
        checked.append((u, v))
        return {u, v} != {1, 3}

    invalid = set()
    path = lazy_astar(nodes, adj, 0, 3, valid, invalid)
    assert path == [0, 2, 3]
    assert invalid == {(1, 3)}
    # The short path's first edge was checked and found valid, then its second failed.
    assert checked[:2] == [(0, 1), (1, 3)]
    assert {(0, 2), (2, 3)} <= set(checked)


def test_lazy_astar_checks_each_edge_once_and_only_on_candidate_paths():
    xy, adj = _grid(6)
    calls = []

    def valid(u, v):
        calls.append((min(u, v), max(u, v)))
        return True

    path = lazy_astar(xy, adj, 0, 35, valid)
    assert path[0] == 0 and path[-1] == 35
    assert len(path) == 11  # Manhattan distance 10
    assert len(calls) == 10 and len(set(calls)) == 10


def test_lazy_astar_routes_around_a_wall_and_reports_none_when_cut_off():
    xy, adj = _grid(5)
    wall = {2 * 5 + j for j in range(4)}  # row 2 blocked except its last node

    def valid(u, v):
        return u not in wall and v not in wall

    invalid = set()
    path = lazy_astar(xy, adj, 0, 24, valid, invalid)
    assert path is not None and not wall & set(path)
    assert 14 in path  # through the gap
    # Close the gap: no path is left, and the invalid edges were recorded.
    wall.add(14)
    assert lazy_astar(xy, adj, 0, 24, valid, set()) is None
    assert invalid


def test_lazy_astar_reuses_known_valid_edges():
    nodes, adj = _diamond()
    calls = []

    def valid(u, v):
        calls.append((u, v))
        return True

    known = {(0, 1), (1, 3)}
    assert lazy_astar(nodes, adj, 0, 3, valid, valid=known) == [0, 1, 3]
    assert calls == []


def test_bad_node_indices_are_refused():
    nodes, adj = _diamond()
    with pytest.raises(ValueError, match="start"):
        lazy_astar(nodes, adj, 7, 3, lambda u, v: True)
    with pytest.raises(ValueError, match="goal"):
        lazy_astar(nodes, adj, 0, -1, lambda u, v: True)


def _csr(adj):
    indptr = np.concatenate([[0], np.cumsum([len(a) for a in adj])]).astype(np.int64)
    indices = np.concatenate([np.asarray(a, dtype=np.int64) for a in adj])
    return indptr, indices


def test_the_compiled_csr_search_agrees_with_the_list_search():
    xy, adj = _grid(7)
    rng = np.random.default_rng(0)
    xy = xy + rng.uniform(-0.2, 0.2, size=xy.shape)  # break ties
    bad = {(min(u, v), max(u, v)) for u in range(49) for v in adj[u] if rng.random() < 0.2}

    def valid(u, v):
        return (min(u, v), max(u, v)) not in bad

    inv_list, inv_csr = set(), set()
    a = lazy_astar(xy, adj, 0, 48, valid, inv_list)
    b = lazy_astar(xy, _csr(adj), 0, 48, valid, inv_csr)
    assert a == b
    assert inv_list == inv_csr
    # Known invalid edges are honoured by the compiled search from the start.
    c = lazy_astar(xy, _csr(adj), 0, 48, lambda u, v: True, invalid=set(inv_csr))
    assert c == a
