"""PRM* roadmaps of one arm, built once against the static cell and cached on disk.

Nodes are joint configurations that are collision-free against the static cell
with the other arm at home, and whose tool point projects into the camera's
image (with a margin, in front of the camera), so that a held object stays in
view along the roadmap. Besides random samples the roadmap holds the arm's home
pose and inverse-kinematics solutions for top-down tool poses over the pick
area, the handoff zone and the bin, so that the usual queries connect well.

Edges follow the k-nearest PRM* rule (Karaman and Frazzoli 2011): each node is
joined to its ``k(n) = ceil(k_prm * log n)`` nearest neighbours with
``k_prm = e (1 + 1/d)`` and ``d = 7`` joints, and every edge is checked
against the static cell. Queries with a held object or obstacles check edges
again, lazily (:mod:`lifelong_manip.planning.lazy_astar`).
"""

from __future__ import annotations

import io
import json
import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..cache import cache_dir as default_cache_dir
from ..cache import content_hash
from ..fileio import atomic_write_bytes
from ..geometry.camera import CameraModel
from ..geometry.se3 import rotation_about_axis
from ..robot.model import RobotModel
from .collision import CollisionModel

__all__ = ["ROADMAP_VERSION", "Roadmap", "RoadmapConfig", "load_or_build", "roadmap_key"]

logger = logging.getLogger(__name__)

#: Version of the roadmap file layout and of the build procedure.
ROADMAP_VERSION = 1


@dataclass(frozen=True)
class RoadmapConfig:
    """How a roadmap is built.

    Attributes
    ----------
    n_nodes : int
        Random (in-view, collision-free) nodes, besides the task nodes.
    seed : int
        Seed of the sampling.
    view_margin : float
        The tool point must project at least this many pixels inside the image.
    min_depth : float
        ... and lie at least this far (m) in front of the camera.
    k_prm : float or None
        PRM* constant: ``k(n) = ceil(k_prm * log(n))`` neighbours; None is the
        rule's ``e (1 + 1/d)``.
    resolution : float
        Joint-space step (rad) of the edge checks.
    task_nodes : bool
        Add IK solutions over the pick area, the handoff zone and the bin.
    max_edge : float
        Longest edge (rad, joint-space Euclidean); longer neighbours are skipped.
    ik_seeds : int
        Random nodes (nearest in tool position) that seed the IK of a task node
        after the home pose.
    """

    n_nodes: int = 1500
    seed: int = 0
    view_margin: float = 20.0
    min_depth: float = 0.15
    k_prm: float | None = None
    resolution: float = 0.02
    task_nodes: bool = True
    max_edge: float = 3.0
    ik_seeds: int = 6

    def __post_init__(self) -> None:
        if self.n_nodes < 2:
            raise ValueError(f"n_nodes must be at least 2, got {self.n_nodes}")
        if self.resolution <= 0:
            raise ValueError(f"resolution must be positive, got {self.resolution}")
        if self.k_prm is not None and self.k_prm <= 0:
            raise ValueError(f"k_prm must be positive, got {self.k_prm}")

    def neighbours(self, n: int, dim: int = 7) -> int:
        """PRM*'s number of neighbours for ``n`` nodes in ``dim`` dimensions."""
        k_prm = self.k_prm if self.k_prm is not None else np.e * (1 + 1 / dim)
        return max(1, int(np.ceil(k_prm * np.log(max(n, 2)))))


