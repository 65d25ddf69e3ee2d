"""Motion planning of one arm: roadmap queries by lazy A*, with a held object and obstacles.

:class:`MotionPlanner` keeps one PRM* roadmap per arm
(:mod:`lifelong_manip.planning.roadmap`, cached on disk). A query first tries
the straight joint-space segment from start to goal; otherwise it joins the
start and the goal to their nearest roadmap nodes and runs lazy A*
(:mod:`lifelong_manip.planning.lazy_astar`): the roadmap's edges are free of
the static cell by construction, so with nothing else given they are not
checked again; with a held object, obstacle points or the other arm away from
home, the edges of each candidate path are checked against them and an edge in
collision is removed before the search repeats. The result is shortcut
(segments that skip waypoints, kept only when free). Every failure is a
:class:`MotionPlan` with its reason, never an exception; only malformed input
(wrong shapes, unknown arm) raises ValueError.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..geometry.camera import CameraModel
from ..robot.cell import StaticCell
from ..robot.model import RobotModel
from .collision import AttachedObject, CollisionModel
from .lazy_astar import lazy_astar
from .roadmap import Roadmap, RoadmapConfig, load_or_build

__all__ = ["MotionPlan", "MotionPlanner"]

logger = logging.getLogger(__name__)


@dataclass
class MotionPlan:
    """The result of a motion query.

    Attributes
    ----------
    success : bool
    path : (n, 7) float64
        Waypoints (rad) after the start, ending at the goal; ``(0, 7)`` on failure.
    reason : str
        Why it failed ('' on success).
    edges_checked : int
        Segments collision-checked during the query.
    time_s : float
        Wall time of the query (s).
    searches : int
        A* searches run (lazy A* repeats after each invalid edge).
    """

    success: bool
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    reason: str = ""
    edges_checked: int = 0
    time_s: float = 0.0
    searches: int = 0

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "success": self.success,
            "path": np.asarray(self.path).tolist(),
            "reason": self.reason,
            "edges_checked": self.edges_checked,
            "time_s": self.time_s,
            "searches": self.searches,
        }


def _augmented_csr(
    rm: Roadmap, extra: dict[int, list[int]], n_total: int
) -> tuple[np.ndarray, np.ndarray]:
    """The roadmap's CSR graph with more nodes and edges (``extra[i]``: new neighbours of i)."""
    n = len(rm)
    base = np.zeros(n_total, dtype=np.int64)
    base[:n] = np.diff(rm.indptr)
    more = np.zeros(n_total, dtype=np.int64)
    for i, nbrs in extra.items():
        more[i] = len(nbrs)
    indptr = np.zeros(n_total + 1, dtype=np.int64)
    np.cumsum(base + more, out=indptr[1:])
    indices = np.empty(indptr[-1], dtype=np.int64)
    shift = indptr[:n] - rm.indptr[:n]
    indices[np.arange(len(rm.indices)) + np.repeat(shift, base[:n])] = rm.indices
    for i, nbrs in extra.items():
        start = indptr[i] + base[i]
        indices[start : start + len(nbrs)] = nbrs
    return indptr, indices


class _OutOfBudget(Exception):
    """A query checked more segments than it was allowed."""


