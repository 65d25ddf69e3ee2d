"""The TSDF object model: observed surface S and conservative volume U.

A :class:`TSDFVolume` is a dense voxel grid in the **object frame** (the axes
of the object's initial minimum oriented bounding box, origin at its centre).
Voxel ``(i, j, k)`` has its centre at ``origin + voxel_size * (i, j, k)``
(object frame, metres). Every voxel stores

``tsdf`` (float32, metres)
    Truncated signed distance to the observed surface, clipped to
    ``[-truncation, +truncation]``. **d > 0: free space** (in front of the
    surface as seen by some camera); **d < 0: inside the object or behind the
    surface**. Never-observed voxels hold ``-truncation``.
``weight`` (float32)
    Number of observations fused (capped at ``max_weight``). **0 = never
    observed.**
``color`` (uint8 RGB)
    Running average colour of the observations near the surface.
``carved`` (uint8)
    1 once a view has seen the voxel in free space beyond the truncation.

The surface S is the zero crossing between two observed voxels; the
conservative volume U is every voxel that is unseen, or negative and never
carved, so that the object estimate is Ô = S ∪ U (the paper's notation). U
shrinks as new views carve free space.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from skimage import measure

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame
from ..geometry.grid_boxes import grid_cells_in_boxes
from ..geometry.obb import OrientedBox
from ..geometry.plane import Plane
from .integrate import carving_depth, integrate_kernel, pixel_labels
from .surface import zero_crossings

__all__ = ["TSDFConfig", "TSDFVolume", "occluded_region_endpoints"]

logger = logging.getLogger(__name__)

_BYTES_PER_VOXEL = 4 + 4 + 3 + 1  # tsdf, weight (float32), colour (3 x uint8), carved flag


@dataclass(frozen=True)
class TSDFConfig:
    """Parameters of an object TSDF.

    Attributes
    ----------
    voxel_size : float
        Edge of a voxel in metres (paper: 1 mm).
    truncation_voxels : float
        Truncation distance in voxels; ``truncation = truncation_voxels * voxel_size``.
        Five voxels (5 mm at 1 mm) keeps the band wider than about three standard
        deviations of the camera's noise at 0.7 m.
    max_weight : float
        Cap of the per-voxel weight, so that a model can still change (the running
        average behaves like a moving average once capped).
    margin : float
        Extra space (m) added around the initial oriented box on every side.
    memory_limit_bytes : int
        Largest volume allowed; a bigger request raises ``ValueError``.
    """

    voxel_size: float = 0.001
    truncation_voxels: float = 5.0
    max_weight: float = 64.0
    margin: float = 0.01
    memory_limit_bytes: int = 1 << 30

    def __post_init__(self) -> None:
        if not (np.isfinite(self.voxel_size) and self.voxel_size > 0):
            raise ValueError(f"voxel_size must be positive, got {self.voxel_size}")
        if not self.truncation_voxels >= 1:
            raise ValueError(f"truncation_voxels must be >= 1, got {self.truncation_voxels}")
        if not self.max_weight >= 1:
            raise ValueError(f"max_weight must be >= 1, got {self.max_weight}")
        if self.margin < 0:
            raise ValueError(f"margin must be >= 0, got {self.margin}")

    @property
    def truncation(self) -> float:
        """Truncation distance in metres."""
        return float(self.truncation_voxels * self.voxel_size)


def occluded_region_endpoints(
    points_world: np.ndarray, camera_position: np.ndarray, table: Plane, max_length: float = 1.0
) -> np.ndarray:
    """Where the camera rays through observed points meet the table, world frame ``(n, 3)``.

    The space hidden behind an observed point ``p`` is the ray segment from ``p``
    away from the camera down to the support plane; its far end is returned. Rays
    that never reach the plane (parallel or going up) stop after ``max_length``.
    The segments lie in the convex hull of the observed points and these ends.
    """
    points = np.asarray(points_world, dtype=np.float64)
    c = np.asarray(camera_position, dtype=np.float64)
    rays = points - c
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    height = table.signed_distance(points)  # > 0 above the table
    rate = rays @ table.normal  # < 0 when the ray goes down
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(rate < -1e-9, -height / rate, max_length)
    s = np.clip(s, 0.0, max_length)
    return points + s[:, None] * rays


class TSDFVolume:
    """A dense TSDF voxel grid in an object frame.

    Parameters
    ----------
    origin : (3,) float
        Object-frame position (m) of the centre of voxel ``(0, 0, 0)``.
    shape : (3,) int
        Number of voxels along the object frame's x, y and z axes.
    config : TSDFConfig, optional
        Voxel size, truncation, weight cap and memory limit.
    T_world_obj : (4, 4) float, optional
        Pose of the object frame in the world when the volume was made (or last
        saved); kept as metadata, the tracker owns the current pose.

    Attributes
    ----------
    tsdf : (nx, ny, nz) float32
        Signed distance in metres, see the module docstring for the sign.
    weight : (nx, ny, nz) float32
        Observation weight, 0 = never observed.
    color : (nx, ny, nz, 3) uint8
        Surface colour, RGB.
    carved : (nx, ny, nz) uint8
        1 where a view saw the voxel in free space beyond the truncation.

    Raises
    ------
    ValueError
        If the shape is not three positive integers, or the volume would need
        more memory than ``config.memory_limit_bytes``.
    """

    def __init__(
        self,
        origin: np.ndarray,
        shape: tuple[int, int, int],
        config: TSDFConfig | None = None,
        T_world_obj: np.ndarray | None = None,
    ) -> None:
        self.config = config or TSDFConfig()
        origin = np.asarray(origin, dtype=np.float64)
        if origin.shape != (3,) or not np.all(np.isfinite(origin)):
            raise ValueError(f"origin must be a finite (3,) vector, got shape {origin.shape}")
        shape_arr = np.asarray(shape)
        if shape_arr.shape != (3,) or np.any(shape_arr < 1) or shape_arr.dtype.kind not in "iu":
            raise ValueError(f"shape must be three positive integers, got {shape!r}")
        shape = tuple(int(s) for s in shape_arr)
        n_voxels = int(np.prod(shape, dtype=np.int64))
        if n_voxels * _BYTES_PER_VOXEL > self.config.memory_limit_bytes:
            self._raise_memory(shape)
        self.origin = origin
        self.T_world_obj = np.eye(4) if T_world_obj is None else np.asarray(T_world_obj, float)
        if self.T_world_obj.shape != (4, 4):
            raise ValueError(f"T_world_obj must have shape (4, 4), got {self.T_world_obj.shape}")
        self.tsdf = np.full(shape, -self.truncation, dtype=np.float32)
        self.weight = np.zeros(shape, dtype=np.float32)
        self.color = np.zeros((*shape, 3), dtype=np.uint8)
        self.carved = np.zeros(shape, dtype=np.uint8)

    # ------------------------------------------------------------- properties
    @property
    def voxel_size(self) -> float:
        """Voxel edge in metres."""
        return self.config.voxel_size

    @property
    def truncation(self) -> float:
        """Truncation distance in metres."""
        return self.config.truncation

    @property
    def shape(self) -> tuple[int, int, int]:
        """Number of voxels ``(nx, ny, nz)``."""
        return self.tsdf.shape

    @property
    def n_voxels(self) -> int:
        """Number of voxels the volume holds."""
        return int(self.tsdf.size)

    @property
    def nbytes(self) -> int:
        """Memory held by the voxel arrays, bytes."""
        return int(self.tsdf.nbytes + self.weight.nbytes + self.color.nbytes + self.carved.nbytes)

    @property
    def bounds(self) -> np.ndarray:
        """Object-frame box ``(2, 3)`` (min corner, max corner) covered by the voxels."""
        half = 0.5 * self.voxel_size
        lo = self.origin - half
        hi = self.origin + self.voxel_size * (np.array(self.shape) - 1) + half
        return np.stack([lo, hi])

    def voxel_centers(self, index: np.ndarray) -> np.ndarray:
        """Object-frame centres ``(n, 3)`` of voxels given by integer indices ``(n, 3)``."""
        index = np.asarray(index)
        if index.ndim != 2 or index.shape[1] != 3:
            raise ValueError(f"index must have shape (n, 3), got {index.shape}")
        return self.origin + self.voxel_size * index.astype(np.float64)

    # ---------------------------------------------------------------- surface
    def surface_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Zero crossings of the TSDF: the observed surface S.

        A crossing is counted between two neighbouring voxels along x, y or z that
        are both observed, both inside the truncation band and of opposite sign; its
        position is linearly interpolated (numba: :mod:`lifelong_manip.tsdf.surface`).

        Returns
        -------
        points : (n, 3) float64
            Object frame, metres.
        normals : (n, 3) float64
            Unit outward normals (the TSDF's gradient direction).
        colors : (n, 3) uint8
            RGB of the voxel nearer to the crossing.
        """
        grid, colors = zero_crossings(self.tsdf, self.weight, self.color, self.truncation)
        if len(grid) == 0:
            empty = np.zeros((0, 3))
            return empty, empty.copy(), np.zeros((0, 3), np.uint8)
        normals = self._gradient(grid)
        points = self.origin + self.voxel_size * grid
        return points, normals, colors

    def surface_weights(self, points: np.ndarray) -> np.ndarray:
        """The fused weight of the voxel nearest each object-frame point ``(n, 3)``, ``(n,)``.

        For the points of :meth:`surface_points`: how many views saw the surface
        there (capped at ``config.max_weight``). Points outside the grid take
        the nearest voxel on its border.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        grid = (points - self.origin) / self.voxel_size
        idx = np.clip(np.round(grid).astype(np.int64), 0, np.array(self.shape) - 1)
        return self.weight[idx[:, 0], idx[:, 1], idx[:, 2]].astype(np.float64)

    def _gradient(self, grid: np.ndarray) -> np.ndarray:
        """Unit TSDF gradients at fractional voxel coordinates ``(n, 3)`` (central differences)."""
        idx = np.clip(np.round(grid).astype(np.int64), 1, np.array(self.shape) - 2)
        i, j, k = idx.T
        d = self.tsdf
        g = np.stack(
            [
                d[i + 1, j, k] - d[i - 1, j, k],
                d[i, j + 1, k] - d[i, j - 1, k],
                d[i, j, k + 1] - d[i, j, k - 1],
            ],
            axis=1,
        ).astype(np.float64)
        norm = np.linalg.norm(g, axis=1, keepdims=True)
        return np.divide(g, norm, out=np.zeros_like(g), where=norm > 0)

    # ----------------------------------------------------------- construction
    @classmethod
    def from_bounds(
        cls,
        lo: np.ndarray,
        hi: np.ndarray,
        config: TSDFConfig | None = None,
        T_world_obj: np.ndarray | None = None,
    ) -> TSDFVolume:
        """A volume covering the box ``[lo, hi]`` (3,) of its own frame (metres)."""
        config = config or TSDFConfig()
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,):
            raise ValueError(f"lo and hi must have shape (3,), got {lo.shape} and {hi.shape}")
        if not np.all(np.isfinite(lo)) or not np.all(np.isfinite(hi)) or np.any(hi <= lo):
            raise ValueError(f"need finite lo < hi, got lo={lo.tolist()}, hi={hi.tolist()}")
        shape = np.maximum(np.ceil((hi - lo) / config.voxel_size).astype(np.int64), 1)
        n = int(np.prod(shape, dtype=np.float64))
        if n * _BYTES_PER_VOXEL > config.memory_limit_bytes:
            # Same message as the constructor, without allocating anything.
            cls(np.zeros(3), (1, 1, 1), config)._raise_memory(tuple(shape))
        origin = lo + 0.5 * config.voxel_size
        return cls(origin, tuple(int(s) for s in shape), config, T_world_obj)

    def _raise_memory(self, shape: tuple[int, int, int]) -> None:
        n_voxels = int(np.prod(shape, dtype=np.float64))
        need = n_voxels * _BYTES_PER_VOXEL
        raise ValueError(
            f"a {shape[0]} x {shape[1]} x {shape[2]} volume ({n_voxels:,} voxels of "
            f"{self.config.voxel_size * 1000:g} mm) needs {need / 2**20:,.0f} MiB, more than "
            f"the limit of {self.config.memory_limit_bytes / 2**20:,.0f} MiB; use larger "
            "voxels or raise TSDFConfig.memory_limit_bytes"
        )

    def copy(self) -> TSDFVolume:
        """A deep copy."""
        other = TSDFVolume.__new__(TSDFVolume)
        other.config = self.config
        other.origin = self.origin.copy()
        other.T_world_obj = self.T_world_obj.copy()
        other.tsdf = self.tsdf.copy()
        other.weight = self.weight.copy()
        other.color = self.color.copy()
        other.carved = self.carved.copy()
        return other

    # ------------------------------------------------------------ integration
    def integrate(
        self,
        depth: np.ndarray,
        camera: CameraModel,
        T_cam_obj: np.ndarray,
        mask: np.ndarray | None = None,
        rgb: np.ndarray | None = None,
        skip_carved: bool = False,
    ) -> int:
        """Fuse a depth image seen from ``T_cam_obj``, carving free space.

        Numba kernel, parallel over voxel slices; see
        :mod:`lifelong_manip.tsdf.integrate` for the update rule.

        Parameters
        ----------
        depth : (H, W) float
            Metres along the optical axis; 0 or NaN = invalid.
        camera : CameraModel
            Intrinsics (its ``T_world_cam`` is not used).
        T_cam_obj : (4, 4) float
            Pose of this volume's frame in the camera frame.
        mask : (H, W) bool, optional
            True on object pixels. Valid pixels outside the mask (table, arm,
            other bodies) only carve free space in front of them. ``None``: every
            valid pixel is an object pixel. An empty mask is allowed (the object
            out of view): it only carves, and logs a warning.
        rgb : (H, W, 3) uint8, optional
            Colour, fused near the surface.
        skip_carved : bool
            Leave alone every block of ``8^3`` voxels that is already carved
            through (known free space), whatever this frame sees there. Free space
            stays free, which is right for a rigid object, and fusion is about
            twice as fast once most of the volume is carved (the tracker's case,
            measured mid-way through ``benchmarks/bench_pose.py``'s in-hand turn);
            a pose error can then no longer write surface into carved space.

        Returns
        -------
        int
            Number of voxels updated; 0 is a documented no-op (for instance all
            depth invalid, or the volume outside the view).

        Raises
        ------
        ValueError
            On wrong shapes, or a pose that puts the whole volume behind the camera.
        """
        depth = np.asarray(depth, dtype=np.float32)
        if depth.shape != camera.shape:
            raise ValueError(f"depth must have shape {camera.shape} (H, W), got {depth.shape}")
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(0.0))
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != depth.shape:
                raise ValueError(f"mask must have shape {depth.shape}, got {mask.shape}")
            mask = mask.astype(bool)
            if not mask.any():
                logger.warning("integrate: the object mask is empty; only free space is carved")
        use_color = rgb is not None
        if use_color:
            rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
            if rgb.shape != (*depth.shape, 3):
                raise ValueError(f"rgb must have shape {(*depth.shape, 3)}, got {rgb.shape}")
        else:
            rgb = np.zeros((1, 1, 3), np.uint8)
        T = np.asarray(T_cam_obj, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T_cam_obj must be a finite (4, 4) matrix, got shape {T.shape}")
        corners = self._corners_in(T)
        if np.all(corners[:, 2] <= 0):
            raise ValueError(
                "T_cam_obj puts the whole volume behind the camera (all corners have z <= 0); "
                "expected the pose of the volume in the camera frame, not its inverse"
            )
        if not np.any(depth > 0):
            logger.warning("integrate: the depth image has no valid pixel; nothing fused")
            return 0
        labels = pixel_labels(depth, mask)
        return int(
            integrate_kernel(
                self.tsdf,
                self.weight,
                self.color,
                self.carved,
                self.origin,
                self.voxel_size,
                T,
                camera.fx,
                camera.fy,
                camera.cx,
                camera.cy,
                depth,
                carving_depth(depth),
                labels,
                rgb,
                self.truncation,
                self.config.max_weight,
                use_color,
                bool(skip_carved),
            )
        )

    def _corners_in(self, T_a_obj: np.ndarray) -> np.ndarray:
        lo, hi = self.bounds
        corners = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
        return corners @ T_a_obj[:3, :3].T + T_a_obj[:3, 3]

    @classmethod
    def from_first_view(
        cls,
        frame: RGBDFrame,
        mask: np.ndarray,
        table: Plane,
        config: TSDFConfig | None = None,
    ) -> TSDFVolume:
        """Initialise an object model from its first view (paper: "Object Initialization").

        The observed points of the object and its occluded region, the space behind
        them along the camera rays down to the table, are enclosed in their minimum
        oriented box; the object frame is that box's frame (centre and axes) and
        the volume covers it plus ``config.margin``. Space below the table is marked
        free (the support surface bounds the object), then the view is integrated.

        Parameters
        ----------
        frame : RGBDFrame
            The first frame (depth in metres, camera with ``T_world_cam``).
        mask : (H, W) bool
            The object's pixels (from segmentation, not simulator ids).
        table : Plane
            The support plane in the world frame, normal pointing up.
        config : TSDFConfig, optional

        Returns
        -------
        TSDFVolume
            With ``T_world_obj`` set to the object frame's pose.

        Raises
        ------
        ValueError
            If the mask has the wrong shape or covers no valid depth pixel.
        """
        config = config or TSDFConfig()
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
        volume = cls.from_bounds(-half, half, config, T_world_obj=box.T_world_box)
        volume._carve_below(table)
        T_cam_obj = frame.camera.T_cam_world @ volume.T_world_obj
        volume.integrate(frame.depth, frame.camera, T_cam_obj, mask=mask, rgb=frame.rgb)
        return volume

    def _carve_below(self, table: Plane) -> None:
        """Mark the voxels under the support plane as observed free space."""
        below = self._signed_height(table) < -0.5 * self.voxel_size
        self.tsdf[below] = self.truncation
        self.weight[below] = np.maximum(self.weight[below], 1.0)
        self.carved[below] = 1

    def exclude_space(
        self,
        boxes: Sequence[tuple[np.ndarray, np.ndarray]],
        T_world_obj: np.ndarray | None = None,
    ) -> int:
        """Mark the voxels of U that lie in boxes where the object cannot be as free (for good).

        For space the robot knows the object cannot occupy whatever the camera
        saw: the static cell's boxes (bin walls, torso) and the outside of the
        objects' area, as the table bounds the first view's shadow.

        Parameters
        ----------
        boxes : sequence of (T_world_box (4, 4), half_extents (3,))
            Oriented boxes in the world frame.
        T_world_obj : (4, 4) float, optional
            Where the volume is (default its own ``T_world_obj``).

        Returns
        -------
        int
            Voxels of U marked free.
        """
        T = self.T_world_obj if T_world_obj is None else np.asarray(T_world_obj, dtype=np.float64)
        hit = grid_cells_in_boxes(self.conservative_mask(), self.origin, self.voxel_size, T, boxes)
        self.tsdf[hit] = self.truncation
        self.weight[hit] = np.maximum(self.weight[hit], 1.0)
        self.carved[hit] = 1
        return int(np.count_nonzero(hit))

    def drop_detached_unseen(self, min_fraction: float = 0.01) -> int:
        """Mark as free the pockets of U that observed free space cuts off from the object.

        The object is one connected solid, so its material lies in the largest
        26-connected component of U and the observed inside (behind the surface);
        a pocket of unseen space joined to it by no such voxel (a few voxels
        beside the suction cup that no view could see) holds none of it. Pockets
        smaller than ``min_fraction`` of the largest component are marked free;
        larger ones are kept (two large parts are more likely the object torn by a
        tracking error than space it cannot be in).

        Returns
        -------
        int
            Voxels of U marked free.
        """
        from scipy import ndimage

        unseen = self.conservative_mask()
        body = unseen | ((self.weight > 0) & (self.tsdf < 0))
        labels, n = ndimage.label(body, structure=np.ones((3, 3, 3), dtype=bool))
        if n < 2:
            return 0
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        small = np.flatnonzero((sizes > 0) & (sizes < min_fraction * sizes.max()))
        if len(small) == 0:
            return 0
        hit = unseen & np.isin(labels, small)
        self.tsdf[hit] = self.truncation
        self.weight[hit] = np.maximum(self.weight[hit], 1.0)
        self.carved[hit] = 1
        return int(np.count_nonzero(hit))

    def _signed_height(self, table: Plane) -> np.ndarray:
        """Signed distance of every voxel centre to a world plane, ``(nx, ny, nz)``."""
        R, t = self.T_world_obj[:3, :3], self.T_world_obj[:3, 3]
        n_obj = R.T @ table.normal  # the plane in the object frame
        d_obj = table.d + table.normal @ t
        axes = [self.origin[a] + self.voxel_size * np.arange(self.shape[a]) for a in range(3)]
        return (
            (n_obj[0] * axes[0])[:, None, None]
            + (n_obj[1] * axes[1])[None, :, None]
            + (n_obj[2] * axes[2])[None, None, :]
            + d_obj
        ).astype(np.float32)

    # --------------------------------------------------- conservative volume U
    def conservative_mask(self) -> np.ndarray:
        """Voxels of the conservative volume U, ``(nx, ny, nz) bool``.

        Unseen voxels, and voxels behind the observed surface (d < 0) that no view
        has seen as free space beyond the truncation. Adding views only removes
        voxels from U.
        """
        return (self.weight == 0) | ((self.tsdf < 0) & (self.carved == 0))

    def conservative_points(self) -> np.ndarray:
        """Object-frame centres ``(n, 3)`` of the voxels of U."""
        return self.voxel_centers(np.argwhere(self.conservative_mask()))

    def conservative_volume(self) -> float:
        """Volume of U in cubic metres."""
        return float(np.count_nonzero(self.conservative_mask())) * self.voxel_size**3

    def unseen_fraction(self) -> float:
        """Fraction of the voxels never observed."""
        return float(np.count_nonzero(self.weight == 0)) / self.n_voxels

    def _conservative_boundary(self) -> np.ndarray:
        """Centres ``(n, 3)`` of U's voxels that have a 6-neighbour outside U (or the grid)."""
        u = np.pad(self.conservative_mask(), 1, constant_values=False)
        inner = u[1:-1, 1:-1, 1:-1]
        interior = inner.copy()
        for axis in range(3):
            for shift in (-1, 1):
                interior &= np.roll(u, shift, axis=axis)[1:-1, 1:-1, 1:-1]
        return self.voxel_centers(np.argwhere(inner & ~interior))

    def conservative_boundary_points(self) -> np.ndarray:
        """Object-frame centres ``(n, 3)`` of U's voxels with a 6-neighbour outside U."""
        return self._conservative_boundary()

    def conservative_box(self) -> OrientedBox:
        """Minimum oriented box of U in the object frame (voxel corners included).

        Raises ``ValueError`` if U is empty.
        """
        return OrientedBox.from_points(self.conservative_hull().vertices)

    def conservative_hull(self) -> trimesh.Trimesh:
        """Convex hull of U (object frame), a collision shape for planning.

        Conservative: it contains every voxel of U (their corners included).
        Raises ``ValueError`` if U is empty.
        """
        points = self._conservative_boundary()
        if len(points) < 4:
            raise ValueError("the conservative volume is empty")
        half = 0.5 * self.voxel_size
        offsets = np.array(
            [[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)]
        )
        return trimesh.convex.convex_hull((points[:, None, :] + offsets).reshape(-1, 3))

    # ------------------------------------------------------------------ meshes
    def mesh(self) -> trimesh.Trimesh:
        """The observed surface S as a triangle mesh (marching cubes, object frame).

        Only cubes whose eight corners were all observed and lie in the truncation
        band produce triangles, so the boundary between carved space and unseen
        space (which is U's boundary, not a surface) yields none. Vertex colours
        come from the nearest voxel.
        """
        band = (self.weight > 0) & (np.abs(self.tsdf) < self.truncation)
        # A cube is meshed only if all eight of its corners are in the band. skimage
        # tests one mask entry per cube: the one at the cube's far corner (+1, +1, +1).
        all_eight = band[:-1, :-1, :-1].copy()
        for di, dj, dk in np.ndindex(2, 2, 2):
            all_eight &= band[
                di : di + band.shape[0] - 1,
                dj : dj + band.shape[1] - 1,
                dk : dk + band.shape[2] - 1,
            ]
        cubes = np.zeros_like(band)
        cubes[1:, 1:, 1:] = all_eight
        inside = self.tsdf[band]
        if not cubes.any() or not ((inside > 0).any() and (inside < 0).any()):
            return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
        verts, faces, _, _ = measure.marching_cubes(
            self.tsdf,
            level=0.0,
            spacing=(self.voxel_size,) * 3,
            mask=cubes,
            allow_degenerate=False,
        )
        # The object is where d < 0, so skimage's winding already points outward.
        idx = np.clip(
            np.round(verts / self.voxel_size).astype(np.int64), 0, np.array(self.shape) - 1
        )
        colors = self.color[idx[:, 0], idx[:, 1], idx[:, 2]]
        rgba = np.concatenate([colors, np.full((len(colors), 1), 255, np.uint8)], axis=1)
        return trimesh.Trimesh(verts + self.origin, faces, vertex_colors=rgba, process=False)

    # ------------------------------------------------------------ persistence
    def save(self, path) -> Path:
        """Write to ``path`` atomically; see :func:`lifelong_manip.tsdf.storage.save_volume`."""
        from .storage import save_volume

        return save_volume(self, path)

    @classmethod
    def load(cls, path) -> TSDFVolume:
        """Read a saved volume; see :func:`lifelong_manip.tsdf.storage.load_volume`."""
        from .storage import load_volume

        return load_volume(path)

    def __repr__(self) -> str:
        nx, ny, nz = self.shape
        return (
            f"TSDFVolume({nx}x{ny}x{nz} voxels of {self.voxel_size * 1000:g} mm, "
            f"truncation {self.truncation * 1000:g} mm, {self.unseen_fraction():.0%} unseen)"
        )