def _top_down(xyz, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_about_axis(np.array([0.0, 0.0, 1.0]), yaw) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = xyz
    return T


def task_poses(model: RobotModel, arm: str) -> list[np.ndarray]:
    """Tool poses ``T_world_tool (4, 4)`` where the usual queries start or end.

    Top-down poses over a grid of the pick area (two heights, two yaws), over
    the handoff zone, and over the bin (two heights, two yaws).
    """
    del model, arm  # the same poses for both arms; IK decides which are reachable
    from ..robot.layout import SceneLayout

    L = SceneLayout()
    poses = []
    for x, y in L.pick_area.grid(3):
        for z in (0.12, 0.25):
            for yaw in (0.0, np.pi / 2):
                poses.append(_top_down((x, y, z), yaw))
    hx, hy, hz = L.handoff_center
    for yaw in (0.0, np.pi / 2):
        poses.append(_top_down((hx, hy, hz), yaw))
    bx, by = L.bin_center_xy
    for z in (0.25, 0.35):
        for yaw in (0.0, np.pi / 2):
            poses.append(_top_down((bx, by, z), yaw))
    return poses


class Roadmap:
    """A PRM* roadmap of one arm.

    Attributes
    ----------
    arm : str
    nodes : (n, 7) float64
        Joint configurations (rad).
    indptr : (n + 1,) int64
    indices : (e2,) int64
        Neighbours in CSR form: the neighbours of node ``i`` are
        ``indices[indptr[i]:indptr[i + 1]]`` (each edge appears in both lists).
    key : str
        Cache key it was built for ('' if unknown).
    build_s : float
        Build time (s).
    meta : dict
        How it was built (config, counts).
    """

    def __init__(
        self,
        arm: str,
        nodes: np.ndarray,
        indptr: np.ndarray,
        indices: np.ndarray,
        key: str = "",
        build_s: float = 0.0,
        meta: dict | None = None,
    ) -> None:
        nodes = np.ascontiguousarray(nodes, dtype=np.float64)
        if nodes.ndim != 2 or nodes.shape[1] != 7:
            raise ValueError(f"nodes must have shape (n, 7), got {nodes.shape}")
        indptr = np.asarray(indptr, dtype=np.int64)
        if indptr.shape != (len(nodes) + 1,):
            raise ValueError(f"indptr must have shape ({len(nodes) + 1},), got {indptr.shape}")
        self.arm = arm
        self.nodes = nodes
        self.indptr = indptr
        self.indices = np.asarray(indices, dtype=np.int64)
        self.key = key
        self.build_s = float(build_s)
        self.meta = meta or {}
        self._adj: list[np.ndarray] | None = None
        self._tree: cKDTree | None = None

    def __len__(self) -> int:
        return len(self.nodes)

    @property
    def n_edges(self) -> int:
        """Number of undirected edges."""
        return len(self.indices) // 2

    @property
    def adjacency(self) -> list[np.ndarray]:
        """Neighbour lists, ``adjacency[i] (k_i,) int64``."""
        if self._adj is None:
            self._adj = np.split(self.indices, self.indptr[1:-1])
        return self._adj

    def edge_pairs(self) -> np.ndarray:
        """The undirected edges ``(e, 2)`` with ``i < j``."""
        rows = np.repeat(np.arange(len(self.nodes)), np.diff(self.indptr))
        sel = rows < self.indices
        return np.column_stack([rows[sel], self.indices[sel]])

    def nearest(self, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Distances and indices of the ``k`` nodes nearest to ``q (7,)``, nearest first."""
        if self._tree is None:
            self._tree = cKDTree(self.nodes)
        k = min(k, len(self.nodes))
        d, i = self._tree.query(np.asarray(q, dtype=np.float64), k=k)
        return np.atleast_1d(d), np.atleast_1d(i).astype(np.int64)

    # ----------------------------------------------------------------- build
    @classmethod
    def build(
        cls,
        model: RobotModel,
        collision: CollisionModel,
        camera: CameraModel,
        arm: str,
        config: RoadmapConfig | None = None,
        key: str = "",
    ) -> Roadmap:
        """Sample, check and connect a roadmap of ``arm``.

        Parameters
        ----------
        model : RobotModel
        collision : CollisionModel
            Checks nodes and edges against the static cell, other arm at home.
        camera : CameraModel
            The tool point must stay in its view at every node.
        arm : str
        config : RoadmapConfig, optional
        key : str
            Recorded in the roadmap (the cache key).

        Returns
        -------
        Roadmap
        """
        if arm not in model.specs:
            raise ValueError(f"unknown arm {arm!r}; expected one of {sorted(model.specs)}")
        config = config or RoadmapConfig()
        t0 = time.perf_counter()
        rng = np.random.default_rng(config.seed)
        lo, hi = model.joint_limits(arm)
        chain = model.chains[arm]
        tool = chain.link_index[model.specs[arm].tool.link]

        def in_view(qs: np.ndarray) -> np.ndarray:
            pts = np.array([chain.fk(q)[tool, :3, 3] for q in qs]).reshape(-1, 3)
            cam = camera.world_to_cam(pts)
            uv, _ = camera.project(cam)
            return camera.in_image(uv, margin=config.view_margin) & (cam[:, 2] > config.min_depth)

        samples: list[np.ndarray] = []
        n_have, n_drawn = 0, 0
        batch = 2048
        while n_have < config.n_nodes:
            qs = rng.uniform(lo, hi, size=(batch, 7))
            n_drawn += batch
            qs = qs[collision.states_free(arm, qs)]
            qs = qs[in_view(qs)] if len(qs) else qs
            samples.append(qs)
            n_have += len(qs)
            if n_drawn > 2000 * config.n_nodes:
                raise RuntimeError(f"could not sample {config.n_nodes} free in-view states")
        rand = np.concatenate(samples)[: config.n_nodes]
        home = np.asarray(model.specs[arm].home, dtype=np.float64)
        fixed = [home]
        if config.task_nodes:
            # IK from home and from the random nodes whose tool point is nearest the
            # target; the first collision-free solution is kept.
            xyz = np.array([chain.fk(q)[tool, :3, 3] for q in rand])
            link = model.specs[arm].tool.link
            for T in task_poses(model, arm):
                near = np.argsort(np.linalg.norm(xyz - T[:3, 3], axis=1))[: config.ik_seeds]
                for seed in [home, *rand[near]]:
                    q = chain.inverse_kinematics(link, T, [seed])
                    if q is not None and collision.states_free(arm, q[None])[0]:
                        fixed.append(q)
                        break
        fixed_arr = np.array(fixed)
        ok = collision.states_free(arm, fixed_arr)
        nodes = np.concatenate([fixed_arr[ok], rand])
        n = len(nodes)
        k = config.neighbours(n)
        tree = cKDTree(nodes)
        dist, idx = tree.query(nodes, k=min(k + 1, n))
        rows = np.repeat(np.arange(n), idx.shape[1])
        cols = idx.ravel()
        dd = dist.ravel()
        sel = (rows != cols) & (dd <= config.max_edge)
        pairs = np.unique(np.sort(np.column_stack([rows[sel], cols[sel]]), axis=1), axis=0)
        t_edges = time.perf_counter()
        free = collision.edges_free(arm, nodes, pairs, config.resolution)
        pairs = pairs[free]
        both = np.concatenate([pairs, pairs[:, ::-1]])
        order = np.lexsort((both[:, 1], both[:, 0]))
        both = both[order]
        indptr = np.searchsorted(both[:, 0], np.arange(n + 1)).astype(np.int64)
        build_s = time.perf_counter() - t0
        meta = {
            "config": asdict(config),
            "k": int(k),
            "n_task_nodes": int(ok[1:].sum()),
            "n_task_poses": len(task_poses(model, arm)) if config.task_nodes else 0,
            "n_drawn": int(n_drawn),
            "edges_tried": int(len(free)),
            "edges_kept": int(free.sum()),
            "edge_check_s": float(time.perf_counter() - t_edges),
            "margin": collision.margin,
        }
        logger.info(
            "roadmap of arm %s: %d nodes (%d task), %d of %d edges free, k = %d, %.1f s",
            arm,
            n,
            meta["n_task_nodes"],
            meta["edges_kept"],
            meta["edges_tried"],
            k,
            build_s,
        )
        return cls(arm, nodes, indptr, both[:, 1].copy(), key, build_s, meta)

    # ------------------------------------------------------------- storage
    def save(self, path: Path) -> None:
        """Write the roadmap to ``path`` (``.npz``) atomically."""
        buf = io.BytesIO()
        header = {
            "version": ROADMAP_VERSION,
            "arm": self.arm,
            "key": self.key,
            "build_s": self.build_s,
            "meta": self.meta,
        }
        np.savez(
            buf,
            header=np.array(json.dumps(header)),
            nodes=self.nodes,
            indptr=self.indptr,
            indices=self.indices,
        )
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: Path) -> Roadmap:
        """Read a roadmap written by :meth:`save`; ValueError if its version differs."""
        with np.load(Path(path), allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            if header.get("version") != ROADMAP_VERSION:
                raise ValueError(
                    f"{path}: roadmap version {header.get('version')}, expected {ROADMAP_VERSION}"
                )
            return cls(
                header["arm"],
                data["nodes"],
                data["indptr"],
                data["indices"],
                header.get("key", ""),
                header.get("build_s", 0.0),
                header.get("meta", {}),
            )


def roadmap_key(
    model: RobotModel,
    collision: CollisionModel,
    camera: CameraModel,
    arm: str,
    config: RoadmapConfig,
) -> str:
    """Cache key of a roadmap: robot (URDFs, bases, homes), cell boxes, margin, camera, config."""
    parts: list = [ROADMAP_VERSION, arm, repr(asdict(config)), collision.margin]
    for name in sorted(model.specs):
        spec = model.specs[name]
        parts += [name, Path(spec.urdf).read_text(), spec.T_world_base, np.asarray(spec.home)]
    parts += [collision.box_R, collision.box_t, collision.box_h, "|".join(collision.box_names)]
    parts += [np.asarray(camera.K, dtype=np.float64), camera.T_world_cam, repr(camera.shape)]
    for name in sorted(collision.spheres):
        s = collision.spheres[name]
        parts += [s.centres, s.radii, s.link]
    return content_hash(*parts, length=20)


def load_or_build(
    model: RobotModel,
    collision: CollisionModel,
    camera: CameraModel,
    arm: str,
    config: RoadmapConfig | None = None,
    cache_dir: Path | None = None,
) -> Roadmap:
    """The roadmap of ``arm`` from the cache, or built and cached.

    Parameters
    ----------
    cache_dir : Path, optional
        Folder of the cached roadmaps (default ``<lifelong_manip cache>/roadmaps``).

    Returns
    -------
    Roadmap
    """
    config = config or RoadmapConfig()
    key = roadmap_key(model, collision, camera, arm, config)
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir() / "roadmaps"
    path = folder / f"roadmap-{arm}-{key}.npz"
    if path.exists():
        try:
            roadmap = Roadmap.load(path)
            if roadmap.key == key:
                logger.debug("roadmap of arm %s loaded from %s", arm, path)
                return roadmap
        except (ValueError, OSError, KeyError) as exc:
            logger.warning("rebuilding the roadmap: %s unreadable (%s)", path, exc)
    roadmap = Roadmap.build(model, collision, camera, arm, config, key=key)
    roadmap.save(path)
    return roadmap