class MotionPlanner:
    """Joint-space motion planning for the arms of a robot in its cell.

    Parameters
    ----------
    model : RobotModel
    cell : StaticCell
    camera : CameraModel
        The roadmap nodes keep the tool in its view.
    cache_dir : Path, optional
        Where roadmaps are cached (default: the package cache's ``roadmaps``).
    config : RoadmapConfig, optional
        How roadmaps are built.
    collision : CollisionModel, optional
        Default: one built from ``model`` and ``cell`` with a 1 cm margin.
    k_connect : int
        Roadmap nodes the start and the goal are joined to.
    resolution : float
        Joint-space step (rad) of the segment checks.
    """

    def __init__(
        self,
        model: RobotModel,
        cell: StaticCell,
        camera: CameraModel,
        cache_dir: Path | None = None,
        config: RoadmapConfig | None = None,
        collision: CollisionModel | None = None,
        k_connect: int = 12,
        resolution: float = 0.02,
    ) -> None:
        self.model = model
        self.cell = cell
        self.camera = camera
        self.cache_dir = cache_dir
        self.config = config or RoadmapConfig()
        self.collision = collision or CollisionModel(model, cell)
        self.k_connect = int(k_connect)
        self.resolution = float(resolution)
        self._roadmaps: dict[str, Roadmap] = {}

    def roadmap(self, arm: str) -> Roadmap:
        """The arm's roadmap (loaded or built on first use)."""
        self._check_arm(arm)
        if arm not in self._roadmaps:
            self._roadmaps[arm] = load_or_build(
                self.model, self.collision, self.camera, arm, self.config, self.cache_dir
            )
        return self._roadmaps[arm]

    def tool_positions(self, arm: str) -> np.ndarray:
        """World positions ``(n, 3)`` of the tool point at the roadmap's nodes."""
        rm = self.roadmap(arm)
        if "tool_xyz" not in rm.__dict__:
            chain = self.model.chains[arm]
            tool = chain.link_index[self.model.specs[arm].tool.link]
            rm.tool_xyz = np.array([chain.fk(q)[tool, :3, 3] for q in rm.nodes])
        return rm.tool_xyz

    def inverse_kinematics(
        self,
        arm: str,
        T_world_tool: np.ndarray,
        q_seed: np.ndarray | None = None,
        attached: AttachedObject | None = None,
        obstacles: np.ndarray | None = None,
        other_q: np.ndarray | None = None,
        ignore_tool_obstacles: bool = False,
        n_seeds: int = 8,
    ) -> np.ndarray | None:
        """A collision-free IK solution ``(7,)`` for the tool pose ``T_world_tool (4, 4)``, or None.

        Damped least squares from ``q_seed`` first, then from the roadmap nodes
        whose tool point is nearest the target (so the solution usually lies
        near the roadmap), then from the robot model's own seeds; the first
        solution that is free of the cell, the other arm (at ``other_q``), the
        held object and the obstacles is returned.
        """
        self._check_arm(arm)
        T = np.asarray(T_world_tool, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_tool must have shape (4, 4), got {T.shape}")
        env = self.collision._env(arm, other_q, attached, obstacles)
        chain = self.model.chains[arm]
        link = self.model.specs[arm].tool.link
        seeds = [] if q_seed is None else [self._q(q_seed, "q_seed")]
        xyz = self.tool_positions(arm)
        order = np.argsort(np.linalg.norm(xyz - T[:3, 3], axis=1))[:n_seeds]
        seeds += list(self.roadmap(arm).nodes[order])
        for seed in seeds:
            q = chain.inverse_kinematics(link, T, [seed])
            if q is not None and self.collision._code(arm, q, env, ignore_tool_obstacles) == 0:
                return q
        q = self.model.inverse_kinematics(arm, T, q_seed=q_seed)
        if q is not None and self.collision._code(arm, q, env, ignore_tool_obstacles) == 0:
            return q
        return None

    def _check_arm(self, arm: str) -> None:
        if arm not in self.model.specs:
            raise ValueError(f"unknown arm {arm!r}; expected one of {sorted(self.model.specs)}")

    @staticmethod
    def _q(q, name: str) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (7,):
            raise ValueError(f"{name} must have shape (7,), got {q.shape}")
        return q

    def _limits_reason(self, arm: str, q: np.ndarray, name: str) -> str:
        if not np.all(np.isfinite(q)):
            return f"{name} holds non-finite joint positions"
        lo, hi = self.model.joint_limits(arm)
        bad = np.flatnonzero((q < lo - 1e-6) | (q > hi + 1e-6))
        if len(bad):
            j = int(bad[0])
            return (
                f"{name}: joint {j + 1} at {q[j]:.4f} rad is outside its limits "
                f"[{lo[j]:.4f}, {hi[j]:.4f}]"
            )
        return ""

    def plan(
        self,
        arm: str,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        attached: AttachedObject | None = None,
        obstacles: np.ndarray | None = None,
        other_q: np.ndarray | None = None,
        ignore_tool_obstacles: bool = False,
        shortcut: bool = True,
        max_edges: int | None = None,
    ) -> MotionPlan:
        """A collision-free joint path of ``arm`` from ``q_start`` to ``q_goal``.

        Parameters
        ----------
        arm : str
        q_start, q_goal : (7,) float
            Joint positions (rad).
        attached : AttachedObject, optional
            The object held by ``arm`` (its points in the tool frame).
        obstacles : (m, 3) float, optional
            Obstacle points in the world frame (the object on the table).
        other_q : (7,) float, optional
            The other arm's joint positions (default: its home pose).
        ignore_tool_obstacles : bool
            Let the tool's links touch the obstacle points.
        shortcut : bool
            Smooth the path by skipping waypoints where the segment is free.
        max_edges : int, optional
            Give up (a failure, not an exception) after checking this many segments.

        Returns
        -------
        MotionPlan
            ``path (n, 7)`` excludes ``q_start`` and ends at ``q_goal``.
        """
        t0 = time.perf_counter()
        self._check_arm(arm)
        q_start = self._q(q_start, "q_start")
        q_goal = self._q(q_goal, "q_goal")
        if other_q is not None:
            other_q = self._q(other_q, "other_q")
        cm = self.collision
        env = cm._env(arm, other_q, attached, obstacles)
        counter = [0]

        def fail(reason: str) -> MotionPlan:
            logger.debug("plan of arm %s failed: %s", arm, reason)
            return MotionPlan(False, np.zeros((0, 7)), reason, counter[0], time.perf_counter() - t0)

        for name, q in (("start", q_start), ("goal", q_goal)):
            reason = self._limits_reason(arm, q, name)
            if reason:
                return fail(reason)
        kw = {"ignore_tool_obstacles": ignore_tool_obstacles, "env": env}
        for name, q in (("start", q_start), ("goal", q_goal)):
            code = cm._code(arm, q, env, ignore_tool_obstacles)
            if code:
                return fail(f"{name} in collision: {cm._describe(arm, code)}")

        def seg(a: np.ndarray, b: np.ndarray) -> int:
            counter[0] += 1
            if max_edges is not None and counter[0] > max_edges:
                raise _OutOfBudget
            return cm.segment_code(arm, a, b, self.resolution, **kw)

        if seg(q_start, q_goal) == 0:
            return MotionPlan(
                True, q_goal[None].copy(), "", counter[0], time.perf_counter() - t0, 0
            )

        try:
            rm = self.roadmap(arm)
        except (RuntimeError, OSError) as exc:
            return fail(f"no roadmap for arm {arm!r}: {exc}")
        n = len(rm)
        s_id, g_id = n, n + 1
        nodes = np.vstack([rm.nodes, q_start, q_goal])
        extra: dict[int, list[int]] = {s_id: [], g_id: []}
        for special, q in ((s_id, q_start), (g_id, q_goal)):
            _, idx = rm.nearest(q, self.k_connect)
            for j in idx.tolist():
                extra[special].append(j)
                extra.setdefault(j, []).append(special)
        adjacency = _augmented_csr(rm, extra, n + 2)
        other = cm.other_arm(arm)
        other_home = (
            other_q is None or other is None or np.allclose(other_q, self.model.specs[other].home)
        )
        # The roadmap's own edges are free of the static cell with the other arm at home.
        static_only = attached is None and len(env[5]) == 0 and other_home

        def edge_valid(u: int, v: int) -> bool:
            if static_only and u < n and v < n:
                return True
            return seg(nodes[u], nodes[v]) == 0

        invalid: set = set()
        try:
            path = lazy_astar(nodes, adjacency, s_id, g_id, edge_valid, invalid=invalid)
        except _OutOfBudget:
            return fail(f"gave up after {max_edges} segment checks ({len(invalid)} in collision)")
        searches = len(invalid) + 1
        if path is None:
            plan = fail(
                f"no path on the roadmap of arm {arm!r} ({n} nodes; "
                f"{len(invalid)} edges found in collision)"
            )
            plan.searches = searches
            return plan
        waypoints = nodes[path]
        if shortcut:
            try:
                waypoints = self._shortcut(waypoints, seg)
            except _OutOfBudget:
                pass  # the path found is valid as it is, only longer
        elapsed = time.perf_counter() - t0
        logger.debug(
            "plan of arm %s: %d waypoints, %d segments checked, %d searches, %.1f ms",
            arm,
            len(waypoints) - 1,
            counter[0],
            searches,
            1000 * elapsed,
        )
        return MotionPlan(True, waypoints[1:].copy(), "", counter[0], elapsed, searches)

    @staticmethod
    def _shortcut(waypoints: np.ndarray, seg) -> np.ndarray:
        """Greedy shortcut: from each kept waypoint, jump to the farthest one reachable freely."""
        out = [waypoints[0]]
        i, last = 0, len(waypoints) - 1
        while i < last:
            j = last
            while j > i + 1 and seg(waypoints[i], waypoints[j]) != 0:
                j -= 1
            out.append(waypoints[j])
            i = j
        return np.array(out)

    def shortcut(
        self,
        arm: str,
        path: np.ndarray,
        attached: AttachedObject | None = None,
        obstacles: np.ndarray | None = None,
        other_q: np.ndarray | None = None,
        ignore_tool_obstacles: bool = False,
        q_start: np.ndarray | None = None,
    ) -> np.ndarray:
        """A path ``(m, 7)`` with waypoints skipped where the straight segment is free.

        Parameters
        ----------
        path : (n, 7) float
            Waypoints; with ``q_start`` given, the path starts after it (as a
            :class:`MotionPlan` path) and the result does too.
        Others as in :meth:`plan`.
        """
        self._check_arm(arm)
        path = np.asarray(path, dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 7 or len(path) == 0:
            raise ValueError(f"path must have shape (n, 7) with n >= 1, got {path.shape}")
        cm = self.collision
        env = cm._env(arm, other_q, attached, obstacles)
        full = path if q_start is None else np.vstack([self._q(q_start, "q_start"), path])

        def seg(a, b) -> int:
            return cm.segment_code(
                arm, a, b, self.resolution, ignore_tool_obstacles=ignore_tool_obstacles, env=env
            )

        out = self._shortcut(full, seg)
        return out if q_start is None else out[1:]

    def path_free(
        self,
        arm: str,
        q_start: np.ndarray,
        path: np.ndarray,
        attached: AttachedObject | None = None,
        obstacles: np.ndarray | None = None,
        other_q: np.ndarray | None = None,
        ignore_tool_obstacles: bool = False,
    ) -> str | None:
        """None if the path from ``q_start`` through ``path (n, 7)`` is free, else what it hits."""
        self._check_arm(arm)
        cm = self.collision
        env = cm._env(arm, other_q, attached, obstacles)
        full = np.vstack([self._q(q_start, "q_start"), np.asarray(path, dtype=np.float64)])
        for a, b in zip(full[:-1], full[1:], strict=True):
            code = cm.segment_code(
                arm, a, b, self.resolution, ignore_tool_obstacles=ignore_tool_obstacles, env=env
            )
            if code:
                return cm._describe(arm, code)
        return None
