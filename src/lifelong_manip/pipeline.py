"""The lifelong pipeline: recognise, register or start a model, plan, execute, remember.

One task (:meth:`LifelongPipeline.run_task`), as the paper's Fig. 2 orders it:

1. **Perceive.** Capture a frame; the robot's own pixels come from its model
   (:meth:`RobotModel.pixel_mask`), the table from RANSAC
   (:func:`~lifelong_manip.perception.find_table`) and the object from the
   depth segmentation (:func:`~lifelong_manip.perception.segment_object`).
2. **Recognise** (proposed system only): the crop's features against the cluster
   centres of every remembered object (:class:`~lifelong_manip.recognition.Recognizer`).
3. **Register or start.** A recognised object's stored TSDF is registered by the
   particle filter with its rejection tests
   (:meth:`~lifelong_manip.pose.ParticleFilter.estimate`); accepted, it is the
   estimate (the first view fused into it at the registered pose); not
   recognised or rejected, a new model starts from the view
   (:meth:`ObjectEstimator.initialize`). The shape uncertainty ratio is the
   conservative volume used over that of the first view's model.
4. **Plan and execute** (:class:`~lifelong_manip.planning.ManipulationPlanner`,
   :func:`~lifelong_manip.planning.execute_plan`), tracking and fusing every
   frame while a tool holds the object; after active perception the rest of the
   task is planned again from the hand (:meth:`ManipulationPlanner.plan_held`).
5. **Remember** (proposed system only): the model, the task's features and the
   re-clustered centres go to the object memory (a new record, or an update of
   the registered one).

The same class runs the three systems of the experiments (:data:`SYSTEMS`):
``proposed`` (TSDF, particle filter, memory), ``no_reuse`` (TSDF and particle
filter, every object new) and ``baseline`` (Mitash et al. 2020: occupancy grid
and ICP, every object new). The pipeline talks to the world only through the
:class:`~lifelong_manip.robot.Robot` interface and reads no simulator truth;
which object a task really was, and whether it succeeded, is the evaluation's
business (:mod:`lifelong_manip.experiments.lifelong`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field

import numpy as np

from .baseline.estimator import ObjectEstimator, OccupancyEstimator, TSDFEstimator
from .geometry.frame import RGBDFrame
from .geometry.icp import ICPConfig, icp_point_to_plane
from .geometry.se3 import invert_transform, rotation_angle
from .memory import ObjectMemory
from .perception import find_table, segment_object
from .planning import (
    ActivePerception,
    Handoff,
    ManipulationPlanner,
    ObjectEstimate,
    Pick,
    Place,
    PlannerConfig,
    SuctionConfig,
    TaskPlan,
    execute_plan,
    let_go,
)
from .pose import (
    ParticleFilter,
    ParticleFilterConfig,
    TrackerConfig,
    pixels_in_box,
    pixels_in_volume,
)
from .recognition import MIN_OBJECT_PIXELS, ObjectFeatures, Recognizer
from .recognition.crop import crop_object, crop_scale, rotations
from .robot.interface import DEFAULT_FPS, MotionResult, Robot
from .tsdf import TSDFConfig

__all__ = ["SYSTEMS", "LifelongPipeline", "PipelineConfig", "TaskRecord"]

logger = logging.getLogger(__name__)

#: The systems of the experiments, in Table I's order.
SYSTEMS = ("proposed", "no_reuse", "baseline")

#: ``progress(stage, frames)``: the pipeline's stage ("perceive", "recognise",
#: "register", "plan", the action being executed, "remember") and the frames
#: captured so far in the task.
ProgressCallback = Callable[[str, int], None]


@dataclass(frozen=True)
class PipelineConfig:
    """Parameters of the pipeline.

    Attributes
    ----------
    system : {"proposed", "no_reuse", "baseline"}
        Which system runs (see the module docstring).
    fps : float
        Frames per second of robot time captured during execution.
    tsdf : TSDFConfig
        New models (proposed and no_reuse).
    registration : ParticleFilterConfig
        The particle filter that registers a stored model. Its ``beta_collide``
        (the paper's beta2) is tighter than the paper's 0.95, which, taken
        literally, lets through a box registered a quarter turn off in the plane
        of its big face, part of it under the table, whose wrong shape then
        meets the bin wall (README, the ``pose`` row, has the measurements).
    refine : ICPConfig
        The point-to-plane ICP that refines an accepted registration on the
        object's observed points (a weak prior toward the particle filter's pose).
    refine_tested_beyond : tuple of float
        ``(metres, degrees)``: a refined pose farther than this from the
        particle filter's must pass the filter's rejection tests or score no
        worse on them (explained and see-through pixels within 0.02), else the
        filter's pose stands. The filter weighs poses by pixels within a
        centimetre of the observed depth; a partial model of a bottle lying on
        its side scores as well turned 20 degrees about its axis, which ICP's
        millimetre fit corrects.
    refine_rejected : int
        When every hypothesis fails the rejection tests, this many of the best
        are refined and tested again (0: none); the first that passes is accepted.
    tracker : TrackerConfig
        In-hand tracking of a TSDF model.
    planner : PlannerConfig
        The decision and motion parameters; a suction descent aims 3 mm past the
        estimated surface (a guarded move that stops at contact), since an
        estimate's surface lies a few millimetres off the true one; active
        perception turns the object with its centre 6 cm below the handoff
        centre, nearer the camera's axis, so that it stays in view; suction
        points are ranked with more weight on a face's centre (an estimate's
        pose and edges err by millimetres).
    k : int
        Cluster centres per remembered object (paper: 64).
    delta : float or None
        Novelty threshold of recognition (None: the descriptor's default).
    verify_delta : float
        The nearest remembered object, when nearer than this (cosine distance)
        but not nearer than ``delta``, is still registered, and reused if the
        registration passes its rejection tests: a face the memory has not seen
        yet looks new to the features, not to the shape. With 0 (or anything up
        to ``delta``) only the objects within ``delta`` are registered.
    max_candidates : int
        Remembered objects registered per task, nearest first, until one is
        accepted: the nearest (within ``verify_delta``), then the next ones
        within ``delta``.
    feature_views : int
        In-hand views whose features are kept per task, besides the first view.
    max_occlusion : float
        An in-hand view is kept for features only if at most this fraction of
        the object's box pixels is the robot's.
    mask_dilate_px : int
        The robot's pixel mask of an in-hand frame is grown by this many pixels:
        a tool's rim fused as the object's would make it look taller.
    cell_margin : float or None
        Pixels of an in-hand frame whose points lie within this (m) of the
        static cell (the table, the bin; :meth:`StaticCell.pixel_mask`) are not
        the held object's: the table around the object's bottom as it is lifted,
        fused as the object's, would stretch its bottom face out by centimetres.
        ``None``: none excluded.
    area_margin : float
        The first view's unseen space is cut at the objects' area of the layout
        grown by this much (m), and at the static cell's boxes.
    replan_shift, replan_turn_deg : float
        Before a place or a handoff, when the tracked hold differs from the
        planned one by more than this (m, degrees: the grasp stopped short, the
        object slipped at a handoff), the rest is planned again from the hand.
    grasp_retries : int
        A pick that leaves nothing in the tool (the fingers closed on nothing,
        no seal) backs off and the task starts again from a new view (a new
        registration, the failed grasps avoided), at most this many times.
    handoff_retries : int
        A handoff whose taker closes on nothing while the giver still holds the
        object: the taker backs off and the rest is planned again from the
        giver's hand, at most this many times per task.
    put_down : bool
        When nothing can be planned from the hand after active perception, put
        the object back on the table and plan the task again (ours; the paper
        then fails).
    seed : int
        Seed of the pipeline's random generator.
    """

    system: str = "proposed"
    fps: float = DEFAULT_FPS
    tsdf: TSDFConfig = TSDFConfig()
    registration: ParticleFilterConfig = ParticleFilterConfig(beta_collide=0.03)
    refine: ICPConfig = ICPConfig(
        prior_sigma_m=0.01,
        prior_sigma_rad=float(np.deg2rad(5.0)),
        max_iterations=100,
        max_correction_rad=float(np.deg2rad(30.0)),
    )
    refine_tested_beyond: tuple[float, float] = (0.01, 5.0)
    refine_rejected: int = 3
    tracker: TrackerConfig = TrackerConfig()
    planner: PlannerConfig = PlannerConfig(
        suction_press=0.003,
        view_height=-0.06,
        suction=SuctionConfig(centre_weight=0.15, flat_quantile=0.95, rim_margin=0.004),
    )
    k: int = 64
    delta: float | None = None
    verify_delta: float = 0.12
    max_candidates: int = 2
    feature_views: int = 8
    max_occlusion: float = 0.15
    mask_dilate_px: int = 5
    cell_margin: float | None = 0.006
    area_margin: float = 0.0
    replan_shift: float = 0.005
    replan_turn_deg: float = 3.0
    grasp_retries: int = 2
    handoff_retries: int = 1
    put_down: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        if self.system not in SYSTEMS:
            raise ValueError(f"system must be one of {SYSTEMS}, got {self.system!r}")
        if not self.fps > 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")
        if self.k < 1 or self.feature_views < 0:
            raise ValueError(
                f"need k >= 1 and feature_views >= 0, got {self.k}, {self.feature_views}"
            )
        if self.cell_margin is not None and not self.cell_margin >= 0:
            raise ValueError(f"cell_margin must be None or >= 0, got {self.cell_margin}")
        if self.refine_rejected < 0:
            raise ValueError(f"need refine_rejected >= 0, got {self.refine_rejected}")
        if self.verify_delta < 0 or self.max_candidates < 1:
            raise ValueError(
                "need verify_delta >= 0 and max_candidates >= 1, got "
                f"{self.verify_delta}, {self.max_candidates}"
            )

    @property
    def uses_memory(self) -> bool:
        """Whether the system reads and writes an object memory."""
        return self.system == "proposed"


@dataclass
class TaskRecord:
    """What the pipeline decided and measured in one task (no simulator truth).

    Attributes
    ----------
    task : int
        Index of the task in its sequence.
    system, robot : str
        The system and the robot (worker) that ran it.
    success : bool
        Every step of the execution worked (the judge has the last word).
    reason : str
        Why not ("" on success).
    planned, actions : list of str
        Action kinds of the plans, and those carried out completely.
    handoff, active_perception : bool
        Whether the task used each primitive.
    recognized_id : str or None
        The memory id recognition answered (None: novel, or no memory): the
        registered candidate that was accepted, else the one within ``delta``
        whose registration was rejected.
    recognition_distance : float or None
        Its cosine distance (the nearest one when novel).
    registered : bool or None
        The stored model was registered (None when nothing was recognised).
    rejection : str
        Why the registration was rejected.
    candidates : list of dict
        Every stored model registered in the task, in order: ``id``,
        ``distance`` (cosine), ``accepted`` and ``reason`` (of a rejection).
    reused : bool
        The task ran on a stored model.
    memory_id : str or None
        The record written after the task (new or updated).
    memory_author : str or None
        The robot that first stored the recognised object (from its record's name).
    volume_first_m3, volume_used_m3, volume_final_m3 : float or None
        Conservative volume of the first view's model, of the model the task
        planned with (the registered one when reused), and at the end.
    uncertainty_ratio : float or None
        ``volume_used_m3 / volume_first_m3`` when a stored model was registered.
    feature_views : int
        Views whose features were stored (the first view and in-hand views).
    frames, tracked_frames, track_failures : int
        Frames captured, frames tracked while held, and those that failed.
    lost : str
        Why tracking lost the object ("" if never).
    replanned : int
        Times the rest of the task was planned again from the hand (the hold
        was not the planned one, or a handoff missed).
    retries : int
        Missed picks after which the task started again from a new view.
    distrusted : list of str
        Stored models a missed pick was planned on (at the registered pose, not
        after a put-down): the task's later attempts treat the object as new,
        and its model is stored as a new object.
    handoff_retries : int
        Missed handoffs after which the taker backed off.
    T_world_obj_final : list or None
        The estimate's last pose ``(4, 4)`` (for the evaluation's alignment).
    times : dict of str to float
        Wall seconds: ``perception``, ``recognition``, ``registration``,
        ``planning``, ``execution`` (robot motion, physics and rendering),
        ``tracking`` (masks, tracking and fusion), ``memory``.
    """

    task: int
    system: str
    robot: str = "robot-0"
    success: bool = False
    reason: str = ""
    planned: list[str] = field(default_factory=list)
    actions: list[str] = field(default_factory=list)
    handoff: bool = False
    active_perception: bool = False
    recognized_id: str | None = None
    recognition_distance: float | None = None
    registered: bool | None = None
    rejection: str = ""
    candidates: list[dict] = field(default_factory=list)
    reused: bool = False
    memory_id: str | None = None
    memory_author: str | None = None
    volume_first_m3: float | None = None
    volume_used_m3: float | None = None
    volume_final_m3: float | None = None
    uncertainty_ratio: float | None = None
    feature_views: int = 0
    frames: int = 0
    tracked_frames: int = 0
    track_failures: int = 0
    lost: str = ""
    replanned: int = 0
    retries: int = 0
    distrusted: list[str] = field(default_factory=list)
    handoff_retries: int = 0
    T_world_obj_final: list | None = None
    times: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return asdict(self)


class _Failure(Exception):
    pass


class _Retry(Exception):
    """A pick missed and the arm backed off: the object is still on the table."""


class _Timer:
    def __init__(self, times: dict[str, float]) -> None:
        self.times = times

    def __call__(self, key: str):
        timer = self

        class _T:
            def __enter__(self):
                self.t0 = time.perf_counter()

            def __exit__(self, *exc):
                timer.times[key] = timer.times.get(key, 0.0) + time.perf_counter() - self.t0

        return _T()


class LifelongPipeline:
    """Runs constrained placement tasks with one system, one robot and (proposed) one memory.

    Parameters
    ----------
    robot : Robot
        Any back end of the robot interface (its ``model``, ``cell`` and camera).
    config : PipelineConfig, optional
    memory : ObjectMemory, optional
        Required by the proposed system, refused by the others (they treat every
        object as new and must not touch a memory). Open it with
        ``descriptor=pipeline.descriptor`` and ``feature_dim`` (see
        :meth:`open_memory`).
    planner : ManipulationPlanner, optional
        Built from the robot (its roadmaps cached by the motion planner) if not given.
    name : str
        This robot's name, written into the records it stores (several robots
        may share one memory).
    progress : callable, optional
        ``progress(stage, frames)`` (see :data:`ProgressCallback`).

    Raises
    ------
    ValueError
        If the proposed system has no memory, or another system is given one.
    """

    def __init__(
        self,
        robot: Robot,
        config: PipelineConfig | None = None,
        memory: ObjectMemory | None = None,
        planner: ManipulationPlanner | None = None,
        name: str = "robot-0",
        progress: ProgressCallback | None = None,
    ) -> None:
        self.config = config or PipelineConfig()
        if self.config.uses_memory and memory is None:
            raise ValueError("the proposed system needs an object memory (memory=...)")
        if not self.config.uses_memory and memory is not None:
            raise ValueError(
                f"the {self.config.system} system treats every object as new: it takes no memory"
            )
        self.robot = robot
        self.memory = memory
        self.name = str(name)
        self.progress = progress
        self.rng = np.random.default_rng(self.config.seed)
        self.planner = planner or ManipulationPlanner(
            robot.model, robot.cell, robot.camera, config=self.config.planner
        )
        self._recognizer_args = {"delta": self.config.delta}
        self._failed_grasps: list[tuple[str, np.ndarray]] = []
        # The stored model the current attempt runs on (None: a new model), and
        # whether the object was put down and relocated in this attempt.
        self._reused_id: str | None = None
        self._relocated = False
        self._template = Recognizer(**self._recognizer_args) if self.config.uses_memory else None

    # ------------------------------------------------------------ memory
    @staticmethod
    def open_memory(root, create: bool = True) -> ObjectMemory:
        """Open (or create) a memory for the proposed system's descriptor.

        Raises ``ObjectMemoryError`` (a ``ValueError``) for a memory of another
        descriptor or schema, ``FileNotFoundError`` for a missing one with
        ``create`` False.
        """
        rec = Recognizer()
        return ObjectMemory(
            root, create=create, descriptor=rec.descriptor, feature_dim=rec.extractor.dim
        )

    @property
    def descriptor(self) -> str | None:
        """The recognition descriptor's name (None for systems without memory)."""
        return None if self._template is None else self._template.descriptor

    # ------------------------------------------------------------- tasks
    def _progress(self, stage: str, frames: int = 0) -> None:
        if self.progress is not None:
            self.progress(stage, frames)

    def run_sequence(
        self,
        tasks: Iterable[int],
        before_task: Callable[[int], None] | None = None,
        after_task: Callable[[int, TaskRecord], None] | None = None,
    ) -> list[TaskRecord]:
        """Run tasks in order with one memory.

        Parameters
        ----------
        tasks : iterable of int
            Task indices (the sequence's positions).
        before_task : callable, optional
            ``before_task(index)``: sets the task up (in simulation, puts the
            object on the table); the pipeline then only looks.
        after_task : callable, optional
            ``after_task(index, record)`` once a task ends (e.g. to judge and
            write it out).

        Returns
        -------
        list of TaskRecord
        """
        records = []
        for index in tasks:
            if before_task is not None:
                before_task(index)
            record = self.run_task(index)
            if after_task is not None:
                after_task(index, record)
            records.append(record)
        return records

    def run_task(self, index: int) -> TaskRecord:
        """Run one task on the object now on the table.

        Returns
        -------
        TaskRecord
            Never raises for a task that cannot be done (no object in view, no
            plan, a failed grasp, a lost object): ``success`` is False with the
            reason. Wrong arguments and bugs still raise.
        """
        record = TaskRecord(task=int(index), system=self.config.system, robot=self.name)
        timer = _Timer(record.times)
        # Grasps that failed in this task (tool, T_world_tool): a retry tries others.
        self._failed_grasps = []
        try:
            for attempt in range(1 + self.config.grasp_retries):
                try:
                    self._run(record, timer, retry=attempt < self.config.grasp_retries)
                    break
                except _Retry as missed:
                    record.retries += 1
                    logger.info("task %d: %s; the arm backed off, looking again", index, missed)
        except _Failure as failure:
            record.success = False
            record.reason = str(failure)
        logger.info(
            "task %d (%s): %s%s",
            index,
            self.config.system,
            "done" if record.success else "failed",
            "" if record.success else f": {record.reason}",
        )
        return record

    # ---------------------------------------------------------- internals
    def _perceive(self, timer: _Timer) -> tuple[RGBDFrame, np.ndarray, object, np.ndarray]:
        robot, model = self.robot, self.robot.model
        with timer("perception"):
            frame = robot.capture()
            state = robot.joint_states()
            robot_mask = model.pixel_mask(
                frame.camera, state, frame.depth, dilate_px=self.config.mask_dilate_px
            )
            try:
                table = find_table(frame, self.rng, exclude=robot_mask)
                mask = segment_object(
                    frame, table, exclude=robot_mask, workspace=robot.cell.layout.workspace()
                )
            except ValueError as err:
                raise _Failure(f"perception: {err}") from None
        return frame, mask, table, robot_mask

    def _relocate(self, est: ObjectEstimate, timer: _Timer) -> np.ndarray:
        """The object's pose ``(4, 4)`` on the table from a new view, near ``est``'s.

        Point-to-plane ICP of the view's object points to Ô's seen surface, from
        ``est.T_world_obj``; that pose stands when the fit fails.
        """
        self._relocated = True
        frame, mask, _, _ = self._perceive(timer)
        with timer("perception"):
            result = icp_point_to_plane(
                frame.points(mask=mask & frame.valid, frame="world"),
                est.surface,
                est.normals,
                est.T_world_obj,
                camera_position=frame.camera.position,
                config=self.config.refine,
                rng=self.rng,
            )
        if not result.ok:
            logger.info("after the put-down the pose is a guess: %s", result.reason)
            return est.T_world_obj
        return result.T_world_obj

    def _new_estimator(self) -> ObjectEstimator:
        cfg = self.config
        if cfg.system == "baseline":
            return OccupancyEstimator(self.rng)
        return TSDFEstimator(self.rng, cfg.tsdf, cfg.tracker)

    def _run(self, record: TaskRecord, timer: _Timer, retry: bool = False) -> None:
        cfg = self.config
        self._progress("perceive")
        frame, mask, table, robot_mask = self._perceive(timer)
        estimator = self._new_estimator()
        with timer("perception"):
            try:
                estimator.initialize(frame, mask, table)
            except ValueError as err:
                raise _Failure(f"first model: {err}") from None
            # The shadow of the first view cannot reach into the cell's solid boxes.
            estimator.exclude_space(self._excluded_boxes())
            first = estimator.estimate()
        record.volume_first_m3 = record.volume_used_m3 = float(first.volume)
        record.uncertainty_ratio = None
        self._reused_id, self._relocated = None, False

        features: list[np.ndarray] = []
        recognizer = None
        if cfg.uses_memory:
            self._progress("recognise")
            with timer("recognition"):
                recognizer = Recognizer.from_memory(self.memory, **self._recognizer_args)
                features.append(self._features(recognizer, frame.rgb, mask, frame.depth, frame))
                nearest = recognizer.nearest_objects(features[0], cfg.max_candidates)
            # A pick planned on a stored model missed: the registration is suspect,
            # so the retry plans as for a new object.
            nearest = [(i, d) for i, d in nearest if str(i) not in record.distrusted]
            record.recognition_distance = float(nearest[0][1]) if nearest else None
            reused = self._register_candidates(
                record, timer, nearest, recognizer.delta, frame, mask, table
            )
            if reused is not None:
                estimator = reused
                record.reused = True
                self._reused_id = record.recognized_id
                record.volume_used_m3 = float(estimator.estimate().volume)
                record.uncertainty_ratio = record.volume_used_m3 / record.volume_first_m3

        views: list[tuple[np.ndarray, float]] = []

        def finish() -> None:
            # After the task, failed or not, what was learnt is kept; an
            # interruption (Ctrl-C) or a bug leaves the memory as it was.
            try:
                final = estimator.estimate()
                record.volume_final_m3 = float(final.volume)
                record.T_world_obj_final = final.T_world_obj.tolist()
            except (RuntimeError, ValueError):
                pass
            if cfg.uses_memory and recognizer is not None:
                self._progress("remember", record.frames)
                with timer("memory"):
                    self._remember(record, estimator, recognizer, features, views)

        try:
            self._plan_and_execute(record, timer, estimator, views, retry)
        except _Failure:
            finish()
            raise
        finish()

    def _excluded_boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Where an object on the table cannot be: ``(T_world_box (4, 4), half_extents (3,))``.

        The static cell's boxes (bin walls, torso, camera mast), and four slabs
        around the objects' area of the layout (grown by ``config.area_margin``),
        where task objects stand by the cell's configuration (the segmentation
        only looks there).
        """
        boxes = [(b.T_world_box, b.half_extents) for b in self.robot.cell.boxes]
        lo, hi = self.robot.cell.layout.workspace()
        lo, hi, far = lo[:2] - self.config.area_margin, hi[:2] + self.config.area_margin, 10.0
        for axis in (0, 1):
            for side, edge in ((-1, lo[axis]), (1, hi[axis])):
                T = np.eye(4)
                T[axis, 3] = edge + side * far
                half = np.full(3, far)
                boxes.append((T, half))
        return boxes

    def _author(self, object_id: str) -> str | None:
        try:
            name = self.memory.info(object_id).get("name")
        except (KeyError, ValueError):
            return None
        return str(name).split(" ")[0] if name else None

    def _register_candidates(
        self, record: TaskRecord, timer, nearest, delta: float, frame, mask, table
    ) -> TSDFEstimator | None:
        """Register the nearest stored models in turn; the first accepted one's estimator.

        ``nearest`` is :meth:`Recognizer.nearest_objects`' list, nearest first.
        The nearest is registered when nearer than ``max(delta, verify_delta)``;
        after a rejection, the next ones only when nearer than ``delta`` (an
        object the features do not recognise is verified only as the nearest:
        behind a rejected one it was a bottle's model accepted for another
        bottle). An accepted candidate becomes ``recognized_id``; when none is,
        ``recognized_id`` stays the recognised one (within ``delta``, its
        registration rejected) or None (novel). None: start a new model.
        """
        for rank, (object_id, distance) in enumerate(nearest):
            if distance >= (max(delta, self.config.verify_delta) if rank == 0 else delta):
                break
            object_id = str(object_id)
            self._progress("register")
            with timer("registration"):
                estimator, reason = self._register(object_id, frame, mask, table)
            accepted = estimator is not None
            entry = {"id": object_id, "distance": float(distance), "accepted": accepted}
            record.candidates.append(entry if accepted else entry | {"reason": reason})
            if accepted:
                if distance >= delta:
                    logger.info(
                        "%s at distance %.3f (threshold %.3f) verified by registration",
                        object_id,
                        distance,
                        delta,
                    )
                record.recognized_id, record.recognition_distance = object_id, float(distance)
                record.registered, record.rejection = True, ""
                record.memory_author = self._author(object_id)
                return estimator
            if distance < delta and record.recognized_id is None:
                record.recognized_id, record.registered, record.rejection = object_id, False, reason
                record.memory_author = self._author(object_id)
        return None

    def _register(self, object_id: str, frame, mask, table) -> tuple[TSDFEstimator | None, str]:
        """Register a stored model: its estimator, or None and why it was rejected."""
        cfg = self.config
        try:
            volume = self.memory.load_model(object_id)
        except (KeyError, ValueError, OSError) as err:
            return None, f"stored model unreadable: {err}"
        pf = ParticleFilter(cfg.registration)
        result = pf.estimate(volume, frame, mask, table, self.rng)
        if result.accepted:
            # Not tested again when it stays near: a right partial model at a pose
            # refined to the millimetre may see through a few per cent of its
            # pixels at its edges. Farther, it must pass the tests or score no
            # worse on them than the filter's pose.
            T_world_obj = self._refine(volume, frame, mask, result.T_world_obj)
            if self._beyond(result.T_world_obj, T_world_obj) and not self._no_worse(
                pf, volume, frame, mask, table, result.T_world_obj, T_world_obj
            ):
                logger.info(
                    "registration refined far from the filter's pose fails the tests and "
                    "scores worse on them: the filter's pose stands"
                )
                T_world_obj = result.T_world_obj
        else:
            # The particles land within a centimetre; a thin side seen through at
            # that offset can fail a right model. The best hypotheses, refined,
            # face the same tests.
            refined = np.array(
                [
                    self._refine(volume, frame, mask, frame.camera.T_world_cam @ c.T_cam_obj)
                    for c in result.checks[: cfg.refine_rejected]
                ]
            ).reshape(-1, 4, 4)
            passed = self._passes(pf, volume, frame, mask, table, refined)
            if passed is None:
                logger.info("registration of %s rejected: %s", object_id, result.reason)
                return None, result.reason
            T_world_obj = refined[passed]
            logger.info("registration of %s accepted once refined", object_id)
        T_cam_obj = frame.camera.T_cam_world @ T_world_obj
        depth = np.ascontiguousarray(frame.depth, dtype=np.float32)
        lo, hi = volume.bounds
        obj_px = pixels_in_box(depth, frame.camera, T_cam_obj, lo, hi) & mask
        volume.integrate(depth, frame.camera, T_cam_obj, mask=obj_px, rgb=frame.rgb)
        estimator = TSDFEstimator.from_model(volume, T_world_obj, self.rng, cfg.tracker)
        # As for a new model: at this pose, nothing of the object lies in the table,
        # the cell's boxes or outside the objects' area (only unseen voxels change).
        estimator.exclude_space(self._excluded_boxes())
        return estimator, ""

    def _beyond(self, T_a: np.ndarray, T_b: np.ndarray) -> bool:
        """Whether two poses differ by more than :attr:`PipelineConfig.refine_tested_beyond`."""
        metres, degrees = self.config.refine_tested_beyond
        moved = np.linalg.norm(T_b[:3, 3] - T_a[:3, 3])
        turned = rotation_angle(T_a[:3, :3], T_b[:3, :3])
        return bool(moved > metres or turned > np.deg2rad(degrees))

    @staticmethod
    def _no_worse(pf, volume, frame, mask, table, T_filter, T_refined, slack=0.02) -> bool:
        """Whether a refined pose passes the rejection tests or scores no worse than the filter's.

        No worse: it explains no less of the object's pixels and sees through
        no more of them, each within ``slack``.
        """
        Ts = frame.camera.T_cam_world @ np.stack([T_filter, T_refined])
        before, after = pf.check(volume, Ts, frame, mask, table)
        return after.passed or (
            after.explained >= before.explained - slack
            and after.see_through <= before.see_through + slack
        )

    @staticmethod
    def _passes(pf, volume, frame: RGBDFrame, mask, table, Ts_world_obj) -> int | None:
        """Index of the first pose ``(P, 4, 4)`` that passes ``pf``'s rejection tests."""
        if len(Ts_world_obj) == 0:
            return None
        checks = pf.check(volume, frame.camera.T_cam_world @ Ts_world_obj, frame, mask, table)
        return next((j for j, c in enumerate(checks) if c.passed), None)

    def _refine(self, volume, frame: RGBDFrame, mask: np.ndarray, T_world_obj: np.ndarray):
        """The registered pose refined by point-to-plane ICP on the object's observed points.

        The particle filter's pose is good to a centimetre and a few degrees; a
        suction cup must land within millimetres. Returns the refined pose
        ``(4, 4)``, or the given one when ICP fails.
        """
        points, normals, _ = volume.surface_points()
        source = frame.points(mask=mask & frame.valid, frame="world")
        result = icp_point_to_plane(
            source,
            points,
            normals,
            T_world_obj,
            camera_position=frame.camera.position,
            config=self.config.refine,
            rng=self.rng,
        )
        if not result.ok:
            logger.info("registration kept unrefined: %s", result.reason)
            return T_world_obj
        return result.T_world_obj

    def _plan_and_execute(
        self, record, timer, estimator: ObjectEstimator, views, retry: bool = False
    ) -> None:
        robot, model, cfg = self.robot, self.robot.model, self.config
        holder: list[str | None] = [None]
        lost: list[str] = [""]

        def on_hold(arm: str, holding: bool) -> None:
            if holding:
                holder[0] = arm
                T_tool = model.tool_pose(arm, robot.joint_states().joints[arm])
                estimator.grasped(T_tool)
                # The tool's own body is not the object (the robot knows its model):
                # what the hand hides around the grasp leaves U there.
                boxes = model.specs[arm].tool.solid_boxes()
                estimator.exclude_space([(T_tool @ T, half) for T, half in boxes])
            elif holder[0] == arm:
                # Let go here: the pose follows the hand up to this instant.
                estimator.moved(model.tool_pose(arm, robot.joint_states().joints[arm]))
                holder[0] = None

        def on_frame(frame: RGBDFrame, state) -> bool:
            record.frames += 1
            arm = holder[0]
            if arm is None:
                return True
            t0 = time.perf_counter()
            robot_mask = model.pixel_mask(
                frame.camera, state, frame.depth, dilate_px=cfg.mask_dilate_px
            )
            static = None
            if cfg.cell_margin is not None:
                static = robot.cell.pixel_mask(frame.camera, frame.depth, cfg.cell_margin)
            ee = model.tool_pose(arm, state.joints[arm])
            result = estimator.update(frame, ee, robot_mask, static)
            record.tracked_frames += 1
            if not result.ok:
                record.track_failures += 1
            if result.lost:
                # The pose follows the hand from here on; nothing more is fused.
                lost[0] = lost[0] or result.reason or "tracking lost the object"
            elif result.ok and cfg.uses_memory:
                self._keep_view(frame, estimator, robot_mask, views, static)
            record.times["tracking"] = record.times.get("tracking", 0.0) + (
                time.perf_counter() - t0
            )
            if self.progress is not None and record.frames % 10 == 0:
                self._progress(record.actions[-1] if record.actions else "pick", record.frames)
            return True

        def execute(action) -> None:
            t0 = time.perf_counter()
            tracking_before = record.times.get("tracking", 0.0)
            result = execute_plan(robot, TaskPlan(True, [action]), on_frame, cfg.fps, on_hold)
            if holder[0] is not None:
                # The hand went on moving after the last frame: the pose read to plan
                # from the hand must be where the object is now, not at that frame.
                arm = holder[0]
                estimator.moved(model.tool_pose(arm, robot.joint_states().joints[arm]))
            spent = time.perf_counter() - t0 - (record.times.get("tracking", 0.0) - tracking_before)
            record.times["execution"] = record.times.get("execution", 0.0) + spent
            record.actions.extend(result.done)
            if not result.success:
                if retry and isinstance(action, Pick) and holder[0] is None:
                    self._failed_grasps.append((action.tool, action.T_world_tool))
                    if self._reused_id is not None and not self._relocated:
                        # Planned on the registered pose itself (not on a pose
                        # guessed after a put-down): the registration is suspect.
                        record.distrusted.append(self._reused_id)
                    self._back_off(action.arm, action.descend, action.approach, "pick")
                    raise _Retry(f"execution: {result.reason}")
                if (
                    isinstance(action, Handoff)
                    and holder[0] == action.giver
                    and not lost[0]
                    and record.handoff_retries < cfg.handoff_retries
                ):
                    # The taker closed on nothing; the giver still holds the
                    # object, so the taker backs off and the rest is planned
                    # again from the giver's hand.
                    moved = self._back_off(
                        action.taker, action.taker_descend, action.taker_approach, "handoff"
                    )
                    record.handoff_retries += 1
                    if moved.holding.get(action.giver) is False:
                        # The missed grasp knocked the object off the giver's tool.
                        on_hold(action.giver, False)
                        raise _Failure(
                            f"execution: {result.reason}; the {action.giver} arm's tool "
                            "lost the object"
                        )
                    return self._replan_from_hand(
                        record, timer, estimator, action.giver, result.reason
                    )
                raise _Failure(f"execution: {result.reason}")
            return None

        def run(plan: TaskPlan) -> None:
            record.planned.extend(plan.kinds)
            record.handoff |= "handoff" in plan.kinds
            record.active_perception |= "active_perception" in plan.kinds
            self._progress(plan.kinds[0] if plan.kinds else "execute", record.frames)
            actions = list(plan.actions)
            i = 0
            while i < len(actions):
                again = execute(actions[i])
                if again is not None:
                    # A missed handoff: the rest of the task as planned again.
                    actions[i:] = again.actions
                    record.planned.extend(again.kinds)
                    continue
                if i + 1 < len(actions) and isinstance(actions[i + 1], Place | Handoff):
                    rest = self._replan_held(record, timer, estimator, actions[i], lost[0])
                    if rest is not None:
                        actions[i + 1 :] = rest.actions
                        record.handoff = "handoff" in record.actions or "handoff" in rest.kinds
                i += 1
            if lost[0]:
                record.lost = lost[0]

        self._progress("plan", record.frames)
        with timer("planning"):
            plan = self.planner.plan(
                estimator.estimate(), robot.joint_states(), avoid=self._failed_grasps
            )
        if not plan.success:
            record.planned.extend(plan.kinds)
            raise _Failure(f"planning: {plan.reason}")
        put_downs = 0
        while True:
            run(plan)
            if not plan.replan_after:
                break
            arm = holder[0]
            if arm is None:
                raise _Failure("after active perception no tool holds the object")
            self._progress("plan", record.frames)
            with timer("planning"):
                est: ObjectEstimate = estimator.estimate()
                state = robot.joint_states()
                T_obj_tool = invert_transform(est.T_world_obj) @ model.tool_pose(
                    arm, state.joints[arm]
                )
                rest = self.planner.plan_held(est, arm, T_obj_tool, state)
            if not rest.success and cfg.put_down and put_downs == 0:
                put_downs += 1
                rest = self._put_down_and_plan(record, timer, estimator, plan, run, rest.reason)
            if not rest.success:
                record.planned.extend(rest.kinds)
                raise _Failure(f"planning after active perception: {rest.reason}")
            plan = rest
        record.success = True

    def _put_down_and_plan(self, record, timer, estimator, plan: TaskPlan, run, why: str):
        """Put the object back on the table and plan the task again from there.

        After active perception nothing could be planned from the hand (``why``):
        the object goes back where it was picked (:meth:`ManipulationPlanner.plan_put_down`),
        falls the release's ``rise`` onto the table, and the task is planned anew
        with the estimate that active perception improved (it may look closer
        once more; it is not put down twice). Returns the new plan (``success``
        False with the reason when there is none); raises when the put-down fails.
        """
        pick, active = (plan.actions + [None, None])[:2]
        if not (isinstance(pick, Pick) and isinstance(active, ActivePerception)):
            return TaskPlan(False, reason=f"{why}; no pick and turn to put it down by")
        robot = self.robot
        with timer("planning"):
            est, T_obj_tool = self._hold(estimator, pick.arm)
            down = self.planner.plan_put_down(est, pick, active, T_obj_tool)
        if not down.success:
            return TaskPlan(False, reason=f"{why}; putting it down: {down.reason}")
        logger.info("%s: %s", why, down)
        run(down)
        # It fell the release's height onto the table; where it came to rest is
        # found by fitting the model's surface to a new view.
        est = estimator.estimate()
        T = est.T_world_obj.copy()
        T[2, 3] -= down.actions[0].rise
        estimator.reset(self._relocate(est.moved(T), timer))
        with timer("planning"):
            again = self.planner.plan(estimator.estimate(), robot.joint_states())
        record.replanned += 1
        if not again.success:
            again.reason = f"{why}; put down: {again.reason}"
        return again

    def _back_off(
        self, arm: str, descend: np.ndarray, approach: np.ndarray, what: str
    ) -> MotionResult:
        """After a missed grasp: let go, back the arm out along its approach, and home.

        Returns the motion's result, whose ``holding`` says what the tools hold after it.
        """
        robot = self.robot
        off = let_go(robot, arm)
        if not off.success:
            raise _Failure(f"execution: backing off after a missed {what}: {off.reason}")
        home = self.planner.home[arm][None]
        path = np.vstack([np.asarray(descend)[::-1], np.asarray(approach)[::-1], home])
        moved = robot.follow_path(arm, path, None, self.config.fps)
        if not moved.success:
            raise _Failure(f"execution: backing off after a missed {what}: {moved.reason}")
        return moved

    def _replan_held(self, record, timer, estimator, done, lost: str) -> TaskPlan | None:
        """The rest planned again from the hand when the tracked hold is not the planned one.

        ``done`` is the action just carried out (a ``Pick`` or a ``Handoff``, whose
        ``T_obj_tool`` was planned) and a place or a handoff follows. None: keep
        the plan (the hold is as planned, tracking lost the object, or nothing
        can be planned from here).
        """
        cfg = self.config
        if lost or not isinstance(done, Pick | Handoff):
            return None
        arm = done.taker if isinstance(done, Handoff) else done.arm
        T_obj_tool = self._hold(estimator, arm)[1]
        d = invert_transform(np.asarray(done.T_obj_tool)) @ T_obj_tool
        turn = np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1.0, 1.0)))
        if np.linalg.norm(d[:3, 3]) <= cfg.replan_shift and turn <= cfg.replan_turn_deg:
            return None
        why = f"the hold is {1000 * np.linalg.norm(d[:3, 3]):.1f} mm, {turn:.1f} deg from the plan"
        try:
            return self._replan_from_hand(record, timer, estimator, arm, why)
        except _Failure:
            logger.info("%s: the planned rest is kept", why)
            return None

    def _hold(self, estimator, arm: str) -> tuple[ObjectEstimate, np.ndarray]:
        """The estimate now and the tool's pose in its object frame ``(4, 4)``."""
        est: ObjectEstimate = estimator.estimate()
        state = self.robot.joint_states()
        T_tool = self.robot.model.tool_pose(arm, state.joints[arm])
        return est, invert_transform(est.T_world_obj) @ T_tool

    def _replan_from_hand(self, record, timer, estimator, arm: str, why: str) -> TaskPlan:
        """Plan the rest of the task for the object held by ``arm``; raise when none."""
        with timer("planning"):
            est, T_obj_tool = self._hold(estimator, arm)
            rest = self.planner.plan_held(est, arm, T_obj_tool, self.robot.joint_states())
        logger.info("%s: %s", why, rest if rest.success else rest.reason)
        if not rest.success:
            raise _Failure(f"planning again from the hand ({why}): {rest.reason}")
        record.replanned += 1
        return rest

    # ------------------------------------------------------------ features
    def _features(self, recognizer: Recognizer, rgb, mask, depth, frame) -> np.ndarray:
        """The 8 rotations' features ``(8, D)`` of one object view."""
        try:
            crop = crop_object(rgb, mask, size=recognizer.crop_size)
            scale = crop_scale(mask, depth, frame.camera.fx, size=recognizer.crop_size)
            views = rotations(crop, 8)
            return recognizer.features_of(views, np.full(len(views), scale))
        except ValueError as err:
            raise _Failure(f"recognition: {err}") from None

    def _keep_view(self, frame: RGBDFrame, estimator, robot_mask, views, static=None) -> None:
        """Keep an in-hand view (crop and scale) for the task's features if little is occluded.

        ``robot_mask`` and ``static`` (or None) are ``(H, W) bool``: the robot's
        pixels (which occlude) and the static cell's (which are not the object).
        """
        if not isinstance(estimator, TSDFEstimator) or estimator.volume is None:
            return
        camera = frame.camera
        depth = np.ascontiguousarray(frame.depth, dtype=np.float32)
        box = pixels_in_volume(
            depth, camera, camera.T_cam_world @ estimator.T_world_obj, estimator.volume
        )
        if static is not None:
            box &= ~static
        n_box = int(np.count_nonzero(box))
        if n_box < MIN_OBJECT_PIXELS:
            return
        obj = box & ~robot_mask
        if 1.0 - np.count_nonzero(obj) / n_box > self.config.max_occlusion:
            return
        size = self._template.crop_size
        try:
            crop = crop_object(frame.rgb, obj, size=size)
            scale = crop_scale(obj, depth, camera.fx, size=size)
        except ValueError:
            return
        views.append((crop, scale))

    def _remember(self, record, estimator, recognizer, features, views) -> None:
        """Store the model, the task's features and re-clustered centres."""
        if not isinstance(estimator, TSDFEstimator) or estimator.volume is None or not features:
            return
        cfg = self.config
        if views and cfg.feature_views:
            pick = np.linspace(0, len(views) - 1, min(cfg.feature_views, len(views))).round()
            chosen = [views[int(i)] for i in np.unique(pick)]
            crops = np.stack([c for c, _ in chosen])
            scales = np.array([s for _, s in chosen])
            features.append(recognizer.features_of(crops, scales))
        in_hand = len(features[1]) if len(features) > 1 else 0
        record.feature_views = 1 + in_hand
        new = np.concatenate(features).astype(np.float32)
        memory = self.memory
        if (
            record.reused
            and record.recognized_id is not None
            and record.recognized_id not in record.distrusted
        ):
            try:
                old = memory.load_features(record.recognized_id)
            except (KeyError, ValueError, OSError) as err:
                logger.warning(
                    "cannot read %s's features (%s): stored as new", record.recognized_id, err
                )
            else:
                all_features = np.concatenate([old, new])
                centers = self._centers(all_features)
                memory.update(record.recognized_id, estimator.volume, all_features, centers)
                record.memory_id = record.recognized_id
                return
        centers = self._centers(new)
        record.memory_id = memory.add(
            estimator.volume, new, centers, name=f"{self.name} task {record.task}"
        )

    def _centers(self, features: np.ndarray) -> np.ndarray:
        of = ObjectFeatures(k=self.config.k, seed=self.config.seed)
        of.add(features)
        return of.centers()
