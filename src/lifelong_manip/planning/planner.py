"""The paper's decision: pick, active perception, handoff and place, in its order.

Given the object estimate Ô = S ∪ U (:class:`~lifelong_manip.planning.estimate.ObjectEstimate`)
and the target region, :meth:`ManipulationPlanner.plan` decides:

1. If no orientation of Ô's box fits the region (:func:`placements`) and part
   of the object is unseen, **active perception**: pick the object (a gripper
   grasp that suits a placement of the seen surface's box, else suction, whose
   handoff can choose the gripper's grasp, else any gripper grasp), bring it in
   front of the camera and turn it 180 degrees about z (from a quarter turn back
   when the wrist needs the room, higher when the turn would sweep U into the
   bin); the caller tracks and fuses along the way and plans again with the new
   estimate (``replan_after``, :meth:`ManipulationPlanner.plan_held`).
2. Else a **gripper** pick whose grasp also allows a placement the gripper arm
   reaches (the paper prefers the two-finger gripper: the suction tool's
   orientation is limited).
3. Else a **suction** pick whose cup pose at a placement the suction arm reaches
   within its tilt limit.
4. Else, if a suction pick exists, a **handoff** to the gripper arm in the handoff
   zone (higher up, the gripper may take the object from below and turn it
   over), then a gripper placement.
5. Else, if part of the object is unseen, **active perception** as in 1: what
   stands in the way may be U, the unseen part (ours; the paper looks closer
   only when nothing fits).
6. Else the task fails, with its reason.

Every candidate is checked with the robot's own model only: inverse kinematics
(pre-grasp 10 cm back along the approach, grasp, lift; above the region,
release), the sphere collision model against the static cell, the other arm,
the object on the table (U's boundary) and the held object (U moving with the
tool), and motion plans on the PRM* roadmaps (:mod:`lifelong_manip.planning.motion`).
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.se3 import invert_transform, rotation_about_axis
from ..robot.arms import ParallelGripper, RobotState, SuctionTool
from ..robot.cell import StaticCell
from ..robot.model import RobotModel
from .actions import ActivePerception, Handoff, Pick, Place, PutDown, TaskPlan
from .collision import AttachedObject, CollisionModel
from .estimate import ObjectEstimate, grid_subsample, placement_box
from .grasps import GraspConfig, antipodal_grasps, gripper_boxes
from .motion import MotionPlanner
from .placement import (
    PLACE_MARGIN,
    Placement,
    footprint_inside,
    placements,
    tilted_placement,
    tipped_footprint,
)
from .suction import SuctionConfig, suction_points

__all__ = ["ManipulationPlanner", "PlannerConfig"]

logger = logging.getLogger(__name__)

_Z = np.array([0.0, 0.0, 1.0])


#: Why a pick is dropped when its arm would hide the object from the camera.
_HIDES = "would hide the object"


@dataclass(frozen=True)
class PlannerConfig:
    """Parameters of the decision (metres, radians).

    Attributes
    ----------
    pregrasp : float
        Distance back along the approach before a grasp (the issue's 10 cm).
    lift : float
        Height the object is lifted after a pick.
    above : float
        Least height above the release pose where the descent into the region
        starts (it starts with the whole object above the rim).
    max_grasps, max_suction : int
        Candidates tried, best first.
    suction_yaws : int
        Cup rotations tried about its axis per suction point.
    min_down : float
        A placing tool's approach must point at least this much down (-z component).
    view_height : float
        Height of the tool at the active-perception pose, above the handoff centre.
    view_rises : tuple of float
        When the turn there is in collision (a large U sweeps the bin's walls),
        it is tried this much higher instead, in order (m).
    turn_steps : int
        Waypoints of the 180-degree turn.
    max_edges : int
        A motion query gives up after checking this many roadmap edges.
    suction_press : float
        How far the cup's lip is driven past the surface at a suction grasp (m).
    max_hidden : float
        Largest fraction of the object the picking arm may hide from the camera
        at the lift (the object is tracked from there on). When no plan is found
        and picks were dropped for this alone, the task is planned again without
        it: a pick the camera cannot follow at first (the held pose then follows
        the hand) is better than none.
    suction : SuctionConfig
        The suction point search and its ranking.
    lift_step, max_lift : float
        A lift whose end is in collision (U next to the bin's walls) goes this
        much higher, up to ``max_lift``.
    shift_keep : float
        A placement shifted off the region's centre (see
        :meth:`ManipulationPlanner._variants`) keeps at least this much more
        room to the walls than the centred placement's margin (m).
    handoff_drop : float
        A placement after a handoff releases the object this much higher than
        others (the object may have slipped a little in the taker's fingers; m).
    handoff_heights : tuple of float
        Heights of the giver's tool above the handoff centre, tried in order (m).
    below_from : float
        From this height of the giver's tool above the handoff centre on, the taker
        may also grasp from below (then turn the object over; m).
    release_rises : tuple of float
        When the last step of a descent into the region is blocked (a finger by
        the floor), the release is tried this much higher instead, in order (m).
    max_release_height : float
        A rise is not taken where it would put the lowest point of Ô's shell more
        than this above the region's floor at the release (m): the object falls
        the rest, and the shell may reach below the object (its unseen bottom).
    tip_margin : float
        Room to the walls that a turned placement's object, tipped back level
        after the release, keeps for the placement to be tried first (m): a
        bottle rolls on a little.
    guard_past, guard_depth : float
        After the descent, a guarded motion goes on straight down until the
        object meets the floor (the robot stops it there): as far as the higher of
        S's and Ô's bottoms is above the floor at the release, plus
        ``guard_past``, and at most ``guard_depth`` (m). 0 ``guard_depth``: none.
    """

    pregrasp: float = 0.10
    lift: float = 0.12
    above: float = 0.10
    max_grasps: int = 48
    max_suction: int = 8
    suction_yaws: int = 4
    min_down: float = 0.5
    view_height: float = 0.05
    view_rises: tuple[float, ...] = (0.08, 0.16)
    turn_steps: int = 8
    max_edges: int = 400
    suction_press: float = 0.0
    max_hidden: float = 0.5
    suction: SuctionConfig = SuctionConfig()
    lift_step: float = 0.05
    max_lift: float = 0.30
    shift_keep: float = 0.015
    handoff_drop: float = 0.01
    handoff_heights: tuple[float, ...] = (0.10, 0.30)
    below_from: float = 0.25
    release_rises: tuple[float, ...] = (0.005, 0.01, 0.015, 0.02)
    max_release_height: float = 0.022
    tip_margin: float = 0.02
    guard_past: float = 0.04
    guard_depth: float = 0.08


@dataclass
class _Pick:
    arm: str
    tool: str
    T_obj_tool: np.ndarray
    T_world_tool: np.ndarray
    q_pre: np.ndarray
    q_grasp: np.ndarray
    q_lift: np.ndarray
    #: Waypoints of the straight approach (after ``q_pre``, ending at ``q_grasp``)
    #: and of the straight lift (after ``q_grasp``, ending at ``q_lift``).
    descend: np.ndarray | None = None
    lift: np.ndarray | None = None


def _diverse(poses: list[tuple[np.ndarray, np.ndarray]], n: int) -> list:
    """At most ``n`` of the ranked ``(T_obj_tool, T_world_tool)``, varied ones first.

    A pose within 2 cm and 25 degrees of approach of one already taken waits
    until the distinct ones are in (the same arm pose would fail the same way),
    each group in rank order.
    """
    taken, later = [], []
    for pose in poses:
        T = pose[1]
        like = any(
            np.linalg.norm(T[:3, 3] - U[:3, 3]) < 0.02 and T[:3, 2] @ U[:3, 2] > 0.9
            for _, U in taken
        )
        (later if like else taken).append(pose)
        if len(taken) >= n:
            break
    return (taken + later)[:n]


def _sizes(est: ObjectEstimate, region) -> str:
    """B_O's extents against the region's inner size, in cm, for a reason that no placement fits."""
    box = " x ".join(f"{100 * e:.1f}" for e in sorted(est.box.extents, reverse=True))
    inner = " x ".join(f"{100 * e:.1f}" for e in region.inner_size)
    return f"B_O {box} cm, the region {inner} cm"


def _shifted(pl: Placement, d: np.ndarray, region) -> Placement:
    """``pl`` moved by ``d (2,)`` along the region's x and y (m), its room cut to match."""
    T = pl.T_world_obj.copy()
    T[:3, 3] += region.T_world_region[:3, :2] @ d
    room = pl.clearance - 2 * np.abs(np.append(d, 0.0))
    return replace(pl, T_world_obj=T, clearance=room)


def _raised(pl: Placement, dz: float) -> Placement:
    T = pl.T_world_obj.copy()
    T[2, 3] += dz
    return replace(pl, T_world_obj=T)


def _translate(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    out = T.copy()
    out[:3, 3] = out[:3, 3] + d
    return out


class ManipulationPlanner:
    """Decides and plans one constrained placement task.

    Parameters
    ----------
    model : RobotModel
    cell : StaticCell
    camera : CameraModel
    motion : MotionPlanner, optional
        Built (and its roadmaps loaded or built) if not given.
    config : PlannerConfig, optional
    """

    def __init__(
        self,
        model: RobotModel,
        cell: StaticCell,
        camera: CameraModel,
        motion: MotionPlanner | None = None,
        config: PlannerConfig | None = None,
    ) -> None:
        self.model = model
        self.cell = cell
        self.camera = camera
        self.config = config or PlannerConfig()
        self.motion = motion or MotionPlanner(model, cell, camera)
        self.collision: CollisionModel = self.motion.collision
        self.fine = CollisionModel(model, cell, margin=0.002)
        self.gripper_arm = next(
            a for a, s in model.specs.items() if isinstance(s.tool, ParallelGripper)
        )
        self.suction_arm = next(
            a for a, s in model.specs.items() if isinstance(s.tool, SuctionTool)
        )
        self.home = {a: np.asarray(s.home, dtype=np.float64) for a, s in model.specs.items()}
        self._fails: Counter = Counter()
        self._grasps: tuple | None = None
        self._avoid: tuple[tuple[str, np.ndarray], ...] = ()
        self._may_hide = False

    def _no(self, why: str) -> None:
        """Count why a candidate was dropped (reported when the task fails)."""
        self._fails[why] += 1
        return None

    # ------------------------------------------------------------ helpers
    def _ik(
        self, arm: str, T: np.ndarray, seed: np.ndarray | None, free: bool = True
    ) -> np.ndarray | None:
        """IK of the tool; with ``free``, a solution clear of the cell and the other arm at home.

        Poses inside the target region (``free=False``) come closer to its walls
        than the collision margin and are checked by the fine model instead.
        """
        if free:
            return self.motion.inverse_kinematics(arm, T, q_seed=seed)
        return self.model.inverse_kinematics(arm, T, q_seed=seed, max_iters=80)

    def _ik_close(
        self, arm: str, T: np.ndarray, seed: np.ndarray | None, attached=None, n_seeds: int = 8
    ) -> np.ndarray | None:
        """IK of a pose close to the cell (in the region): free by the fine model.

        Seeds: ``seed``, then the roadmap nodes whose tool is nearest the target,
        then the robot model's own; the first solution clear by the fine model's
        margin (with the held object, if given) is returned.
        """
        chain = self.model.chains[arm]
        link = self.model.specs[arm].tool.link
        seeds = [] if seed is None else [np.asarray(seed, dtype=np.float64)]
        xyz = self.motion.tool_positions(arm)
        order = np.argsort(np.linalg.norm(xyz - T[:3, 3], axis=1))[:n_seeds]
        seeds += list(self.motion.roadmap(arm).nodes[order])
        for s in seeds:
            q = chain.inverse_kinematics(link, T, [s])
            if q is not None and not self.fine.in_collision(arm, q, attached=attached):
                return q
        q = self.model.inverse_kinematics(arm, T, q_seed=seed, max_iters=80)
        if q is not None and not self.fine.in_collision(arm, q, attached=attached):
            return q
        return None

    def _attached(self, arm: str, est: ObjectEstimate, T_world_tool: np.ndarray) -> AttachedObject:
        T_tool_obj = invert_transform(T_world_tool) @ est.T_world_obj
        pts = est.shell @ T_tool_obj[:3, :3].T + T_tool_obj[:3, 3]
        return AttachedObject(arm, pts)

    def _hides(self, arm: str, q: np.ndarray, points_world: np.ndarray) -> bool:
        """Whether the arm at ``q`` (the other at home) hides most of the points from the camera.

        The object must stay in view while it is tracked and fused.
        """
        joints = dict(self.home)
        joints[arm] = np.asarray(q, dtype=np.float64)
        state = RobotState(joints)
        return self.model.hidden_fraction(self.camera, state, points_world) > self.config.max_hidden

    def _gripper_clear_of_table(self, T_world_tool: np.ndarray) -> bool:
        for lo, hi in gripper_boxes(self.model.specs[self.gripper_arm].tool, 0.08):
            corners = np.array(
                [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
            )
            world = corners @ T_world_tool[:3, :3].T + T_world_tool[:3, 3]
            if world[:, 2].min() < 0.004:
                return False
        return True

    def _grasps_of(self, est: ObjectEstimate) -> list:
        """Antipodal grasps of an estimate (object frame, so computed once per estimate)."""
        down = est.T_world_obj[:3, :3].T @ -_Z  # world down in the object frame
        key = (id(est.surface), *np.round(down, 3))
        if self._grasps is None or self._grasps[0] != key:
            tool = self.model.specs[self.gripper_arm].tool
            self._grasps = (key, antipodal_grasps(est, tool, GraspConfig(), toward=down))
        return self._grasps[1]

    def _pick_poses(
        self, est: ObjectEstimate, tool: str, keep=None
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Candidate ``(T_obj_tool, T_world_tool)`` for one tool, best first.

        ``keep(T_obj_tool) -> float | None``, if given, filters before the count is
        cut (None drops the pose); for the gripper, its value (how much the tool
        points down at the best placement) adds to the ranking, as does an
        approach that points away from the arm's base (the hand comes from the
        arm's side of the object, within reach).
        """
        cfg = self.config
        out = []
        if tool == "gripper":
            grasps = self._grasps_of(est)
            base = self.model.specs[self.gripper_arm].T_world_base[:3, 3]
            scored = []
            for g in grasps:
                T = est.T_world_obj @ g.T_obj_tool
                down = -T[2, 2]  # approach from above is preferred
                if down < -0.2 or not self._gripper_clear_of_table(T):
                    continue
                score = g.quality + 0.5 * down
                if keep is not None:
                    at_place = keep(g.T_obj_tool)
                    if at_place is None:
                        continue
                    score += 0.5 * at_place
                out_xy = T[:2, 3] - base[:2]
                score += 0.3 * float(T[:2, 2] @ out_xy) / max(float(np.linalg.norm(out_xy)), 1e-9)
                scored.append((score, g.T_obj_tool, T))
            scored.sort(key=lambda s: -s[0])
            out = _diverse([(a, b) for _, a, b in scored], cfg.max_grasps)
        else:
            tool_spec: SuctionTool = self.model.specs[self.suction_arm].tool
            ranked = suction_points(est, tool_spec, cfg.suction)
            for s in ranked[: cfg.max_suction * (1 if keep is None else 4)]:
                for k in range(cfg.suction_yaws):
                    T_obj_tool = s.T_obj_tool(2 * np.pi * k / cfg.suction_yaws)
                    # The descent aims a little past the surface, as a bellows cup
                    # presses (it stops at contact); the hold is the cup on the surface.
                    T_press = T_obj_tool.copy()
                    T_press[:3, 3] += cfg.suction_press * T_obj_tool[:3, 2]
                    T = est.T_world_obj @ T_press
                    if tool_spec.orientation_feasible(T) and (
                        keep is None or keep(T_obj_tool) is not None
                    ):
                        out.append((T_obj_tool, T))
        return [pose for pose in out if not self._avoided(tool, pose[1])]

    def _avoided(self, tool: str, T_world_tool: np.ndarray) -> bool:
        """Whether a grasp is like one that failed on this object (2 cm, 25 degrees)."""
        return any(
            tool == t
            and np.linalg.norm(T_world_tool[:3, 3] - A[:3, 3]) < 0.02
            and T_world_tool[:3, 2] @ A[:3, 2] > np.cos(np.deg2rad(25.0))
            for t, A in self._avoid
        )

    def _pick(
        self, est: ObjectEstimate, arm: str, tool: str, T_obj_tool, T, q_from
    ) -> _Pick | None:
        cfg = self.config
        q_grasp = self._ik(arm, T, q_from, free=False)
        if q_grasp is None:
            return self._no(f"{tool} grasp out of reach")
        # Straight lines in the tool's space (a joint-space interpolation from the
        # pre-grasp can swing the tool sideways into the object).
        back = self._line(arm, q_grasp, T, -T[:3, 2], cfg.pregrasp)
        up = self._line(arm, q_grasp, T, _Z, cfg.lift)
        if back is None or up is None:
            return self._no(f"{tool} pre-grasp or lift out of reach")
        q_pre, q_lift = back[-1], up[-1]
        descend = np.vstack([back[::-1][1:], q_grasp[None]])
        obstacles = est.world_shell()
        if self.collision.in_collision(arm, q_pre, obstacles=obstacles):
            return self._no(f"{tool} pre-grasp in collision")
        if not self._line_free(
            arm, np.vstack([q_pre[None], descend]), obstacles=obstacles, ignore_tool_obstacles=True
        ):
            return self._no(f"{tool} approach to the grasp in collision")
        attached = self._attached(arm, est, T)
        # An object next to the bin lifts higher until U clears the walls' margin
        # (it goes straight up over its own footprint).
        height = cfg.lift
        while self.collision.in_collision(arm, q_lift, attached=attached):
            height += cfg.lift_step
            up = self._line(arm, q_grasp, T, _Z, height) if height <= cfg.max_lift else None
            if up is None:
                return self._no(f"{tool} lift in collision")
            q_lift = up[-1]
        if not self._line_free(arm, np.vstack([q_grasp[None], up])):
            return self._no(f"{tool} lift path in collision")
        if not self._may_hide and self._hides(arm, q_lift, est.world_shell() + height * _Z):
            return self._no(f"the {arm} arm {_HIDES} from the camera at the lift")
        return _Pick(arm, tool, T_obj_tool, T, q_pre, q_grasp, q_lift, descend, up)

    def _line(
        self, arm: str, q0: np.ndarray, T0: np.ndarray, d: np.ndarray, dist: float, step=0.02
    ) -> np.ndarray | None:
        """Joint waypoints ``(k, 7)`` that move the tool straight from ``T0`` (at ``q0``).

        The tool goes ``dist`` along the unit direction ``d`` (world), orientation
        kept, in steps of at most ``step``; each step's IK is seeded with the last,
        and a joint jump over 0.35 rad (another branch) is no line. Excludes ``q0``;
        None when a step has no solution.
        """
        chain = self.model.chains[arm]
        link = self.model.specs[arm].tool.link
        n = max(1, int(np.ceil(dist / step)))
        out, q = [], np.asarray(q0, dtype=np.float64)
        for k in range(1, n + 1):
            q_k = chain.inverse_kinematics(link, _translate(T0, d * dist * k / n), [q])
            if q_k is None or np.max(np.abs(q_k - q)) > 0.35:
                return None
            out.append(q_k)
            q = q_k
        return np.array(out)

    def _line_free(self, arm: str, qs: np.ndarray, **kw) -> bool:
        """Whether each segment between consecutive waypoints is free by the fine model."""
        return all(
            self.fine.segment_free(arm, a, b, **kw) for a, b in zip(qs[:-1], qs[1:], strict=True)
        )

    def _place(
        self, est_at_pick: ObjectEstimate, arm: str, T_obj_tool: np.ndarray, q_from, pl: Placement
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Joint positions above the release pose and the straight descent to it, or None."""
        cfg = self.config
        T = pl.T_world_obj @ T_obj_tool
        if -T[2, 2] < cfg.min_down:
            return self._no("the tool would not point down at the placement")
        tool = self.model.specs[arm].tool
        if isinstance(tool, SuctionTool) and not tool.orientation_feasible(T):
            return self._no("the cup would tilt beyond its limit at the placement")
        # Start the descent with the whole object above the rim, and go straight down.
        rim = self.cell.region.floor_z + self.cell.region.inner_size[2]
        bottom = est_at_pick.moved(pl.T_world_obj).world_shell()[:, 2].min()
        above = max(cfg.above, rim + 0.015 - bottom)
        attached = self._attached(arm, est_at_pick.moved(pl.T_world_obj), T)
        q_above = self._ik_close(arm, _translate(T, above * _Z), q_from, attached)
        if q_above is None:
            return self._no(f"the pose above the placement out of the {arm} arm's clear reach")
        # Inside the region the held object may come as close to the walls as the
        # placement's margin allows: the fine model's clearance.
        if self.fine.in_collision(arm, q_above, attached=attached):
            return self._no(
                "above the placement in collision: "
                + str(self.fine.why(arm, q_above, attached=attached)).split(" (point")[0]
            )
        steps = max(2, int(np.ceil(above / 0.03)))
        descent, q = [], q_above
        for k in range(1, steps + 1):
            T_k = _translate(T, above * (1 - k / steps) * _Z)
            q_next = self._ik_close(arm, T_k, q, attached, n_seeds=2)
            ok = q_next is not None and self.fine.segment_free(arm, q, q_next, attached=attached)
            if not ok and k == steps:
                # The last few centimetres blocked (a finger by the floor): release higher.
                height = bottom - self.cell.region.floor_z
                for rise in cfg.release_rises:
                    if rise >= above / steps or height + rise > cfg.max_release_height:
                        break
                    q_next = self._ik_close(arm, _translate(T, rise * _Z), q, attached, n_seeds=2)
                    ok = q_next is not None and self.fine.segment_free(
                        arm, q, q_next, attached=attached
                    )
                    if ok:
                        break
            if q_next is None:
                return self._no(f"no clear straight descent into the region for the {arm} arm")
            if not ok:
                why = self.fine.segment_why(arm, q, q_next, attached=attached)
                return self._no(
                    f"the descent into the region in collision: {why}".split(" (point")[0]
                )
            descent.append(q_next)
            q = q_next
        return q_above, np.array(descent)

    def _targets(
        self, arm: str, T_obj_tool: np.ndarray, fits: list[Placement], est: ObjectEstimate
    ) -> list[Placement]:
        """The centred placements, then the shifted variants of those the tool can hold.

        Then, for a tool that would lean at a placement (a side grasp of an object
        laid down), the placement turned so that the tool points straight down,
        shifted so that the object tips back level in the middle, centred and
        shifted: a leaning hand deep in the bin meets its walls. The turned ones
        whose object, tipped back level, keeps ``tip_margin`` to the walls come
        first, then those where it lies inside at all, then the rest.
        """
        tool = self.model.specs[arm].tool
        out = list(fits)
        level = []
        for pl in fits:
            T = pl.T_world_obj @ T_obj_tool
            if -T[2, 2] < self.config.min_down:
                continue
            if isinstance(tool, SuctionTool) and not tool.orientation_feasible(T):
                continue
            out.extend(self._variants(arm, T_obj_tool, pl)[1:])
            lean = float(np.arccos(np.clip(-T[2, 2], -1.0, 1.0)))
            if isinstance(tool, SuctionTool) or lean < np.deg2rad(2.0):
                continue
            axis = np.cross(T[:3, 2], -_Z)
            turned = tilted_placement(est, self.cell.region, pl, rotation_about_axis(axis, lean))
            if turned is None:
                continue
            # Let go on an edge, it tips: first shifted so that it comes to rest
            # in the middle.
            variants = self._variants(arm, T_obj_tool, turned)
            footprint = tipped_footprint(est, self.cell.region, turned)
            if footprint is not None:
                d = np.clip(
                    -footprint.mean(axis=0), -turned.clearance[:2] / 2, turned.clearance[:2] / 2
                )
                if np.linalg.norm(d) > 1e-3:
                    variants.insert(0, _shifted(turned, d, self.cell.region))
            level.extend(variants)
        # Those whose object comes to rest tip_margin from the walls first, then
        # those it comes to rest inside at all, then the rest.
        region, margin = self.cell.region, self.config.tip_margin

        def rank(v: Placement) -> int:
            footprint = tipped_footprint(est, region, v)
            if footprint_inside(footprint, region, margin):
                return 0
            return 1 if footprint_inside(footprint, region, PLACE_MARGIN) else 2

        level.sort(key=rank)
        return out + level

    def _variants(self, arm: str, T_obj_tool: np.ndarray, pl: Placement) -> list[Placement]:
        """The placement ``pl`` centred (the paper's), then shifted within its room.

        Shifts (in the region's x and y, at most the room left on each side less
        ``shift_keep``): the tool's axis as near the region's centre as the room
        allows (the hand and wrist keep away from the walls), then the object
        toward the arm's base (a shorter reach). Shifts under 1 cm are dropped.
        """
        out = [pl]
        T_wr = self.cell.region.T_world_region
        half = np.maximum(np.asarray(pl.clearance[:2]) / 2 - self.config.shift_keep, 0.0)
        if not np.any(half > 0.01):
            return out
        R = T_wr[:3, :3]
        tool_xy = ((pl.T_world_obj @ T_obj_tool)[:3, 3] - T_wr[:3, 3]) @ R
        base = (self.model.specs[arm].T_world_base[:3, 3] - T_wr[:3, 3]) @ R
        toward = base[:2] / max(float(np.linalg.norm(base[:2])), 1e-9)
        shifts: list[np.ndarray] = []
        for wanted in (-tool_xy[:2], toward):  # 1 m toward the base: as far as the room allows
            d = np.clip(wanted, -half, half)
            if np.linalg.norm(d) < 0.01 or any(np.linalg.norm(d - e) < 0.01 for e in shifts):
                continue
            shifts.append(d)
            out.append(_shifted(pl, d, self.cell.region))
        return out

    def _path(self, arm, q_a, q_b, **kw) -> np.ndarray | None:
        plan = self.motion.plan(arm, q_a, q_b, max_edges=self.config.max_edges, **kw)
        if not plan.success:
            return self._no(f"no motion: {plan.reason}")
        return plan.path

    def _finish_place(
        self, est: ObjectEstimate, arm: str, T_obj_tool, q_from, pl, q_above, descent, other_q=None
    ) -> Place | None:
        attached = self._attached(arm, est.moved(pl.T_world_obj), pl.T_world_obj @ T_obj_tool)
        to_above = self._path(arm, q_from, q_above, attached=attached, other_q=other_q)
        if to_above is None:
            return None
        back = self._path(arm, q_above, self.home[arm], other_q=other_q)
        if back is None:
            return None
        return Place(
            arm,
            pl.index,
            pl.T_world_obj,
            to_above,
            descent,
            np.vstack([descent[::-1][1:], q_above[None], back]),
            guard=self._guard(est, arm, T_obj_tool, descent[-1]),
        )

    def _guard(
        self, est: ObjectEstimate, arm: str, T_obj_tool: np.ndarray, q_release: np.ndarray
    ) -> np.ndarray:
        """Waypoints ``(k, 7)`` of the guarded motion down from the release (k may be 0).

        The object's bottom at the release is where the higher of S's and Ô's
        bottoms is (U may reach below the object into space never seen): the
        motion goes down that far above the floor plus ``guard_past``, at most
        ``guard_depth``, in 5 mm steps, and ends before the first step where the
        arm itself (the object aside: it is to meet the floor) would collide.
        """
        cfg = self.config
        if cfg.guard_depth <= 0:
            return np.zeros((0, 7))
        T_tool = self.model.tool_pose(arm, q_release)
        at = est.moved(T_tool @ invert_transform(T_obj_tool))
        floor = self.cell.region.floor_z
        seen = at.world_surface()[0]
        bottom = max(seen[:, 2].min() if len(seen) else -np.inf, at.world_shell()[:, 2].min())
        depth = min(cfg.guard_depth, bottom - floor + cfg.guard_past)
        out, q = [], np.asarray(q_release, dtype=np.float64)
        chain, link = self.model.chains[arm], self.model.specs[arm].tool.link
        for k in range(1, int(np.ceil(depth / 0.005)) + 1):
            T_k = _translate(T_tool, -min(0.005 * k, depth) * _Z)
            q_k = chain.inverse_kinematics(link, T_k, [q])
            if q_k is None or np.max(np.abs(q_k - q)) > 0.35:
                break
            if not self.fine.segment_free(arm, q, q_k):
                break
            out.append(q_k)
            q = q_k
        return np.array(out).reshape(-1, 7)

    def _as_pick(self, est: ObjectEstimate, p: _Pick, q_start: np.ndarray) -> Pick | None:
        approach = self._path(p.arm, q_start, p.q_pre, obstacles=est.world_shell())
        if approach is None:
            return None
        return Pick(
            p.arm,
            p.tool,
            p.T_obj_tool,
            p.T_world_tool,
            approach,
            p.q_grasp[None] if p.descend is None else p.descend,
            p.q_lift[None] if p.lift is None else p.lift,
        )

    # ----------------------------------------------------------- decision
    def plan(
        self,
        estimate: ObjectEstimate,
        state: RobotState | None = None,
        avoid: Sequence[tuple[str, np.ndarray]] = (),
    ) -> TaskPlan:
        """Plan the task for an object on the table.

        Parameters
        ----------
        estimate : ObjectEstimate
            Ô at its estimated pose.
        state : RobotState, optional
            Where the arms are (default: home).
        avoid : sequence of (str, (4, 4) float64)
            Grasps that failed on this object, as ``(tool, T_world_tool)`` with
            tool ``"suction"`` or ``"gripper"``: picks of that tool within 2 cm
            and 25 degrees of approach of one of them are not tried.

        Returns
        -------
        TaskPlan
            Never raises for an infeasible task: ``success`` is False with the reason.
        """
        t0 = time.perf_counter()
        self._fails = Counter()
        self._avoid = tuple((str(t), np.asarray(T, dtype=np.float64)) for t, T in avoid)
        try:
            plan = self._plan(estimate, state)
            hidden = sum(n for why, n in self._fails.items() if _HIDES in why)
            if not plan.success and hidden:
                first = self._fails
                self._fails, self._may_hide = Counter(), True
                again = self._plan(estimate, state)
                if again.success:
                    logger.info("%d picks hide the object at the lift: planned with them", hidden)
                    plan = again
                else:
                    self._fails = first
        finally:
            self._avoid, self._may_hide = (), False
        if not plan.success and self._fails:
            top = "; ".join(f"{n} x {why}" for why, n in self._fails.most_common(4))
            plan.reason = f"{plan.reason} ({top})"
        plan.time_s = time.perf_counter() - t0
        logger.info("%s (%.2f s)", plan, plan.time_s)
        return plan

    def _plan(self, est: ObjectEstimate, state: RobotState | None) -> TaskPlan:
        if est.empty:
            return TaskPlan(False, reason="the object estimate is empty or degenerate")
        q0 = {
            a: (self.home[a] if state is None else np.asarray(state.joints[a])) for a in self.home
        }
        fits = placements(est, self.cell.region)
        g_arm, s_arm = self.gripper_arm, self.suction_arm
        picks: dict[tuple[str, bool], list[_Pick]] = {}

        def placeable(arm: str, T_obj_tool: np.ndarray, among=None) -> float | None:
            """How much the tool points down at its best placement; None if at none."""
            tool_spec = self.model.specs[arm].tool
            best = None
            for pl in fits if among is None else among:
                T = pl.T_world_obj @ T_obj_tool
                if -T[2, 2] < self.config.min_down:
                    continue
                if isinstance(tool_spec, SuctionTool) and not tool_spec.orientation_feasible(T):
                    continue
                best = max(-T[2, 2], best or -1.0)
            return best

        def pick_list(tool: str, limit: int, for_place: bool, among=None) -> list[_Pick]:
            arm = g_arm if tool == "gripper" else s_arm
            key = (tool, for_place, among is not None)
            if key in picks:
                return picks[key]
            found = picks[key] = []
            keep = (lambda T_obj_tool: placeable(arm, T_obj_tool, among)) if for_place else None
            for T_obj_tool, T in self._pick_poses(est, tool, keep):
                p = self._pick(est, arm, tool, T_obj_tool, T, q0[arm])
                if p is not None:
                    found.append(p)
                    if len(found) >= limit:
                        break
            return found

        if not fits and est.complete:
            return TaskPlan(False, reason="no placement fits the object in any orientation")

        # After active perception Ô shrinks towards what was seen: a gripper pick
        # whose tool would point down at a placement of S's box is tried first,
        # then a suction pick (the other hand takes it as the placement needs),
        # then any gripper pick.
        def look_closer(why: str) -> TaskPlan | None:
            seen = grid_subsample(est.surface, est.spacing)
            likely = []
            if len(seen) >= 4:
                likely = placements(
                    replace(est, box=placement_box(seen, est.T_world_obj)), self.cell.region
                )
            for tool, for_place in (("gripper", True), ("suction", False), ("gripper", False)):
                if for_place and not likely:
                    continue
                for p in pick_list(tool, 3, for_place, likely if for_place else None):
                    ap = self._active_perception(est, p)
                    pick = self._as_pick(est, p, q0[p.arm]) if ap is not None else None
                    if pick is not None:
                        return TaskPlan(True, [pick, ap], reason=why, replan_after=True)
            return None

        if not fits:
            return look_closer("no placement fits the object's estimate") or TaskPlan(
                False, reason="no placement fits the estimate and no pick allows active perception"
            )
        # 2. gripper pick + gripper place, then 3. suction pick + suction place
        for tool in ("gripper", "suction"):
            for p in pick_list(tool, 6, True):
                for pl in self._targets(p.arm, p.T_obj_tool, fits, est):
                    place = self._place(est, p.arm, p.T_obj_tool, p.q_lift, pl)
                    if place is None:
                        continue
                    pick = self._as_pick(est, p, q0[p.arm])
                    fin = pick and self._finish_place(
                        est, p.arm, p.T_obj_tool, p.q_lift, pl, *place
                    )
                    if fin:
                        return TaskPlan(True, [pick, fin])
        # 4. suction pick, handoff, gripper place
        suction = pick_list("suction", 4, False)
        for p in suction:
            steps = self._handoff(est, p, fits)
            if steps is not None:
                pick = self._as_pick(est, p, q0[s_arm])
                if pick is not None:
                    return TaskPlan(True, [pick, *steps])
        if not pick_list("gripper", 1, False) and not suction:
            return TaskPlan(False, reason="no grasp or suction point can be reached")
        # What stands in the way may be the unseen part of the object (U is
        # conservative): looking closer shrinks it.
        if not est.complete:
            plan = look_closer("no placement can be reached with the object's estimate")
            if plan is not None:
                return plan
        return TaskPlan(False, reason="no placement can be reached with any pick, nor by a handoff")

    def plan_held(
        self,
        estimate: ObjectEstimate,
        arm: str,
        T_obj_tool: np.ndarray,
        state: RobotState,
    ) -> TaskPlan:
        """Plan the rest of a task for an object already held (after active perception).

        Parameters
        ----------
        estimate : ObjectEstimate
            Ô at its tracked pose in the hand.
        arm : str
            The arm that holds it.
        T_obj_tool : (4, 4) float
            The holding tool's pose in the object frame (from the tracked pose).
        state : RobotState
            Where the arms are now.

        Returns
        -------
        TaskPlan
            A place with the holding arm, else (from the suction arm) a handoff
            and a gripper place; ``success`` False with the reason when no
            orientation of Ô fits the region or none can be reached.
        """
        t0 = time.perf_counter()
        self._fails = Counter()
        if arm not in self.home:
            raise ValueError(f"unknown arm {arm!r}: expected one of {sorted(self.home)}")
        T_obj_tool = np.asarray(T_obj_tool, dtype=np.float64)
        if T_obj_tool.shape != (4, 4):
            raise ValueError(f"T_obj_tool must have shape (4, 4), got {T_obj_tool.shape}")
        plan = self._plan_held(estimate, arm, T_obj_tool, state)
        if not plan.success and self._fails:
            top = "; ".join(f"{n} x {why}" for why, n in self._fails.most_common(4))
            plan.reason = f"{plan.reason} ({top})"
        plan.time_s = time.perf_counter() - t0
        logger.info("in hand: %s (%.2f s)", plan, plan.time_s)
        return plan

    def _plan_held(self, est: ObjectEstimate, arm: str, T_obj_tool, state) -> TaskPlan:
        if est.empty:
            return TaskPlan(False, reason="the object estimate is empty or degenerate")
        fits = placements(est, self.cell.region)
        if not fits:
            return TaskPlan(
                False,
                reason="no placement fits the object's estimate after active perception "
                f"({_sizes(est, self.cell.region)})",
            )
        # Joint positions read after a motion may lie a hair outside the limits.
        lower, upper = self.model.joint_limits(arm)
        q_now = np.clip(np.asarray(state.joints[arm], dtype=np.float64), lower, upper)
        T_world_tool = est.T_world_obj @ T_obj_tool
        for pl in self._targets(arm, T_obj_tool, fits, est):
            place = self._place(est, arm, T_obj_tool, q_now, pl)
            if place is None:
                continue
            fin = self._finish_place(est, arm, T_obj_tool, q_now, pl, *place)
            if fin is not None:
                return TaskPlan(True, [fin])
        if arm == self.suction_arm:
            tool = "suction"
            held = _Pick(arm, tool, T_obj_tool, T_world_tool, q_now, q_now, q_now)
            steps = self._handoff(est, held, fits)
            if steps is not None:
                return TaskPlan(True, steps)
        return TaskPlan(False, reason="no placement can be reached from the hand, nor by a handoff")

    def plan_put_down(
        self,
        estimate: ObjectEstimate,
        pick: Pick,
        active: ActivePerception,
        T_obj_tool: np.ndarray,
        rise: float = 0.02,
    ) -> TaskPlan:
        """Put the held object back onto the table where it was picked.

        For when nothing can be planned from the hand after active perception:
        back along the turn, the way to the camera and the lift (all free with
        the object held), to where the tool puts the object's lowest point
        ``rise`` above where it rested at the pick, then let go and back off
        along the pick's approach and home.

        Parameters
        ----------
        estimate : ObjectEstimate
            Ô at its tracked pose in the hand.
        pick, active : Pick, ActivePerception
            The actions that brought the object here.
        T_obj_tool : (4, 4) float
            The tool's pose in the object frame now (the tracked hold).
        rise : float
            Release height above the resting pose (m).

        Returns
        -------
        TaskPlan
            One ``PutDown``, or ``success`` False when the release pose has no IK.
        """
        T_obj_tool = np.asarray(T_obj_tool, dtype=np.float64)
        if T_obj_tool.shape != (4, 4):
            raise ValueError(f"T_obj_tool must have shape (4, 4), got {T_obj_tool.shape}")
        if pick.arm != active.arm:
            raise ValueError(
                f"the pick's arm {pick.arm!r} is not the one that turned the object "
                f"({active.arm!r})"
            )
        arm = pick.arm
        # Where the object rested, and its lowest point there with the hold as it is now.
        T_rest = pick.T_world_tool @ invert_transform(pick.T_obj_tool)
        T_now = pick.T_world_tool @ invert_transform(T_obj_tool)
        low_rest = estimate.moved(T_rest).world_shell()[:, 2].min()
        low_now = estimate.moved(T_now).world_shell()[:, 2].min()
        lift = rise + max(0.0, float(low_rest - low_now))
        T_release = _translate(pick.T_world_tool, lift * _Z)
        seed = pick.lift[0] if len(pick.lift) else pick.descend[-1]
        q_release = self._ik(arm, T_release, seed, free=False)
        if q_release is None:
            return TaskPlan(False, reason="the put-down pose is out of reach")
        back = [active.turn[::-1][1:], active.to_view[::-1], pick.lift[::-1], q_release[None]]
        path = np.vstack([b for b in back if len(b)])
        retreat = np.vstack([pick.descend[::-1], pick.approach[::-1], self.home[arm][None]])
        return TaskPlan(True, [PutDown(arm, pick.tool, path, retreat, lift)])

    # -------------------------------------------------- active perception
    def _active_perception(self, est: ObjectEstimate, p: _Pick) -> ActivePerception | None:
        for rise in (0.0, *self.config.view_rises):
            ap = self._active_perception_at(est, p, self.config.view_height + rise)
            if ap is not None:
                return ap
        return None

    def _active_perception_at(
        self, est: ObjectEstimate, p: _Pick, height: float
    ) -> ActivePerception | None:
        cfg = self.config
        view = np.asarray(self.cell.layout.handoff_center, dtype=np.float64)
        T_lift = _translate(p.T_world_tool, cfg.lift * _Z)
        # Keep the tool's orientation; the object's centre goes to the view point.
        centre = (est.T_world_obj @ np.append(est.box.T_world_box[:3, 3], 1.0))[:3]
        offset = T_lift[:3, 3] - (centre + cfg.lift * _Z)
        T_view = T_lift.copy()
        T_view[:3, 3] = view + offset + height * _Z
        pivot = T_view[:3, 3] - offset

        def turned(a: float) -> np.ndarray:
            Rz = np.eye(4)
            Rz[:3, :3] = rotation_about_axis(_Z, a)
            return _translate(Rz, pivot - Rz[:3, :3] @ pivot) @ T_view

        attached = self._attached(p.arm, est, p.T_world_tool)
        shell = est.world_shell()
        T_tool_world = invert_transform(p.T_world_tool)
        # The half-turn starts at the lift's yaw, else a quarter turn back, so that
        # the wrist has room for it.
        for start, sign in ((0.0, 1.0), (0.0, -1.0), (-np.pi / 2, 1.0), (np.pi / 2, -1.0)):
            q_view = self._ik(p.arm, turned(start), p.q_lift)
            if q_view is None:
                self._no("the active-perception view out of reach")
                continue
            turn, q = [], q_view
            for k in range(0, cfg.turn_steps + 1):
                T_k = turned(start + sign * np.pi * k / cfg.turn_steps)
                q_prev, q = q, (q_view if k == 0 else self._ik(p.arm, T_k, q))
                # The object is tracked all along: the arm must not hide it, and the
                # turn between waypoints must be free (and on one IK branch).
                moved = T_k @ T_tool_world
                ends = k in (0, cfg.turn_steps)  # a tracker rides out a brief occlusion
                if q is None or (
                    ends and self._hides(p.arm, q, shell @ moved[:3, :3].T + moved[:3, 3])
                ):
                    self._no("the arm would hide the object at the active-perception view")
                    break
                if k == 0:
                    continue
                if np.max(np.abs(q - q_prev)) > 0.8:
                    self._no("the active-perception turn leaves the arm's IK branch")
                    break
                if not self.collision.segment_free(p.arm, q_prev, q, attached=attached):
                    self._no("the active-perception turn in collision")
                    break
                turn.append(q)
            if len(turn) < cfg.turn_steps:
                continue
            path = self._path(p.arm, p.q_lift, q_view, attached=attached)
            if path is None:
                continue
            return ActivePerception(
                p.arm, np.vstack([p.q_lift[None], path]), np.array(turn), sign * np.pi
            )
        return None

    # ------------------------------------------------------------ handoff
    def _handoff(self, est: ObjectEstimate, p: _Pick, fits: list[Placement]) -> list | None:
        cfg = self.config
        giver, taker = p.arm, self.gripper_arm
        centre = np.asarray(self.cell.layout.handoff_center, dtype=np.float64)
        T_tool_obj = invert_transform(p.T_obj_tool)
        # Released higher: how the object sits in the taker's fingers is less sure.
        fits = [_raised(pl, cfg.handoff_drop) for pl in fits]
        poses = [(h, y) for h in cfg.handoff_heights for y in np.linspace(0, 2 * np.pi, 4, False)]
        for height, yaw in poses:
            T_give = p.T_world_tool.copy()
            T_give[:3, :3] = rotation_about_axis(_Z, yaw) @ T_give[:3, :3]
            T_give[:3, 3] = centre + height * _Z
            q_give = self._ik(giver, T_give, p.q_lift)
            if q_give is None:
                self._no("handoff pose out of the giver's reach")
                continue
            est_h = est.moved(T_give @ T_tool_obj)
            att_g = self._attached(giver, est_h, T_give)
            if self.collision.in_collision(giver, q_give, attached=att_g):
                self._no("giver at the handoff pose in collision")
                continue
            giver_path = self._path(giver, p.q_lift, q_give, attached=att_g)
            if giver_path is None:
                continue
            takes = self._pick_poses_in_hand(est_h, T_give, height >= cfg.below_from)
            if not takes:
                self._no("no gripper grasp of the object in the giver's hand")
            for T_obj_tool_r, T_take in takes:
                q_take = self._ik(taker, T_take, None, free=False)
                if q_take is None:
                    self._no("taker's grasp out of reach")
                    continue
                back = self._line(taker, q_take, T_take, -T_take[:3, 2], cfg.pregrasp)
                if back is None:
                    self._no("taker's pre-grasp out of reach")
                    continue
                q_pre = back[-1]
                take_path = np.vstack([back[::-1][1:], q_take[None]])
                if self.collision.in_collision(
                    taker, q_pre, other_q=q_give, obstacles=est_h.world_shell()
                ) or not self._line_free(
                    taker,
                    np.vstack([q_pre[None], take_path]),
                    other_q=q_give,
                    obstacles=est_h.world_shell(),
                    ignore_tool_obstacles=True,
                ):
                    self._no("taker's approach in collision")
                    continue
                for pl in self._targets(taker, T_obj_tool_r, fits, est):
                    place = self._place(est_h, taker, T_obj_tool_r, q_take, pl)
                    if place is None:
                        continue
                    approach = self._path(
                        taker,
                        self.home[taker],
                        q_pre,
                        other_q=q_give,
                        obstacles=est_h.world_shell(),
                    )
                    up = self._line(giver, q_give, T_give, _Z, 0.06)
                    if approach is None or up is None:
                        continue
                    q_up = up[-1]
                    # The giver backs off clear of the taker and of the object it now holds.
                    if not self._line_free(giver, np.vstack([q_give[None], up]), other_q=q_take):
                        self._no("giver's retreat from the handoff in collision")
                        continue
                    give_back = self._path(
                        giver,
                        q_up,
                        self.home[giver],
                        other_q=q_take,
                        obstacles=est_h.world_shell(),
                    )
                    if give_back is None:
                        continue
                    fin = self._finish_place(
                        est_h, taker, T_obj_tool_r, q_take, pl, *place, other_q=self.home[giver]
                    )
                    if fin is None:
                        continue
                    hand = Handoff(
                        giver,
                        taker,
                        T_obj_tool_r,
                        np.vstack([p.q_lift[None], giver_path]),
                        approach,
                        take_path,
                        np.vstack([up, give_back]),
                        np.zeros((0, 7)),
                    )
                    return [hand, fin]
        return None

    def _pick_poses_in_hand(
        self, est: ObjectEstimate, T_world_giver: np.ndarray, from_below: bool = False
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Gripper grasps of an object held in the air, best first.

        Not from below unless ``from_below``; ranked by quality plus twice the
        distance (m) of the grasp centre from the giver's tool, so that the fingers
        keep clear of it.
        """
        scored = []
        for g in self._grasps_of(est):
            T = est.T_world_obj @ g.T_obj_tool
            if T[2, 2] > 0.3 and not from_below:
                continue
            centre = T[:3, 3] - 0.012 * T[:3, 2]
            away = np.linalg.norm(centre - T_world_giver[:3, 3])
            scored.append((g.quality + 2.0 * away, g.T_obj_tool, T))
        scored.sort(key=lambda s: -s[0])
        return [(a, b) for _, a, b in scored[: self.config.max_grasps]]
