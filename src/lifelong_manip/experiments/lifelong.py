"""The paper's experiments: a sequence of constrained placement tasks, three systems, Table I.

:func:`run_experiment` runs the same task sequence with each system of
:data:`~lifelong_manip.pipeline.SYSTEMS` in simulation and writes an output folder:

``tasks.jsonl``
    One JSON record per task and system, appended as each task ends: the
    pipeline's own record (:class:`~lifelong_manip.pipeline.TaskRecord`) joined
    with the simulator's truth, read here by the evaluation only: ``object``
    (which object the task really was), ``success`` and ``reason`` (the
    judge's), ``recognition`` (``tp``, ``fn``, ``fp``, ``tn``), and
    ``times["rendering"]``, the simulator's share of the others (its frames).
``results.json``
    The counts per system (:func:`summarize`), the proposed system's
    recognition, rejection, uncertainty and Chamfer figures, ``wall_s`` (this
    invocation's: after ``--resume``, only the resumed part, and ``resumed`` is
    true).
``sequence.json``
    The tasks and the options, so that ``--resume`` goes on with the same ones.
``summary.md``, ``report.html``, PNG plots
    :func:`lifelong_manip.experiments.report.write_report`.

Jobs run in parallel processes (``jobs``), one per system, and for the proposed
system one per robot (``workers``): the task sequence is dealt round-robin to
the robots, which share one memory folder as robots sharing a dataset would.
Which memory record holds which true object is evaluation data and lives in
``evaluation-labels.jsonl`` inside the memory folder (the memory ignores it).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import multiprocessing as mp
import os
import shutil
import sys
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..geometry.chamfer import chamfer_one_sided, chamfer_symmetric
from ..pipeline import SYSTEMS, LifelongPipeline, PipelineConfig
from ..pose import TrackerConfig
from ..sim.objects import BUILTIN_OBJECTS, ObjectAsset, builtin_object, load_user_object
from ..sim.tasks import PAPER_COUNTS, Task, generate_tasks, paper_protocol
from ..tsdf import TSDFConfig
from .machine import machine

__all__ = [
    "LABELS_NAME",
    "SHORT_COUNTS",
    "ExperimentOptions",
    "OutputExistsError",
    "load_objects",
    "read_records",
    "run_experiment",
    "sequence_tasks",
    "summarize",
]

logger = logging.getLogger(__name__)

#: The short sequence of ``lifelong-manip run``: every built-in object three times.
SHORT_COUNTS = {name: 3 for name in BUILTIN_OBJECTS}

#: Evaluation labels (memory id -> true object) kept inside the memory folder.
LABELS_NAME = "evaluation-labels.jsonl"

RECORDS_NAME = "tasks.jsonl"
SEQUENCE_NAME = "sequence.json"
RESULTS_NAME = "results.json"
#: One INFO log per job (``proposed-0.log``, ``baseline.log``, ...) in this subfolder.
LOGS_DIR = "logs"


class OutputExistsError(FileExistsError):
    """The output folder exists and neither ``resume`` nor ``overwrite`` was asked for."""


@dataclass(frozen=True)
class ExperimentOptions:
    """What :func:`run_experiment` runs and where it writes.

    Attributes
    ----------
    out : Path
        Output folder.
    memory : Path
        The proposed system's object memory (persists between runs).
    protocol : {"short", "paper"}
        12 tasks (every object three times) or the paper's 55.
    seed : int
        Task sequence and noise seed.
    systems : tuple of str
        Which systems to run (default all three).
    workers : int
        Robots running the proposed system in parallel on one memory.
    jobs : int
        Parallel processes (default: the CPU count).
    objects : Path or None
        A folder of the user's object folders (google_16k layout, OBJ, PLY)
        instead of the built-in objects.
    resume, overwrite, fresh : bool
        Go on with an interrupted run in ``out``; replace ``out``; start from
        an empty memory.
    max_tasks : int or None
        Only the first tasks of the sequence (for quick checks and tests).
    order : tuple of str or None
        An explicit sequence of object names instead of the protocol's.
    fast : bool
        2 mm voxels, few tracking particles and two in-hand feature views
        instead of the paper's settings (quick checks and tests).
    fps : float
        Frames per second captured during execution.
    delta : float or None
        Novelty threshold of recognition (None: the descriptor's calibrated one).
    progress : bool
        Print progress lines on stderr.
    """

    out: Path
    memory: Path
    protocol: str = "short"
    seed: int = 0
    systems: tuple[str, ...] = SYSTEMS
    workers: int = 1
    jobs: int | None = None
    objects: Path | None = None
    resume: bool = False
    overwrite: bool = False
    fresh: bool = False
    max_tasks: int | None = None
    order: tuple[str, ...] | None = None
    fast: bool = False
    fps: float = 10.0
    delta: float | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        if self.protocol not in ("short", "paper"):
            raise ValueError(f"protocol must be 'short' or 'paper', got {self.protocol!r}")
        unknown = [s for s in self.systems if s not in SYSTEMS]
        if unknown or not self.systems:
            raise ValueError(f"systems must be among {SYSTEMS}, got {list(self.systems)}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.jobs is not None and self.jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs}")
        if self.resume and self.overwrite:
            raise ValueError("resume and overwrite exclude each other")
        if self.max_tasks is not None and self.max_tasks < 1:
            raise ValueError(f"max_tasks must be >= 1, got {self.max_tasks}")

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        d = asdict(self)
        for key in ("out", "memory", "objects"):
            d[key] = None if d[key] is None else str(d[key])
        d["systems"] = list(self.systems)
        d["order"] = None if self.order is None else list(self.order)
        return d


# ---------------------------------------------------------------- objects, tasks
def load_objects(folder: Path | None) -> dict[str, ObjectAsset]:
    """The built-in objects, or the user's objects under ``folder`` (one subfolder each).

    Raises
    ------
    ValueError
        If ``folder`` is not a folder, or holds no object folder with a usable mesh.
    """
    if folder is None:
        return {name: builtin_object(name) for name in BUILTIN_OBJECTS}
    from .recognition import object_folders

    assets, problems = {}, []
    for sub in object_folders(folder):
        try:
            asset = load_user_object(sub)
        except (ValueError, OSError) as err:
            problems.append(f"{sub.name}: {err}")
            continue
        assets[asset.name] = asset
    if not assets:
        raise ValueError(
            f"{folder} holds no usable object mesh (expected subfolders with "
            f"google_16k/textured.obj, an OBJ or a PLY): {'; '.join(problems) or 'none found'}"
        )
    for problem in problems:
        logger.warning("skipped %s", problem)
    return assets


def sequence_tasks(
    protocol: str,
    seed: int,
    assets: Mapping[str, ObjectAsset],
    builtin: bool = True,
    order: Sequence[str] | None = None,
) -> list[Task]:
    """The task sequence: ``order`` (object names, in order) or a protocol's.

    ``short``: each object 3 times in random order; ``paper``: the paper's 55
    tasks (with the user's objects, 55 spread evenly). Faces, yaws and positions
    are drawn from ``seed``.

    Raises ``ValueError`` for a name in ``order`` that is not among ``assets``.
    """
    rng = np.random.default_rng(seed)
    if order:
        unknown = sorted(set(order) - set(assets))
        if unknown:
            raise ValueError(
                f"unknown object(s) {', '.join(unknown)} in the sequence: expected names "
                f"among {', '.join(sorted(assets))}"
            )
        drawn = generate_tasks(Counter(order), rng, assets=assets, shuffle=False)
        by_name: dict[str, list[Task]] = {}
        for task in drawn:
            by_name.setdefault(task.object_name, []).append(task)
        return [replace(by_name[name].pop(0), index=i) for i, name in enumerate(order)]
    if protocol == "paper":
        if builtin:
            return paper_protocol(seed)
        names = sorted(assets)
        n = sum(PAPER_COUNTS.values())
        counts = {name: n // len(names) + (i < n % len(names)) for i, name in enumerate(names)}
        return generate_tasks(counts, rng, assets=assets)
    return generate_tasks({name: 3 for name in sorted(assets)}, rng, assets=assets)


# ------------------------------------------------------------------ file helpers
@contextlib.contextmanager
def _locked_append(path: Path):
    with open(path, "a", encoding="utf-8") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield f
            f.flush()
            os.fsync(f.fileno())
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _append_json(path: Path, record: dict) -> None:
    with _locked_append(path) as f:
        f.write(json.dumps(record) + "\n")


def read_records(path: Path) -> list[dict]:
    """The records of a JSON-lines file; a last line cut by a crash is skipped."""
    if not path.exists():
        return []
    out = []
    lines = path.read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                logger.warning("%s: last line incomplete (a killed run), skipped", path)
                continue
            raise ValueError(f"{path}: line {i + 1} is not JSON") from None
    return out


def _labels(memory_root: Path) -> dict[str, dict]:
    """Memory id -> {"object", "T_asset_model", "poses"}.

    The object is the first line's; ``T_asset_model`` the last recorded pose of
    the model in the true mesh's frame, ``poses`` all of them (one per task
    that ended with the object tracked), oldest first.
    """
    out: dict[str, dict] = {}
    for row in read_records(memory_root / LABELS_NAME):
        entry = out.setdefault(
            row["id"], {"object": row["object"], "T_asset_model": None, "poses": []}
        )
        if row.get("T_asset_model") is not None:
            entry["T_asset_model"] = row["T_asset_model"]
            entry["poses"].append(row["T_asset_model"])
    return out


# ------------------------------------------------------------------------- jobs
class _Forward(logging.Handler):
    """Pass the package's records at ``level`` and above on to the root handlers."""

    def emit(self, record: logging.LogRecord) -> None:
        for handler in logging.getLogger().handlers:
            if record.levelno >= handler.level:
                handler.handle(record)


@contextlib.contextmanager
def _job_log(out: Path, key: str):
    """Log the package at INFO into ``out/logs/<key>.log`` while a job runs.

    The file is appended to, so a resumed run goes on with it; the console
    keeps the level it had (WARNING unless ``--verbose``).
    """
    path = out / LOGS_DIR / f"{key.replace('/', '-')}.log"
    path.parent.mkdir(parents=True, exist_ok=True)
    package = logging.getLogger("lifelong_manip")
    old = package.level, package.propagate
    to_file = logging.FileHandler(path, encoding="utf-8")
    to_file.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    to_file.setLevel(logging.INFO)
    console = _Forward(level=logging.getLogger().getEffectiveLevel())
    package.addHandler(to_file)
    package.addHandler(console)
    package.setLevel(min(logging.INFO, console.level))
    package.propagate = False
    try:
        yield path
    finally:
        package.removeHandler(to_file)
        package.removeHandler(console)
        package.setLevel(old[0])
        package.propagate = old[1]
        to_file.close()


def _configs(system: str, options: ExperimentOptions, seed: int) -> PipelineConfig:
    cfg = PipelineConfig(system=system, fps=options.fps, seed=seed, delta=options.delta)
    if options.fast:
        cfg = replace(
            cfg,
            tsdf=TSDFConfig(voxel_size=0.002, truncation_voxels=3.0),
            tracker=TrackerConfig(n_particles=60),
            feature_views=2,
        )
    return cfg


@dataclass
class _Job:
    """Tasks of one system run in order in one process.

    The proposed system's tasks share a memory and run in order in one job per
    worker (robot); the others remember nothing between tasks, so their tasks
    are cut into parts that the pool runs side by side (``part``).
    """

    system: str
    worker: int
    indices: list[int]
    options: ExperimentOptions
    tasks: list[dict] = field(default_factory=list)
    part: int | None = None

    @property
    def row(self) -> str:
        """The progress line: one per robot of the proposed system, one per other system."""
        return self.system if self.system != "proposed" else f"proposed/{self.worker}"

    @property
    def key(self) -> str:
        """Names the job (its log file)."""
        return self.row if self.part is None else f"{self.system}/{self.part}"


def _task_seeds(seed: int, system: str, index: int) -> tuple[np.random.Generator, ...]:
    """The robot's and the pipeline's generators for one task.

    Seeded by the run's seed, the system and the task's index alone, so that a
    task sees the same noise however the tasks are split into jobs.
    """
    s = SYSTEMS.index(system)
    return np.random.default_rng((seed, s, index, 0)), np.random.default_rng((seed, s, index, 1))


def _jobs(tasks: Sequence[dict], options: ExperimentOptions, n_proc: int) -> list[_Job]:
    """The run's jobs, the proposed system's first (they take longest and cannot be cut).

    Each memory-less system's tasks are cut into parts of at least 3 tasks,
    about 4 parts per process, taken in turn by system.
    """
    indices = list(range(len(tasks)))
    jobs = []
    parts = []
    size = max(3, -(-len(indices) // (4 * max(n_proc, 1))))
    for system in options.systems:
        if system == "proposed":
            for w in range(options.workers):
                jobs.append(_Job(system, w, indices[w :: options.workers], options, list(tasks)))
        elif n_proc == 1 or len(indices) <= size:
            parts.append([_Job(system, 0, indices, options, list(tasks))])
        else:
            chunks = [indices[i : i + size] for i in range(0, len(indices), size)]
            parts.append(
                [_Job(system, 0, c, options, list(tasks), part=k) for k, c in enumerate(chunks)]
            )
    for k in range(max((len(p) for p in parts), default=0)):
        jobs.extend(p[k] for p in parts if k < len(p))
    return jobs


_interrupted = False


def note_interrupt(signum, frame) -> None:
    """SIGINT handler for the command: remember the interrupt, then raise it.

    A library that catches the ``KeyboardInterrupt`` somewhere inside a task
    (a kernel being compiled) cannot then make the run go on: the sequence
    stops before its next task.
    """
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def _run_job(job: _Job, queue=None) -> int:
    """Run one job's tasks in this process (a fresh simulator); returns tasks completed."""
    from ..sim.backend import SimRobot
    from ..sim.world import VERDICT_SETTLE_STEPS, SimWorld

    options = job.options
    logging.basicConfig(level=logging.WARNING)
    assets = load_objects(options.objects)
    tasks = [Task.from_dict(t) for t in job.tasks]
    records_path = options.out / RECORDS_NAME
    done = {
        r["task"]
        for r in read_records(records_path)
        if r["system"] == job.system
        and (job.system != "proposed" or r.get("worker", 0) == job.worker)
    }
    todo = [i for i in job.indices if i not in done]
    if not todo:
        return 0
    seed = options.seed * 1000 + 17 * job.worker + SYSTEMS.index(job.system)
    world = SimWorld()
    robot = SimRobot(world, np.random.default_rng(seed))  # reseeded for every task
    memory = None
    name = f"robot-{job.worker}"
    current = {"task": -1, "object": ""}

    def progress(stage: str, frames: int) -> None:
        if queue is not None:
            queue.put((job.row, current["task"], current["object"], stage, frames))

    config = _configs(job.system, options, seed)
    if config.uses_memory:
        memory = LifelongPipeline.open_memory(options.memory)
    pipeline = LifelongPipeline(robot, config, memory=memory, name=name, progress=progress)
    completed = 0
    log = contextlib.ExitStack()
    log.enter_context(_job_log(options.out, job.key))
    try:
        for index in todo:
            if _interrupted:
                raise KeyboardInterrupt
            task = tasks[index]
            asset = assets[task.object_name]
            current.update(task=index, object=task.object_name)
            logger.info("%s task %d: %s", job.key, index, task.object_name)
            known = {v["object"] for v in _labels(options.memory).values()} if memory else set()
            robot.rng, pipeline.rng = _task_seeds(options.seed, job.system, index)
            robot.reset()
            body = world.setup_task(task, asset)
            world.judge.start_task(body)
            render_before = world.render_s
            record = pipeline.run_task(index)
            record.times["rendering"] = world.render_s - render_before  # within the others
            world.settle(max_steps=VERDICT_SETTLE_STEPS)
            verdict = world.judge.verdict()
            logger.info("%s task %d: the judge's verdict %s", job.key, index, verdict.to_dict())
            row = record.to_dict()
            row.update(
                worker=job.worker,
                object=task.object_name,
                pipeline_success=record.success,
                pipeline_reason=record.reason,
                success=bool(verdict.success),
                reason="" if verdict.success else (record.reason or verdict.reason),
                judge=verdict.to_dict(),
                recognition=None,
            )
            if memory is not None:
                row["recognition"] = _recognition_outcome(
                    record.recognized_id, task.object_name, known, _labels(options.memory)
                )
                row["cross_worker"] = bool(
                    row["recognition"] == "tp"
                    and record.memory_author is not None
                    and record.memory_author != name
                )
                if record.memory_id is not None:
                    # Also when tracking was lost (most often after the release,
                    # the object hidden in the bin): the Chamfer figure takes the
                    # recorded pose that fits best, so a poor one costs nothing.
                    T_asset_model = None
                    if record.T_world_obj_final is not None:
                        T_true = world.judge.object_pose(body)
                        T_asset_model = (
                            np.linalg.inv(T_true) @ np.asarray(record.T_world_obj_final)
                        ).tolist()
                    _append_json(
                        options.memory / LABELS_NAME,
                        {
                            "id": record.memory_id,
                            "object": task.object_name,
                            "T_asset_model": T_asset_model,
                            "lost": bool(record.lost),
                            "task": index,
                            "worker": job.worker,
                        },
                    )
            world.judge.stop_task()
            _append_json(records_path, row)
            completed += 1
            progress("done", record.frames)
    finally:
        log.close()
        world.close()
        if memory is not None:
            memory.close()
    return completed


def _recognition_outcome(
    recognized: str | None, truth: str, known: set[str], labels: Mapping[str, dict]
) -> str:
    """Tp / fp (a memory id answered: right or wrong object), fn / tn (novel: known or not)."""
    if recognized is not None:
        label = labels.get(recognized, {}).get("object")
        return "tp" if label == truth else "fp"
    return "fn" if truth in known else "tn"


def _job_entry(args) -> int:
    """One job in a worker process, its numba kernels on one thread (the jobs share the CPUs).

    Not by the ``NUMBA_NUM_THREADS`` variable: numba read it when this module
    was imported, and a value changed after its threads started (kernels loaded
    from the cache start them before any compilation rereads the variable) makes
    the next compilation raise.
    """
    import numba

    job, queue = args
    numba.set_num_threads(1)
    return _run_job(job, queue)


class _Progress:
    """One status part per robot or system on stderr (task, stage, frames), redrawn in place."""

    def __init__(self, jobs: Sequence[_Job], enabled: bool) -> None:
        self.enabled = enabled
        self.state = {j.row: ("", -1, "", "waiting", 0) for j in jobs}
        self.totals = Counter()
        for j in jobs:
            self.totals[j.row] += len(j.indices)
        self.done = Counter()
        self.tty = sys.stderr.isatty()
        self.last = 0.0

    def update(self, key, task, obj, stage, frames) -> None:
        if stage == "done":
            self.done[key] += 1
        self.state[key] = (key, task, obj, stage, frames)
        if not self.enabled:
            return
        now = time.monotonic()
        if stage == "done" or not self.tty:
            if stage == "done":
                n, total = self.done[key], self.totals[key]
                print(f"[{key}] task {task} ({obj}) finished: {n}/{total}", file=sys.stderr)
            return
        if now - self.last < 0.5:
            return
        self.last = now
        parts = []
        for k, (_, t, _obj, s, f) in self.state.items():
            n, total = self.done[k], self.totals[k]
            bar = "#" * int(10 * n / max(total, 1))
            parts.append(f"{k} [{bar:10s}] {n}/{total} t{t} {s} f{f}")
        print("\r" + " | ".join(parts)[:200], end="", file=sys.stderr, flush=True)


# ------------------------------------------------------------------ the command
def _prepare_out(options: ExperimentOptions) -> None:
    out = options.out
    if out.exists() and not out.is_dir():
        raise OutputExistsError(f"{out} exists and is not a folder")
    if out.exists() and any(out.iterdir()):
        if options.overwrite:
            if not (out / SEQUENCE_NAME).exists() and not (out / RECORDS_NAME).exists():
                raise OutputExistsError(
                    f"{out} is not an output folder of lifelong-manip run (no {SEQUENCE_NAME}): "
                    "refusing to delete it"
                )
            shutil.rmtree(out)
        elif not options.resume:
            raise OutputExistsError(
                f"the output folder {out} exists: pass --resume to go on with it or "
                "--overwrite to replace it"
            )
    out.mkdir(parents=True, exist_ok=True)


def _prepare_memory(options: ExperimentOptions) -> None:
    """Check the memory opens (schema, descriptor); ``fresh`` empties it first."""
    root = options.memory
    if options.fresh and root.exists() and "proposed" in options.systems:
        mem = LifelongPipeline.open_memory(root)  # refuses a folder that is not a memory
        mem.close()
        shutil.rmtree(root)
    if "proposed" in options.systems:
        mem = LifelongPipeline.open_memory(root)
        problems = [p for p in mem.verify() if p.severity == "error"]
        mem.close()
        if problems:
            raise ValueError(
                f"the object memory {root} is damaged ({len(problems)} errors, the first: "
                f"{problems[0]}): run `lifelong-manip memory verify {root}` (or pass --fresh)"
            )


def _prebuild_roadmaps() -> None:
    """Build (or load) the arms' roadmaps once, before the jobs use the cache."""
    from ..planning import MotionPlanner
    from ..robot import RobotModel
    from ..robot.camera import default_camera
    from ..robot.cell import StaticCell
    from ..robot.layout import SceneLayout

    layout = SceneLayout()
    model = RobotModel()
    motion = MotionPlanner(model, StaticCell.from_layout(layout), default_camera(layout))
    for arm in model.arm_names:
        motion.roadmap(arm)


def run_experiment(
    options: ExperimentOptions, on_job_done: Callable[[str], None] | None = None
) -> dict:
    """Run the systems on one task sequence and write the output folder.

    Returns
    -------
    dict
        The content of ``results.json``.

    Raises
    ------
    OutputExistsError
        If ``out`` exists without ``resume`` or ``overwrite``.
    ValueError
        For an objects folder with no usable mesh, a memory of another schema
        or descriptor or a damaged one, or a resumed folder of other options.
    KeyboardInterrupt
        Re-raised after the jobs are stopped; the finished tasks stay in
        ``tasks.jsonl`` and the memory as it was after the last stored task.
    """
    global _interrupted
    _interrupted = False
    t0 = time.perf_counter()
    assets = load_objects(options.objects)  # fails before anything is written
    tasks = sequence_tasks(
        options.protocol, options.seed, assets, options.objects is None, options.order
    )
    if options.max_tasks is not None:
        tasks = tasks[: options.max_tasks]
    _prepare_out(options)
    seq_path = options.out / SEQUENCE_NAME
    seq = {"tasks": [t.to_dict() for t in tasks], "options": options.to_dict()}
    if seq_path.exists():
        old = json.loads(seq_path.read_text())
        if old["tasks"] != seq["tasks"] or old["options"]["systems"] != seq["options"]["systems"]:
            raise ValueError(
                f"{options.out} holds a run of another sequence or systems: --resume needs "
                "the same --protocol, --seed, --objects and systems"
            )
    else:
        seq_path.write_text(json.dumps(seq, indent=1))
    _prepare_memory(options)
    _prebuild_roadmaps()

    n_proc = options.jobs or os.cpu_count() or 1
    jobs = _jobs(seq["tasks"], options, n_proc)
    n_proc = min(n_proc, len(jobs))
    bar = _Progress(jobs, options.progress)
    try:
        if n_proc == 1:
            for job in jobs:
                _run_job(job, _Direct(bar))
        else:
            ctx = mp.get_context("spawn")
            with ctx.Manager() as manager:
                queue = manager.Queue()
                with ctx.Pool(n_proc) as pool:
                    pending = pool.map_async(_job_entry, [(j, queue) for j in jobs], chunksize=1)
                    while not pending.ready():
                        _drain(queue, bar)
                        pending.wait(0.2)
                    _drain(queue, bar)
                    pending.get()
    except KeyboardInterrupt:
        n = len(read_records(options.out / RECORDS_NAME))
        print(
            f"\ninterrupted: the {n} finished tasks are in {options.out / RECORDS_NAME}; "
            "the memory holds what was stored before; run again with --resume to go on",
            file=sys.stderr,
        )
        raise
    if options.progress and sys.stderr.isatty():
        print(file=sys.stderr)
    records = read_records(options.out / RECORDS_NAME)
    results = summarize(records, options.systems)
    if "proposed" in options.systems:
        results["proposed"]["chamfer_mm"], models = _chamfer(options.memory, assets)
        results["proposed"]["memory_problems"] = _verify(options.memory)
    else:
        models = {}
    results.update(
        wall_s=time.perf_counter() - t0,
        resumed=bool(options.resume),
        cpu=machine(),
        seed=options.seed,
        protocol=options.protocol,
        workers=options.workers,
        tasks_in_sequence=len(tasks),
    )
    (options.out / RESULTS_NAME).write_text(json.dumps(results, indent=1))
    try:
        from .report import write_report
    except ImportError:  # pragma: no cover - the report module ships with the package
        write_report = None
    if write_report is not None:
        write_report(options.out, results, records, models)
    return results


class _Direct:
    def __init__(self, bar: _Progress) -> None:
        self.bar = bar

    def put(self, item) -> None:
        self.bar.update(*item)


def _drain(queue, bar: _Progress) -> None:
    while True:
        try:
            item = queue.get_nowait()
        except Exception:  # queue.Empty through the manager's proxy
            return
        bar.update(*item)


def _verify(root: Path) -> int:
    mem = LifelongPipeline.open_memory(root)
    try:
        return len(mem.verify())
    finally:
        mem.close()


# ---------------------------------------------------------------------- figures
def summarize(records: Sequence[dict], systems: Sequence[str] = SYSTEMS) -> dict:
    """Counts per system and the proposed system's recognition figures.

    Each system's entry: ``tasks``, ``success``, ``handoff``, ``active_perception``
    (counts), ``settled_against_wall`` (successful tasks whose released object
    came to rest touching a bin wall, with no tool on it: see
    :mod:`lifelong_manip.sim.judge`). The proposed system's also:
    ``uncertainty_ratio_mean`` and ``_min``
    (over the tasks that registered a stored model; None if none did),
    ``recognition`` (``tp``, ``fn``, ``fp``, ``tn``), ``rejected``
    (``total``, ``false_recognitions``), ``fp_executed`` (false recognitions
    whose wrong model was registered and executed), ``cross_worker_recognitions``.
    """
    out: dict = {}
    for system in systems:
        rows = [r for r in records if r["system"] == system]
        entry = {
            "tasks": len(rows),
            "success": sum(bool(r["success"]) for r in rows),
            "handoff": sum(bool(r["handoff"]) for r in rows),
            "active_perception": sum(bool(r["active_perception"]) for r in rows),
            "settled_against_wall": sum(
                bool(r["success"])
                and any(c.get("settling") for c in (r.get("judge") or {}).get("contacts", []))
                for r in rows
            ),
        }
        if system == "proposed":
            ratios = [
                r["uncertainty_ratio"] for r in rows if r.get("uncertainty_ratio") is not None
            ]
            outcomes = Counter(r.get("recognition") for r in rows)
            entry.update(
                uncertainty_ratio_mean=float(np.mean(ratios)) if ratios else None,
                uncertainty_ratio_min=float(np.min(ratios)) if ratios else None,
                recognition={k: outcomes.get(k, 0) for k in ("tp", "fn", "fp", "tn")},
                rejected={
                    "total": sum(r.get("registered") is False for r in rows),
                    "false_recognitions": sum(
                        r.get("registered") is False and r.get("recognition") == "fp" for r in rows
                    ),
                },
                fp_executed=sum(
                    r.get("recognition") == "fp" and bool(r.get("reused")) and bool(r["actions"])
                    for r in rows
                ),
                cross_worker_recognitions=sum(bool(r.get("cross_worker")) for r in rows),
            )
        out[system] = entry
    return out


def _chamfer(memory_root: Path, assets: Mapping[str, ObjectAsset]) -> tuple[dict, dict]:
    """Per object: Chamfer (mm) of its most complete remembered model against the true mesh.

    The model is placed in the mesh's frame by each of the poses the evaluation
    recorded (truth and estimate at the end of the last 10 tasks that updated
    it) and refined by ICP of its surface points onto the mesh; the alignment
    ICP fits best (the smallest mean distance of the model's points to the
    mesh's) is taken. Alignment only: the figure is about shape, and a task
    that ended with the object's pose estimate off (released outside the bin,
    say) would otherwise misplace a good model.
    """
    import trimesh

    labels = _labels(memory_root)
    mem = LifelongPipeline.open_memory(memory_root)
    figures, models = {}, {}
    try:
        by_object: dict[str, list[str]] = {}
        for object_id, label in labels.items():
            if object_id in mem and label["poses"]:
                by_object.setdefault(label["object"], []).append(object_id)
        for name, ids in sorted(by_object.items()):
            if name not in assets:
                continue
            best = max(ids, key=lambda i: mem.info(i)["task_count"])
            points, _, _ = mem.load_model(best).surface_points()
            if len(points) < 10:
                continue
            rng = np.random.default_rng(0)
            if len(points) > 20000:
                points = points[rng.choice(len(points), 20000, replace=False)]
            mesh = assets[name].mesh
            gt, _ = trimesh.sample.sample_surface(mesh, 20000, seed=0)
            # Aligned on a 4,000-point sample of the model (as good an alignment,
            # a quarter of the time), applied to all of it.
            sample = points[rng.choice(len(points), min(len(points), 4000), replace=False)]
            fits = []
            for T in labels[best]["poses"][-10:]:
                T = np.asarray(T)
                M, _, cost = trimesh.registration.icp(
                    sample @ T[:3, :3].T + T[:3, 3], gt, max_iterations=30, threshold=1e-6
                )
                fits.append((float(cost), M @ T))
            M = min(fits, key=lambda f: f[0])[1]
            rec = points @ M[:3, :3].T + M[:3, 3]
            one = 1000 * chamfer_one_sided(gt, rec)
            sym = 1000 * chamfer_symmetric(gt, rec)
            figures[name] = {"one_sided": float(one), "symmetric": float(sym), "memory_id": best}
            models[name] = {"rec": rec, "gt": gt, "one_sided": float(one), "symmetric": float(sym)}
    finally:
        mem.close()
    return figures, models
