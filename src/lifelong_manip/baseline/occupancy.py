"""The baseline's object estimate: a three-state occupancy grid (Mitash et al. 2020).

An :class:`OccupancyGrid` is a dense grid of cubic cells in the **object frame**
(the axes of the object's initial minimum oriented box, origin at its centre,
exactly as :meth:`lifelong_manip.tsdf.TSDFVolume.from_first_view` defines it).
Cell ``(i, j, k)`` has its centre at ``origin + cell_size * (i, j, k)``. Each
cell is

- **occupied** (``OCCUPIED = 1``): observed object points fell into it more often
  than views saw through it;
- **free** (``FREE = -1``): views saw through it (the whole cell lies in front of
  every depth its footprint covers) at least as often as points fell into it
  without a tie; or it lies under the table;
- **unseen** (``UNSEEN = 0``): neither.

The counts behind the states are kept (``hits``, ``misses``, uint16): a cell is
occupied when ``hits > 0`` and ``hits >= misses`` (a log-odds update with equal
hit and miss weights, ties resolved towards occupied, the conservative side),
free when ``misses > hits``. The conservative volume U is occupied plus unseen;
it shrinks with every view that carves, and grows only where new object points
appear (``tests/baseline``). The surface S is the occupied cells: each is
represented by the mean of the points that fell into it (sub-cell accuracy,
which makes the baseline stronger than cell centres would), with a normal from a
PCA of its neighbouring occupied cells, oriented towards the cameras that saw it.

Cell size
---------
The default is **5 mm**. Mitash et al. 2020 reason about a voxelised object
estimate for grasp and placement planning on a CPU at interactive rates; the
choice a careful engineer makes for that system is a cell of the order of the
sensor's depth noise and the planner's tolerance, not the TSDF's 1 mm:

- an occupancy cell is a hard binary decision per cell, with no sub-cell distance
  to average noise out; at a range of 0.3 to 0.8 m the depth noise of a
  structured-light or ToF camera (L515-like) is a few millimetres, so cells much
  smaller than 5 mm would scatter each surface over several cells and leave holes,
  while 5 mm keeps one surface in one or two cells;
- the planner consumes U's boundary at a 5 mm spacing
  (:class:`lifelong_manip.planning.estimate.ObjectEstimate`), so a finer grid
  would not change a placement or collision decision;
- a 30 cm box then holds about 60^3 cells (a few MiB with the counts), so that a
  whole frame's update runs in milliseconds on one CPU core; the benchmark
  (``benchmarks/bench_baseline.py``) reports the time and memory next to the TSDF.

``OccupancyConfig.cell_size`` changes it.

Integration (:meth:`OccupancyGrid.integrate`) is a numba kernel, parallel over
cell slices, for the carving, and vectorised numpy (``np.bincount``) for the hits.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame
from ..geometry.grid_boxes import grid_cells_in_boxes
from ..geometry.obb import OrientedBox
from ..geometry.plane import Plane
from ..geometry.se3 import invert_transform
from ..planning.estimate import ObjectEstimate, grid_subsample, placement_box
from ..tsdf.volume import occluded_region_endpoints

__all__ = ["FREE", "OCCUPIED", "UNSEEN", "OccupancyConfig", "OccupancyGrid"]

logger = logging.getLogger(__name__)

#: Cell states of :attr:`OccupancyGrid.state`.
FREE, UNSEEN, OCCUPIED = -1, 0, 1

#: ``misses`` of the cells under the table: never outvoted.
_BELOW_TABLE = np.uint16(60000)
_CAP = 60000
#: Levels of the footprint-minimum table: footprints up to 64 pixels wide in O(1).
_TABLE_LEVELS = 7


@dataclass(frozen=True)
class OccupancyConfig:
    """Parameters of the baseline's occupancy grid.

    Attributes
    ----------
    cell_size : float
        Edge of a cell, metres (see the module docstring for the choice).
    margin : float
        Extra space (m) around the initial oriented box on every side (as the TSDF's).
    carve_margin : float
        A cell is carved only if its farthest corner lies this far (m) in front of
        every depth of its footprint (all valid): the depth noise the carving
        tolerates, beyond the minimum over the footprint, which is itself biased
        towards the camera by the noise.
    normal_neighbours : int
        Occupied cells in the PCA of a surface normal (the cell itself included).
    normal_radius_cells : float
        Neighbours farther than this many cells are left out of the PCA.
    memory_limit_bytes : int
        Largest grid allowed; a bigger request raises ``ValueError``.
    mean_frames : int
        A cell's surface point is the mean over its first this many hit frames
        (later hits still count for its state). The default keeps every frame;
        a small value anchors the model to its early frames (an experiment
        against in-hand drift).
    """

    cell_size: float = 0.005
    margin: float = 0.01
    carve_margin: float = 0.002
    normal_neighbours: int = 10
    normal_radius_cells: float = 2.5
    memory_limit_bytes: int = 1 << 28
    mean_frames: int = 60000

    def __post_init__(self) -> None:
        if not (np.isfinite(self.cell_size) and self.cell_size > 0):
            raise ValueError(f"cell_size must be a positive number of metres, got {self.cell_size}")
        if self.margin < 0 or self.carve_margin < 0:
            raise ValueError(
                f"margin and carve_margin must be >= 0, got {self.margin} and {self.carve_margin}"
            )
        if self.mean_frames < 1:
            raise ValueError(f"mean_frames must be >= 1, got {self.mean_frames}")
        if self.normal_neighbours < 3:
            raise ValueError(f"normal_neighbours must be >= 3, got {self.normal_neighbours}")


# bytes per cell: hits, misses (uint16), state (int8), point sum (3 float32),
# view-direction sum (3 float32)
_BYTES_PER_CELL = 2 + 2 + 1 + 12 + 12 + 2


@nb.njit(parallel=True, cache=True, nogil=True)
def _carve_kernel(
    misses, hit_now, origin, cell, T_cam_obj, fx, fy, cx, cy, depth, mins, is_obj, support, margin
):
    """Count a miss for every cell the frame sees through (numba, parallel over x slices).

    A cell is seen through when its bounding sphere (radius half the cell's
    diagonal) projects entirely inside the image onto valid pixels only, and its
    farthest corner along the optical axis lies ``margin`` in front of the smallest
    depth of that footprint. Cells hit in this frame (``hit_now``) and cells under
    the table are left alone.

    ``support = (nx, ny, nz, d)`` is the plane the object rested on, in the object
    frame (all zero: none); the object lies wholly above it. A pixel that is not
    the object's (``is_obj`` False) and sees that plane within ``margin``, with the
    camera above the plane, passes whatever its depth: the part of its ray above
    the plane lies in front of what it sees (free), the part below is not the
    object. Without this, the cells next to the table (whose footprints reach the
    table just behind them) would never be carved.

    ``mins (L, H, W)`` is the sparse table of :func:`_min_table`: a footprint of
    side up to ``2^(L-1)`` is tested in constant time, and pixel by pixel only
    when that test fails and the support plane may excuse some of its pixels.
    Returns the number of cells carved.
    """
    nx, ny, nz = misses.shape
    height, width = depth.shape
    half = 0.5 * cell
    radius = math.sqrt(3.0) * half
    R = T_cam_obj[:3, :3]
    t = T_cam_obj[:3, 3]
    carved = np.zeros(nx, dtype=np.int64)
    # The support plane in the camera frame: n_c . p + d_c = 0.
    n_c0 = R[0, 0] * support[0] + R[0, 1] * support[1] + R[0, 2] * support[2]
    n_c1 = R[1, 0] * support[0] + R[1, 1] * support[1] + R[1, 2] * support[2]
    n_c2 = R[2, 0] * support[0] + R[2, 1] * support[1] + R[2, 2] * support[2]
    d_c = support[3] - (n_c0 * t[0] + n_c1 * t[1] + n_c2 * t[2])
    # Only with the camera above the plane (d_c is the camera's height over it).
    use_support = abs(support[0]) + abs(support[1]) + abs(support[2]) > 0 and d_c > 0
    ifx = 1.0 / fx
    ify = 1.0 / fy
    for i in nb.prange(nx):
        px = origin[0] + cell * i
        for j in range(ny):
            py = origin[1] + cell * j
            for k in range(nz):
                if hit_now[i, j, k] or misses[i, j, k] >= 60000:
                    continue
                pz = origin[2] + cell * k
                x = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + t[0]
                y = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + t[1]
                z = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + t[2]
                if z <= radius + 1e-3:
                    continue
                u = fx * x / z + cx
                v = fy * y / z + cy
                r = fx * radius / (z - radius) + 1.0
                u0 = int(math.floor(u - r))
                u1 = int(math.ceil(u + r))
                v0 = int(math.floor(v - r))
                v1 = int(math.ceil(v + r))
                if u0 < 0 or v0 < 0 or u1 >= width or v1 >= height:
                    continue
                # The cell's farthest corner along the optical axis, plus the noise margin.
                need = z + half * (abs(R[2, 0]) + abs(R[2, 1]) + abs(R[2, 2])) + margin
                side = u1 - u0 + 1
                if v1 - v0 + 1 > side:
                    side = v1 - v0 + 1
                level = 0
                while (2 << level) <= side:
                    level += 1
                if level < mins.shape[0]:
                    p = 1 << level
                    ua = u1 - p + 1
                    va = v1 - p + 1
                    m = min(
                        min(mins[level, v0, u0], mins[level, v0, ua]),
                        min(mins[level, va, u0], mins[level, va, ua]),
                    )
                    if m > need:
                        if misses[i, j, k] < 60000:
                            misses[i, j, k] += 1
                        carved[i] += 1
                        continue
                    if not use_support:
                        continue
                ok = True
                for vv in range(v0, v1 + 1):
                    for uu in range(u0, u1 + 1):
                        d = depth[vv, uu]
                        if d > need:
                            continue
                        if use_support and d > 0 and not is_obj[vv, uu]:
                            xs = (uu - cx) * ifx * d
                            ys = (vv - cy) * ify * d
                            if abs(n_c0 * xs + n_c1 * ys + n_c2 * d + d_c) < margin:
                                continue
                        ok = False
                        break
                    if not ok:
                        break
                if ok:
                    if misses[i, j, k] < 60000:
                        misses[i, j, k] += 1
                    carved[i] += 1
    return carved.sum()


def _min_table(depth: np.ndarray, levels: int) -> np.ndarray:
    """Sparse table of square minima, ``(levels, H, W) float32``.

    ``table[k, v, u]`` is the minimum of ``depth`` over the ``2^k x 2^k`` square
    whose top-left pixel is ``(v, u)`` (clipped at the image's edges), so that the
    minimum over any square of side ``s`` is that of four entries of level
    ``floor(log2 s)``. Vectorised numpy.
    """
    height, width = depth.shape
    table = np.empty((levels, height, width), dtype=np.float32)
    table[0] = depth
    for k in range(1, levels):
        h = 1 << (k - 1)
        prev = table[k - 1]
        cur = prev.copy()
        if h < width:
            np.minimum(cur[:, :-h], prev[:, h:], out=cur[:, :-h])
        if h < height:
            np.minimum(cur[:-h, :], cur[h:, :], out=cur[:-h, :])
        table[k] = cur
    return table


class OccupancyGrid:
    """Occupied / free / unseen cells of one object in its object frame.

    Parameters
    ----------
    origin : (3,) float
        Object-frame centre of cell ``(0, 0, 0)``, metres.
    shape : tuple of 3 int
        Number of cells ``(nx, ny, nz)``.
    config : OccupancyConfig, optional
    T_world_obj : (4, 4) float, optional
        The object frame's pose at construction (the first view's).

    Attributes
    ----------
    hits, misses : (nx, ny, nz) uint16
        Frames whose object points fell into a cell; frames that saw through it.
    mean_count : (nx, ny, nz) uint16
        Frames averaged into ``point_sum`` and ``view_sum`` (see ``mean_frames``).
    point_sum : (nx, ny, nz, 3) float32
        Sum of the object-frame points that fell into each cell.
    view_sum : (nx, ny, nz, 3) float32
        Sum of the unit directions (object frame) from those points to the camera.
    """

    def __init__(
        self,
        origin: np.ndarray,
        shape: tuple[int, int, int],
        config: OccupancyConfig | None = None,
        T_world_obj: np.ndarray | None = None,
    ) -> None:
        self.config = config or OccupancyConfig()
        origin = np.asarray(origin, dtype=np.float64)
        if origin.shape != (3,) or not np.all(np.isfinite(origin)):
            raise ValueError(f"origin must be a finite (3,) vector, got shape {origin.shape}")
        shape_arr = np.asarray(shape)
        if shape_arr.shape != (3,) or shape_arr.dtype.kind not in "iu" or np.any(shape_arr < 1):
            raise ValueError(f"shape must be three positive integers, got {shape!r}")
        shape = tuple(int(s) for s in shape_arr)
        need = int(np.prod(shape, dtype=np.int64)) * _BYTES_PER_CELL
        if need > self.config.memory_limit_bytes:
            raise ValueError(
                f"a {shape[0]} x {shape[1]} x {shape[2]} grid of "
                f"{self.config.cell_size * 1000:g} mm cells needs {need / 2**20:,.0f} MiB, more "
                f"than the limit of {self.config.memory_limit_bytes / 2**20:,.0f} MiB"
            )
        self.origin = origin
        T = np.eye(4) if T_world_obj is None else np.asarray(T_world_obj, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_obj must have shape (4, 4), got {T.shape}")
        self.T_world_obj = T
        self.hits = np.zeros(shape, dtype=np.uint16)
        self.misses = np.zeros(shape, dtype=np.uint16)
        self.point_sum = np.zeros((*shape, 3), dtype=np.float32)
        self.view_sum = np.zeros((*shape, 3), dtype=np.float32)
        self.state = np.zeros(shape, dtype=np.int8)
        self.mean_count = np.zeros(shape, dtype=np.uint16)
        #: The plane the object rested on, object frame ``(n_x, n_y, n_z, d)``; zeros: none.
        self.support = np.zeros(4)
        self._surface_cache: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------- properties
    @property
    def cell_size(self) -> float:
        """Cell edge in metres."""
        return self.config.cell_size

    @property
    def shape(self) -> tuple[int, int, int]:
        """Number of cells ``(nx, ny, nz)``."""
        return self.hits.shape

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return int(self.hits.size)

    @property
    def nbytes(self) -> int:
        """Memory held by the cell arrays, bytes."""
        return int(
            self.hits.nbytes
            + self.misses.nbytes
            + self.state.nbytes
            + self.point_sum.nbytes
            + self.view_sum.nbytes
            + self.mean_count.nbytes
        )

    @property
    def bounds(self) -> np.ndarray:
        """Object-frame box ``(2, 3)`` (min corner, max corner) covered by the cells."""
        half = 0.5 * self.cell_size
        lo = self.origin - half
        hi = self.origin + self.cell_size * (np.array(self.shape) - 1) + half
        return np.stack([lo, hi])

    def cell_centers(self, index: np.ndarray) -> np.ndarray:
        """Object-frame centres ``(n, 3)`` of cells given by integer indices ``(n, 3)``."""
        index = np.asarray(index)
        if index.ndim != 2 or index.shape[1] != 3:
            raise ValueError(f"index must have shape (n, 3), got {index.shape}")
        return self.origin + self.cell_size * index.astype(np.float64)

    def cell_index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices ``(n, 3) int64`` of object-frame points ``(n, 3)`` and which are inside.

        Returns ``(index, inside)`` with ``inside (n,) bool``; outside points get
        clipped indices.
        """
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must have shape (n, 3), got {points.shape}")
        f = np.floor((points - self.origin) / self.cell_size + 0.5).astype(np.int64)
        shape = np.array(self.shape)
        inside = np.all((f >= 0) & (f < shape), axis=1)
        return np.clip(f, 0, shape - 1), inside

    # ----------------------------------------------------------- construction
    @classmethod
    def from_bounds(
        cls,
        lo: np.ndarray,
        hi: np.ndarray,
        config: OccupancyConfig | None = None,
        T_world_obj: np.ndarray | None = None,
    ) -> OccupancyGrid:
        """A grid covering the box ``[lo, hi]`` (3,) of its own frame (metres)."""
        config = config or OccupancyConfig()
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,):
            raise ValueError(f"lo and hi must have shape (3,), got {lo.shape} and {hi.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            raise ValueError(f"need finite lo < hi, got lo={lo.tolist()}, hi={hi.tolist()}")
        shape = np.maximum(np.ceil((hi - lo) / config.cell_size).astype(np.int64), 1)
        origin = lo + 0.5 * config.cell_size
        return cls(origin, tuple(int(s) for s in shape), config, T_world_obj)

    @classmethod
    def from_first_view(
        cls,
        frame: RGBDFrame,
        mask: np.ndarray,
        table: Plane,
        config: OccupancyConfig | None = None,
    ) -> OccupancyGrid:
        """Initialise the grid from the object's first view, as the TSDF model is.

        The observed object points and their occluded region (the camera rays
        behind them down to the table,
        :func:`~lifelong_manip.tsdf.volume.occluded_region_endpoints`) are enclosed
        in their minimum oriented box; the object frame is that box's frame and
        the grid covers it plus ``config.margin``. Cells under the table are free;
        then the view is integrated.

        Parameters
        ----------
        frame : RGBDFrame
            Depth in metres, camera with ``T_world_cam``.
        mask : (H, W) bool
            The object's pixels (from segmentation).
        table : Plane
            The support plane, world frame, normal up.
        config : OccupancyConfig, optional

        Raises
        ------
        ValueError
            If the mask has the wrong shape or covers fewer than 10 valid pixels.
        """
        config = config or OccupancyConfig()
        mask = np.asarray(mask)
        if mask.shape != frame.depth.shape:
            raise ValueError(f"mask must have shape {frame.depth.shape}, got {mask.shape}")
        mask = mask.astype(bool)
        observed = frame.camera.depth_to_points(frame.depth, mask=mask, frame="world")
        if len(observed) < 10:
            raise ValueError(
                f"the object mask covers {len(observed)} pixels with valid depth "
                f"({int(mask.sum())} pixels in the mask); need at least 10"
            )
        shadow = occluded_region_endpoints(observed, frame.camera.position, table)
        box = OrientedBox.from_points(np.vstack([observed, shadow]))
        half = box.extents / 2 + config.margin
        grid = cls.from_bounds(-half, half, config, T_world_obj=box.T_world_box)
        grid.mark_below(table)
        T_cam_obj = frame.camera.T_cam_world @ grid.T_world_obj
        grid.integrate(frame.depth, frame.camera, T_cam_obj, mask=mask)
        return grid

    def mark_below(self, table: Plane) -> None:
        """Mark the cells whose centre lies under the support plane as free (for good).

        ``table`` is in the world frame; the grid's ``T_world_obj`` places it. The
        plane is kept, in the object frame, as :attr:`support`: the cells that
        straddle it are carved through the table pixels seen past them.
        """
        R, t = self.T_world_obj[:3, :3], self.T_world_obj[:3, 3]
        n_obj = R.T @ np.asarray(table.normal, dtype=np.float64)
        d_obj = float(table.d) + float(np.asarray(table.normal) @ t)
        axes = [self.origin[a] + self.cell_size * np.arange(self.shape[a]) for a in range(3)]
        height = (
            (n_obj[0] * axes[0])[:, None, None]
            + (n_obj[1] * axes[1])[None, :, None]
            + (n_obj[2] * axes[2])[None, None, :]
            + d_obj
        )
        below = height < -0.5 * self.cell_size
        self.misses[below] = _BELOW_TABLE
        self.support = np.array([*n_obj, d_obj], dtype=np.float64)
        self._update_state()

    def exclude_space(
        self,
        boxes: Sequence[tuple[np.ndarray, np.ndarray]],
        T_world_obj: np.ndarray | None = None,
    ) -> int:
        """Mark the unseen cells that lie in boxes where the object cannot be as free (for good).

        As :meth:`lifelong_manip.tsdf.TSDFVolume.exclude_space`: ``boxes`` is a
        sequence of ``(T_world_box (4, 4), half_extents (3,))`` in the world
        frame, the grid at ``T_world_obj (4, 4)`` (default its own). Returns the
        cells marked free.
        """
        T = self.T_world_obj if T_world_obj is None else np.asarray(T_world_obj, dtype=np.float64)
        hit = grid_cells_in_boxes(self.state == UNSEEN, self.origin, self.cell_size, T, boxes)
        self.misses[hit] = _BELOW_TABLE
        self._update_state()
        return int(np.count_nonzero(hit))

    # ------------------------------------------------------------ integration
    def integrate(
        self,
        depth: np.ndarray,
        camera: CameraModel,
        T_cam_obj: np.ndarray,
        mask: np.ndarray | None = None,
    ) -> int:
        """Mark the cells of observed object points occupied and carve what rays pass through.

        Parameters
        ----------
        depth : (H, W) float
            Metres along the optical axis; 0 or NaN = invalid (robot pixels should
            come in as 0: they neither carve nor hit).
        camera : CameraModel
            Intrinsics (its ``T_world_cam`` is not used).
        T_cam_obj : (4, 4) float
            Pose of the grid's frame in the camera frame.
        mask : (H, W) bool, optional
            Object pixels; every valid pixel carves the cells in front of it, only
            object pixels hit. ``None``: every valid pixel is an object pixel. An
            empty mask only carves (and logs a warning).

        Returns
        -------
        int
            Cells updated (hit or carved); 0 when the depth has no valid pixel.

        Raises
        ------
        ValueError
            On wrong shapes or a non-finite pose.
        """
        depth = np.asarray(depth, dtype=np.float32)
        if depth.shape != camera.shape:
            raise ValueError(f"depth must have shape {camera.shape} (H, W), got {depth.shape}")
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(0.0))
        valid = depth > 0
        if mask is None:
            obj = valid
        else:
            mask = np.asarray(mask)
            if mask.shape != depth.shape:
                raise ValueError(f"mask must have shape {depth.shape}, got {mask.shape}")
            obj = valid & mask.astype(bool)
            if not obj.any():
                logger.warning("integrate: no valid object pixel; only free space is carved")
        T = np.asarray(T_cam_obj, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T_cam_obj must be a finite (4, 4) matrix, got shape {T.shape}")
        if not valid.any():
            logger.warning("integrate: the depth image has no valid pixel; nothing done")
            return 0
        hit_now = np.zeros(self.shape, dtype=np.uint8)
        n_hit = 0
        if obj.any():
            pts_cam = camera.depth_to_points(depth, mask=obj, frame="camera")
            T_obj_cam = invert_transform(T)
            pts = pts_cam @ T_obj_cam[:3, :3].T + T_obj_cam[:3, 3]
            idx, inside = self.cell_index(pts)
            if inside.any():
                pts, idx = pts[inside], idx[inside]
                cam_obj = T_obj_cam[:3, 3]
                view = cam_obj - pts
                view /= np.linalg.norm(view, axis=1, keepdims=True)
                flat = np.ravel_multi_index(idx.T, self.shape)
                cells, inverse = np.unique(flat, return_inverse=True)
                n = len(cells)
                psum = self.point_sum.reshape(-1, 3)
                vsum = self.view_sum.reshape(-1, 3)
                counts = np.bincount(inverse, minlength=n).astype(np.float64)
                hits = self.hits.reshape(-1)
                # A cell's point is the mean of its first ``mean_frames`` frames: later
                # frames, fused at tracked poses, would drag it along with any drift.
                fresh = hits[cells] < self.config.mean_frames
                for a in range(3):
                    # Each frame adds the mean of its points in the cell (one vote per frame).
                    add = np.bincount(inverse, pts[:, a], n) / counts
                    psum[cells[fresh], a] += add[fresh]
                    add = np.bincount(inverse, view[:, a], n) / counts
                    vsum[cells[fresh], a] += add[fresh]
                self.mean_count.reshape(-1)[cells[fresh]] += 1
                hits[cells] = np.minimum(hits[cells].astype(np.int64) + 1, _CAP)
                hit_now.reshape(-1)[cells] = 1
                n_hit = n
        n_carved = int(
            _carve_kernel(
                self.misses,
                hit_now,
                self.origin,
                float(self.cell_size),
                T,
                camera.fx,
                camera.fy,
                camera.cx,
                camera.cy,
                np.ascontiguousarray(depth),
                _min_table(depth, _TABLE_LEVELS),
                np.ascontiguousarray(obj),
                self.support,
                float(self.config.carve_margin),
            )
        )
        self._update_state()
        return n_hit + n_carved

    def integrate_frame(
        self, frame: RGBDFrame, T_world_obj: np.ndarray, mask: np.ndarray | None = None
    ) -> int:
        """:meth:`integrate` of a frame seen with the object at ``T_world_obj (4, 4)``."""
        T_cam_obj = frame.camera.T_cam_world @ np.asarray(T_world_obj, dtype=np.float64)
        return self.integrate(frame.depth, frame.camera, T_cam_obj, mask=mask)

    def _update_state(self) -> None:
        hits = self.hits.astype(np.int32)
        misses = self.misses.astype(np.int32)
        state = np.zeros(self.shape, dtype=np.int8)
        state[misses > hits] = FREE
        state[(hits > 0) & (hits >= misses)] = OCCUPIED
        self.state = state
        self._surface_cache = None

    # ------------------------------------------------------ conservative volume
    def conservative_mask(self) -> np.ndarray:
        """Cells of the conservative volume U (occupied or unseen), ``(nx, ny, nz) bool``."""
        return self.state >= UNSEEN

    def conservative_volume(self) -> float:
        """Volume of U, cubic metres."""
        return float(np.count_nonzero(self.conservative_mask())) * self.cell_size**3

    def occupied_volume(self) -> float:
        """Volume of the occupied cells, cubic metres."""
        return float(np.count_nonzero(self.state == OCCUPIED)) * self.cell_size**3

    def unseen_fraction(self) -> float:
        """Fraction of the cells neither hit nor carved."""
        return float(np.count_nonzero(self.state == UNSEEN)) / self.n_cells

    def conservative_boundary_points(self) -> np.ndarray:
        """Object-frame centres ``(n, 3)`` of U's cells with a 6-neighbour outside U."""
        u = np.pad(self.conservative_mask(), 1, constant_values=False)
        inner = u[1:-1, 1:-1, 1:-1]
        interior = inner.copy()
        for axis in range(3):
            for shift in (-1, 1):
                interior &= np.roll(u, shift, axis=axis)[1:-1, 1:-1, 1:-1]
        return self.cell_centers(np.argwhere(inner & ~interior))

    def conservative_hull_points(self) -> np.ndarray:
        """Corners ``(8 n, 3)`` of U's boundary cells (object frame): U lies in their hull.

        Raises ``ValueError`` if U is empty.
        """
        points = self.conservative_boundary_points()
        if len(points) < 1:
            raise ValueError("the conservative volume is empty")
        half = 0.5 * self.cell_size
        offsets = np.array(
            [[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)]
        )
        return (points[:, None, :] + offsets).reshape(-1, 3)

    # ----------------------------------------------------------------- surface
    def surface_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The observed surface S: one point and normal per occupied cell.

        The point is the mean of the points that fell into the cell; the normal the
        direction of least variance of its ``normal_neighbours`` nearest occupied
        cells within ``normal_radius_cells`` (PCA, batched ``numpy.linalg.eigh``),
        turned towards the cameras that saw the cell (the cell's mean view
        direction, which is also the normal where a cell has fewer than three
        neighbours).

        Returns
        -------
        points : (n, 3) float64
            Object frame, metres.
        normals : (n, 3) float64
            Unit outward normals, object frame.
        """
        if self._surface_cache is not None:
            return self._surface_cache
        occ = self.state == OCCUPIED
        if not occ.any():
            empty = np.zeros((0, 3))
            self._surface_cache = (empty, empty.copy())
            return self._surface_cache
        count = np.maximum(self.mean_count[occ].astype(np.float64), 1.0)[:, None]
        points = self.point_sum[occ].astype(np.float64) / count
        view = self.view_sum[occ].astype(np.float64)
        norm = np.linalg.norm(view, axis=1, keepdims=True)
        view = np.divide(view, norm, out=np.zeros_like(view), where=norm > 0)
        cfg = self.config
        k = min(cfg.normal_neighbours, len(points))
        normals = view.copy()
        if k >= 3:
            dist, nn = cKDTree(points).query(points, k=k)
            near = dist <= cfg.normal_radius_cells * self.cell_size
            w = near.astype(np.float64)
            count = w.sum(axis=1)
            nbrs = points[nn]  # (n, k, 3)
            mean = (nbrs * w[..., None]).sum(axis=1) / count[:, None]
            d = (nbrs - mean[:, None, :]) * w[..., None]
            cov = np.einsum("nki,nkj->nij", d, d)
            _, vecs = np.linalg.eigh(cov)
            pca = vecs[:, :, 0]
            good = count >= 3
            normals[good] = pca[good]
        flip = np.einsum("ij,ij->i", normals, view) < 0
        normals[flip] *= -1
        norm = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = np.divide(normals, norm, out=np.zeros_like(normals), where=norm > 0)
        self._surface_cache = (points, normals)
        return self._surface_cache

    # ------------------------------------------------------------------ output
    def to_estimate(self, T_world_obj: np.ndarray, spacing: float = 0.005) -> ObjectEstimate:
        """The planner's view of this grid: S the occupied cells, U occupied plus unseen.

        Parameters
        ----------
        T_world_obj : (4, 4) float
            The object's current pose (the tracked one).
        spacing : float
            Grid spacing of the shell of U (m).

        Raises
        ------
        ValueError
            When U is empty or the pose has the wrong shape.
        """
        T = np.asarray(T_world_obj, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_obj must have shape (4, 4), got {T.shape}")
        points, normals = self.surface_points()
        corners = self.conservative_hull_points()
        boundary = self.conservative_boundary_points()
        shell = grid_subsample(boundary, spacing)
        hull_vertices = _hull_vertices(corners)
        return ObjectEstimate(
            surface=points,
            normals=normals,
            shell=np.vstack([shell, hull_vertices]),
            box=placement_box(hull_vertices, T_world_obj),
            T_world_obj=T,
            volume=self.conservative_volume(),
            spacing=spacing,
            complete=not bool(np.any(self.state == UNSEEN)),
        )

    def __repr__(self) -> str:
        nx, ny, nz = self.shape
        occ = int(np.count_nonzero(self.state == OCCUPIED))
        return (
            f"OccupancyGrid({nx}x{ny}x{nz} cells of {self.cell_size * 1000:g} mm, "
            f"{occ} occupied, {self.unseen_fraction():.0%} unseen)"
        )


def _hull_vertices(points: np.ndarray) -> np.ndarray:
    """Vertices ``(k, 3)`` of the convex hull of ``points (n, 3)`` (scipy Qhull)."""
    from scipy.spatial import ConvexHull

    if len(points) < 4:
        return points
    try:
        hull = ConvexHull(points)
    except Exception:  # degenerate (flat) sets: keep them all  # noqa: BLE001
        return points
    return points[hull.vertices]
