"""Depth rendering of an object model for many pose hypotheses at once.

Two renderers produce the same thing, a stack of depth images ``(P, h, w)
float32`` (metres along the optical axis, 0 = nothing rendered) of a region of
interest (RoI) for ``P`` poses ``T_cam_obj``:

:func:`render_depth` (fast path, numba)
    Z-buffered splatting of a :class:`SplatModel`, the model's surface points
    downsampled to a spacing of a few millimetres. Every front-facing point is a
    small disc (a surfel); it covers the pixel rectangle that bounds the disc's
    image, with the depth across it taken from the disc's plane; the nearest
    depth wins. Parallel over poses, each pose writing only its own image; this
    is what the particle filter calls.
:func:`raycast_depth` (reference path, numba)
    Ray marching through the TSDF itself with trilinear interpolation, the first
    ``+`` to ``-`` zero crossing between observed voxels. Slow but exact up to
    the interpolation; used to check the splatting.

Conventions
-----------
Poses ``T_cam_obj`` map object-frame points to the camera frame (OpenCV axes,
see :mod:`lifelong_manip.geometry.camera`). An RoI is ``(x0, y0, w, h)`` in
pixels of the full image; output pixel ``(r, c)`` is image pixel
``(x0 + c, y0 + r)``. An RoI that is partly outside the image is **clipped**:
the output keeps the requested ``(h, w)`` shape and its pixels outside the image
stay 0, as a real camera would not see them; only an RoI that does not overlap
the image at all raises ``ValueError``.

Cost of the fast path
---------------------
The model's points are stored in blocks of up to :data:`BLOCK_POINTS` points
with similar normals (one bin of a cube map of normal directions), each with a
cone bounding its normals, its mean normal and its centroid. Per pose, one
vectorised pass over the blocks culls those whose cone faces away from the
camera and those whose mean normal does (a better estimate of the surface's
orientation than each noisy point normal near a silhouette). The points of the
others, in runs of consecutive blocks, are projected in one branch-free loop
that the compiler vectorises (position, splat size, corner and depth slopes,
written field-major), and their splats are z-buffered into a scratch image
that stays in the core's cache, each splat of up to 4 x 4 pixels as four rows
of four vector lanes with no branch on its size (:mod:`.zbuffer`). One last
pass moves the image to the output with non-temporal stores and clears the
scratch. How fast this is, against peers on the same poses, is measured by
``benchmarks/bench_tsdf.py`` and ``benchmarks/bench_pose.py``.
:func:`render_inliers` scores the scratch image against an observed depth
instead of writing it, which is what the particle filter's weights need;
:func:`render_scores` also counts the rendered pixels that float in front of
what the camera saw (registration's penalty on them).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numba
import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree

from ..geometry.camera import CameraModel
from .raycast import raycast_kernel
from .zbuffer import FAR as _FAR
from .zbuffer import drain_depth8, row_min8, splat_min4x4, store_fence

if TYPE_CHECKING:
    import trimesh

    from .volume import TSDFVolume

__all__ = [
    "BLOCK_POINTS",
    "DEFAULT_SPACING",
    "MAX_SPLAT_PIXELS",
    "SplatModel",
    "clip_roi",
    "raycast_depth",
    "render_depth",
    "render_inliers",
    "render_scores",
]

logger = logging.getLogger(__name__)

DEFAULT_SPACING = 0.003
"""Target point spacing of a :class:`SplatModel` built from a volume, metres.

An object about 0.7 m from a camera with ``fx`` near 460 px sees 1.5 mm per
pixel, so 3 mm (three 1 mm voxels) is two pixels and a splat seen face on covers
3 x 3 pixels there (its disc has a radius of 0.71 spacings). A 20 cm box
(0.11 m² of surface) keeps about 12k points, half of which face any camera.
Finer spacing costs time roughly in proportion to the number of points and adds
little to a depth likelihood at that distance. Coarser spacing is hardly faster
(4 mm: 8.8k points for the benchmark's fused box, about 10 % faster, as more
splats exceed 4 x 4 pixels) and widens the silhouette, by up to a disc radius.
"""

MAX_SPLAT_PIXELS = 16
"""Largest splat side in pixels, so that a pose very close to the camera stays cheap
(closer than about 0.1 m at the default spacing such splats can leave gaps)."""

_NEIGHBOUR_RANK = 4  # a splat's radius is the distance to its 4th nearest neighbour ...
_COVER = math.sqrt(0.5)  # ... times this: discs of radius p / sqrt(2) cover a square grid p
_RADIUS_CLIP = (0.5, 1.5)  # radii are kept within these multiples of the spacing
# float32 constants, so that the numba kernels stay in single precision
_MIN_DEPTH = np.float32(1e-3)  # points nearer than 1 mm to the optical centre are skipped
_MAX_SLOPE = np.float32(6.0)  # tangent-plane slope cap, pixel sizes per pixel (80 deg)
_MIN_FORESHORTENING = np.float32(0.05)  # floor of 1 - n_x^2 (a splat side >= 0.22 of its disc)
_EMPTY = np.float32(5e8)  # a z-buffer value above this is empty (splat lanes beyond a splat's
# width carry _FAR plus a small slope, so they never win the min and never read as depth)
# Fast-math flags of the splatting kernels: no reassociation, contraction or
# approximate reciprocals, so that the vectorised loops and their scalar remainders
# round alike and a pose renders the same whatever its place in a batch.
_EXACT = {"nnan", "ninf", "nsz"}
_PAD = 8  # scratch image slack after three extra rows: every splat of up to 4 x 4 pixels
# is written as four rows of four lanes, and a wider row eight lanes at a time
_FIELDS = 8  # splat list fields: start, n_c, n_r (at most 4), z0, g_c, g_r, n_c, n_r (one
# array, field-major)
_SMALL = np.float32(4.0)  # splats up to 4 x 4 pixels take the branch-free path

BLOCK_POINTS = 128
"""Most points per block of a :class:`SplatModel` (the unit of back-face culling)."""

_RUN_POINTS = 1024  # most points set up and drawn in one go (consecutive blocks
# that face the camera): their splat list (32 kB) stays in the first-level cache

_COHERENT = np.float32(0.5)  # blocks with normals within this of their mean (about 29 deg)
# are also culled by their mean normal (see _facing_blocks)
_NORMAL_BINS = 8  # per cube-map face and axis: 6 x 8 x 8 normal bins, cones of about 10 deg
_MAX_PIXELS = 1 << 24  # a splat's flat pixel index is kept in float32, exact below 2^24


# --------------------------------------------------------------------- model
@dataclass(frozen=True)
class SplatModel:
    """Oriented surface points of an object, ready to be splatted.

    Build one with :meth:`from_volume`, :meth:`from_points` or :meth:`from_mesh`
    rather than directly, so that the points are downsampled to ``spacing``.

    Attributes
    ----------
    points : (n, 3) float32
        Surface points, object frame, metres.
    normals : (n, 3) float32
        Unit outward normals, object frame (a zero normal is never culled).
    spacing : float
        Nominal distance between neighbouring points, metres.
    radii : (n,) float32
        Radius of each point's disc, metres. Defaults to ``1 / sqrt(2)`` times the
        distance to the point's 4th nearest neighbour, clipped to
        ``[0.5, 1.5] * spacing``: on a square grid of pitch ``p`` (the neighbour
        distance) discs of radius ``p / sqrt(2)`` cover the surface, whatever the
        grid's orientation in the image, and the radius grows where the
        downsampling left gaps, so that the splats close them.
    """

    points: np.ndarray
    normals: np.ndarray
    spacing: float
    radii: np.ndarray | None = None
    _soa: np.ndarray = field(init=False, repr=False, compare=False)
    _starts: np.ndarray = field(init=False, repr=False, compare=False)
    _cones: np.ndarray = field(init=False, repr=False, compare=False)
    _sphere: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        points = np.ascontiguousarray(self.points, dtype=np.float32)
        normals = np.ascontiguousarray(self.normals, dtype=np.float32)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must have shape (n, 3), got {points.shape}")
        if normals.shape != points.shape:
            raise ValueError(
                f"normals must have the shape of points {points.shape}, got {normals.shape}"
            )
        if not (np.all(np.isfinite(points)) and np.all(np.isfinite(normals))):
            raise ValueError("points and normals must be finite")
        if not (math.isfinite(self.spacing) and self.spacing > 0):
            raise ValueError(f"spacing must be positive, got {self.spacing}")
        if self.radii is None:
            radii = _neighbour_radii(points, float(self.spacing))
        else:
            radii = np.ascontiguousarray(self.radii, dtype=np.float32)
            if radii.shape != (len(points),) or not np.all(radii > 0):
                raise ValueError(
                    f"radii must be {len(points)} positive values, got shape {radii.shape}"
                )
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "normals", normals)
        object.__setattr__(self, "spacing", float(self.spacing))
        object.__setattr__(self, "radii", radii)
        soa, starts, cones = _pack_blocks(points, normals, radii)
        object.__setattr__(self, "_soa", soa)
        object.__setattr__(self, "_starts", starts)
        object.__setattr__(self, "_cones", cones)
        object.__setattr__(self, "_sphere", _bounding_sphere(points, radii))

    # ------------------------------------------------------------ builders
    @classmethod
    def from_volume(cls, volume: TSDFVolume, spacing: float | None = None) -> SplatModel:
        """Surface S of a TSDF volume as a splat model (numpy).

        Parameters
        ----------
        volume : TSDFVolume
            Its :meth:`~TSDFVolume.surface_points` (object frame) are used.
        spacing : float, optional
            Point spacing in metres. Default: :data:`DEFAULT_SPACING` rounded down
            to a whole number of voxels (at least one), so that flat faces along the
            object axes downsample to a regular grid (3 mm at 1 mm voxels, 2 mm at
            2 mm voxels).

        Returns
        -------
        SplatModel
            Possibly empty if the volume has no observed surface yet; rendering an
            empty model raises ``ValueError``.
        """
        if spacing is None:
            voxel = float(volume.voxel_size)
            spacing = voxel * max(1, math.floor(DEFAULT_SPACING / voxel + 1e-6))
        points, normals, _ = volume.surface_points()
        return cls.from_points(points, normals, spacing, grid_origin=volume.origin)

    @classmethod
    def from_points(
        cls,
        points: np.ndarray,
        normals: np.ndarray,
        spacing: float,
        grid_origin: np.ndarray | None = None,
    ) -> SplatModel:
        """Downsample oriented points to about one per ``spacing`` (numpy).

        Parameters
        ----------
        points : (n, 3) float
            Surface points, object frame, metres; should be at least as dense as
            ``spacing``.
        normals : (n, 3) float
            Outward normals of the points (normalised here).
        spacing : float
            Edge of the downsampling grid cells, metres.
        grid_origin : (3,) float, optional
            A cell centre of the downsampling grid (object frame); default the
            points' minimum corner. :meth:`from_volume` passes the voxel grid's
            origin: with a spacing of whole voxels the cell centres are voxel
            centres, where the surface points of flat faces lie, so that such faces
            keep a regular grid of points.

        Returns
        -------
        SplatModel
            For every occupied grid cell and normal class (the normal's dominant
            signed axis), the point nearest to the cell centre, with its own normal,
            so that every kept point lies on the surface and a cell across a sharp
            edge keeps a point of each face.
        """
        points = np.asarray(points, dtype=np.float64)
        normals = np.asarray(normals, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must have shape (n, 3), got {points.shape}")
        if normals.shape != points.shape:
            raise ValueError(
                f"normals must have the shape of points {points.shape}, got {normals.shape}"
            )
        if not (np.isfinite(spacing) and spacing > 0):
            raise ValueError(f"spacing must be positive, got {spacing}")
        if grid_origin is not None:
            anchor = np.asarray(grid_origin, dtype=np.float64)
        else:
            anchor = points.min(axis=0) if len(points) else np.zeros(3)
        keep = _grid_downsample(points, normals, float(spacing), anchor)
        norm = np.linalg.norm(normals[keep], axis=1, keepdims=True)
        unit = np.divide(normals[keep], norm, out=np.zeros((len(keep), 3)), where=norm > 0)
        logger.debug("splat model: %d of %d points at %.4g m", len(keep), len(points), spacing)
        return cls(points[keep], unit, float(spacing))

    @classmethod
    def from_mesh(
        cls, mesh: trimesh.Trimesh, spacing: float = DEFAULT_SPACING, seed: int = 0
    ) -> SplatModel:
        """Sample a triangle mesh's surface into a splat model (numpy / trimesh).

        Parameters
        ----------
        mesh : trimesh.Trimesh
            Mesh in the object frame, metres, with outward face normals.
        spacing : float
            Point spacing, metres.
        seed : int
            Seed of the surface sampling, for reproducible models.

        Returns
        -------
        SplatModel
            About sixteen random samples per ``spacing``-sized square of surface are
            drawn and then downsampled with :meth:`from_points`.
        """
        import trimesh

        if not (np.isfinite(spacing) and spacing > 0):
            raise ValueError(f"spacing must be positive, got {spacing}")
        count = max(1, int(math.ceil(16.0 * float(mesh.area) / spacing**2)))
        points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
        return cls.from_points(points, mesh.face_normals[faces], spacing)

    # ---------------------------------------------------------- properties
    @property
    def _kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(soa, starts, cones, sphere)``: what the splatting kernels read."""
        return self._soa, self._starts, self._cones, self._sphere

    @property
    def n_points(self) -> int:
        """Number of surface points."""
        return int(len(self.points))


def _neighbour_radii(points: np.ndarray, spacing: float) -> np.ndarray:
    """``1 / sqrt(2)`` times the distance to each point's 4th nearest neighbour, clipped."""
    lo, hi = _RADIUS_CLIP[0] * spacing, _RADIUS_CLIP[1] * spacing
    if len(points) <= _NEIGHBOUR_RANK:
        return np.full(len(points), _COVER * spacing, dtype=np.float32)
    dist, _ = cKDTree(points).query(points, k=_NEIGHBOUR_RANK + 1)
    return np.clip(_COVER * dist[:, _NEIGHBOUR_RANK], lo, hi).astype(np.float32)


def _pack_blocks(
    points: np.ndarray, normals: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sort the points into blocks of similar normals for the renderer (numpy).

    Returns
    -------
    soa : (8, n) float32
        Rows ``px, py, pz, nx, ny, nz, n . p, radius`` of the points in block order.
    starts : (n_blocks + 1,) int64
        Block ``k`` holds columns ``starts[k]:starts[k + 1]`` of ``soa``.
    cones : (8, n_blocks) float32
        Rows ``(a (3), delta, d_min, c (3))``, one column per block: every normal
        ``n`` of the block has ``|n - a| <= delta`` and every point ``n . p >=
        d_min``, so that ``n . (e - p) <= a . e + delta |e| - d_min`` for any
        optical centre ``e``: when the right side is negative the whole block
        faces away. ``a`` is the block's mean normal and ``c`` its centroid. Points
        with a zero normal get their own blocks, which are never culled.
    """
    n = len(points)
    p64, n64 = points.astype(np.float64), normals.astype(np.float64)
    idx = np.arange(n)
    absn = np.abs(n64)
    axis = np.argmax(absn, axis=1)
    face = 2 * axis + (n64[idx, axis] > 0)
    major = np.maximum(absn[idx, axis], 1e-12)
    cells = []
    for offset in (1, 2):  # cube-map coordinates of the two other axes, in [-1, 1]
        coord = n64[idx, (axis + offset) % 3] / major
        cells.append(
            np.clip(((coord + 1.0) * 0.5 * _NORMAL_BINS).astype(np.int64), 0, _NORMAL_BINS - 1)
        )
    key = (face * _NORMAL_BINS + cells[0]) * _NORMAL_BINS + cells[1]
    key[~np.any(n64 != 0.0, axis=1)] = 6 * _NORMAL_BINS**2
    order = np.lexsort((p64[:, 2], p64[:, 1], p64[:, 0], key))
    key = key[order]
    new_bin = np.flatnonzero(np.diff(key)) + 1
    bin_starts = np.concatenate([[0], new_bin, [n]]) if n else np.zeros(1, np.int64)
    starts = [0]
    for lo, hi in zip(bin_starts[:-1], bin_starts[1:], strict=True):
        starts.extend(range(int(lo) + BLOCK_POINTS, int(hi), BLOCK_POINTS))
        starts.append(int(hi))
    starts = np.unique(np.asarray(starts, dtype=np.int64))
    p64, n64 = p64[order], n64[order]
    soa = np.empty((8, n), dtype=np.float32)
    soa[0:3] = p64.T
    soa[3:6] = n64.T
    d = np.einsum("ij,ij->i", p64, n64)
    soa[6] = d
    soa[7] = radii[order]
    cones = np.zeros((len(starts) - 1, 8), dtype=np.float32)
    for k, (lo, hi) in enumerate(zip(starts[:-1], starts[1:], strict=True)):
        mean = n64[lo:hi].mean(axis=0)
        norm = np.linalg.norm(mean)
        a = mean / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])
        delta = np.linalg.norm(n64[lo:hi] - a, axis=1).max()
        d_min = d[lo:hi].min()
        # Margins for float32 rounding in the kernel: a block is culled only when it
        # faces away by more than about 10 micrometres.
        cones[k, :5] = (*a, delta * (1.0 + 1e-4) + 1e-6, d_min - 1e-5 * (1.0 + abs(d_min)))
        cones[k, 5:] = p64[lo:hi].mean(axis=0)
    return soa, starts, np.ascontiguousarray(cones.T)


def _bounding_sphere(points: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Centre and radius ``(4,) float32`` of a sphere around all splats."""
    if len(points) == 0:
        return np.zeros(4, dtype=np.float32)
    p = points.astype(np.float64)
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    radius = float(np.linalg.norm(p - centre, axis=1).max() + radii.max())
    return np.append(centre, radius).astype(np.float32)


def _grid_downsample(
    points: np.ndarray, normals: np.ndarray, spacing: float, anchor: np.ndarray
) -> np.ndarray:
    """Indices of one point per (grid cell, normal class): the one nearest to the cell centre.

    Cells are centred on ``anchor + spacing * k``. The normal class is the normal's
    dominant signed axis (six classes), so that a cell across a sharp edge keeps a
    point of each face: otherwise the face seen by the camera could lose its last
    row of points to the face turned away. The indices come sorted by normal class,
    then cell.
    """
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    scaled = (points - anchor) / spacing
    cells = np.floor(scaled + 0.5).astype(np.int64)
    axis = np.argmax(np.abs(normals), axis=1)
    side = normals[np.arange(len(normals)), axis] > 0
    # One int64 key per (normal class, cell), ordered as the tuples are.
    c = cells - cells.min(axis=0)
    dims = c.max(axis=0) + 1
    keys = (((2 * axis + side) * dims[0] + c[:, 0]) * dims[1] + c[:, 1]) * dims[2] + c[:, 2]
    _, inverse = np.unique(keys, return_inverse=True)
    dist = np.linalg.norm(scaled - cells, axis=1)
    order = np.lexsort((np.arange(len(points)), dist, inverse))
    first = np.ones(len(order), dtype=bool)
    first[1:] = inverse[order[1:]] != inverse[order[:-1]]
    return order[first]  # groups in key order


# ---------------------------------------------------------------- validation
def clip_roi(camera: CameraModel, roi: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """The part ``(x0, y0, w, h)`` of an RoI that lies inside the camera's image (Python).

    Raises
    ------
    ValueError
        If ``roi`` is not four integers with positive ``w, h``, or it does not
        overlap the image.
    """
    x0, y0, w, h = _check_roi(roi)
    cx0, cy0 = max(x0, 0), max(y0, 0)
    cx1, cy1 = min(x0 + w, camera.width), min(y0 + h, camera.height)
    if cx1 <= cx0 or cy1 <= cy0:
        raise ValueError(
            f"roi {(x0, y0, w, h)} (x0, y0, w, h) does not overlap the "
            f"{camera.width} x {camera.height} image"
        )
    return cx0, cy0, cx1 - cx0, cy1 - cy0


def _check_roi(roi: object) -> tuple[int, int, int, int]:
    values = np.asarray(roi)
    if values.shape != (4,) or values.dtype.kind not in "iu":
        raise ValueError(f"roi must be four integers (x0, y0, w, h), got {roi!r}")
    x0, y0, w, h = (int(v) for v in values)
    if w <= 0 or h <= 0:
        raise ValueError(f"roi width and height must be positive, got w={w}, h={h}")
    return x0, y0, w, h


def _check_poses(Ts_cam_obj: object, dtype: type) -> np.ndarray:
    """``Ts_cam_obj`` as a contiguous ``(P, 4, 4)`` array of ``dtype``; one (4, 4) -> P = 1."""
    Ts = np.asarray(Ts_cam_obj)
    if Ts.shape == (4, 4):
        Ts = Ts[None]
    if Ts.ndim != 3 or Ts.shape[1:] != (4, 4):
        raise ValueError(f"Ts_cam_obj must have shape (P, 4, 4) or (4, 4), got {Ts.shape}")
    Ts = np.ascontiguousarray(Ts, dtype=dtype)
    if not np.all(np.isfinite(Ts)):
        raise ValueError("Ts_cam_obj must be finite")
    return Ts


def _prepare(Ts_cam_obj: object, camera: object, roi: object, dtype: type):
    """Validate the shared arguments.

    Returns the camera, the poses ``(P, 4, 4)``, the RoI and the output pixels
    that lie in the image as ``(col_lo, col_hi, row_lo, row_hi)``.
    """
    if not isinstance(camera, CameraModel):
        raise TypeError(f"camera must be a CameraModel, got {type(camera).__name__}")
    Ts = _check_poses(Ts_cam_obj, dtype)
    x0, y0, w, h = _check_roi(roi)
    cx0, cy0, cw, ch = clip_roi(camera, (x0, y0, w, h))
    bounds = (cx0 - x0, cx0 - x0 + cw, cy0 - y0, cy0 - y0 + ch)
    return camera, Ts, (x0, y0, w, h), bounds


# ------------------------------------------------------------------ splatting
def render_depth(
    model: SplatModel,
    Ts_cam_obj: np.ndarray,
    camera: CameraModel,
    roi: tuple[int, int, int, int],
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Splat a model for many poses into an RoI: the fast path (numba, parallel over poses).

    A point is drawn if it faces the camera (``normal . (eye - point) >= 0``) and is
    at least 1 mm in front of it. It covers the ``n_c x n_r`` pixels nearest to its
    projection, ``n_c = ceil(2 fx radius sqrt(1 - n_x^2) / z)`` columns and
    ``n_r = ceil(2 fy radius sqrt(1 - n_y^2) / z)`` rows for the camera-frame
    normal ``n`` (the box around its disc's image; at most
    :data:`MAX_SPLAT_PIXELS`), with depths from the disc's plane (slope capped at
    about 80 degrees); the nearest depth wins. Near the limb of a curved surface
    and on faces seen at grazing angles the depth is the least accurate (a few mm
    at 0.7 m).

    Parameters
    ----------
    model : SplatModel
        Object-frame points, normals and splat radii.
    Ts_cam_obj : (P, 4, 4) or (4, 4) float
        Poses of the object in the camera frame. Computed in float32; the rotation
        blocks are assumed orthonormal (not checked, for speed).
    camera : CameraModel
        Full-image intrinsics.
    roi : (x0, y0, w, h) int
        Window of the full image; see the module docstring for clipping.
    out : (P, h, w) float32 C-contiguous, optional
        Buffer to render into (overwritten). Reusing one from call to call saves
        the allocation and the first touch of its pages, which for hundreds of
        poses costs about half as much again as the render itself (625 x 160 x
        160 floats are 64 MB).

    Returns
    -------
    (P, h, w) float32
        Depth along the optical axis, metres; 0 where nothing was rendered.

    Raises
    ------
    ValueError
        On a wrong pose shape, an RoI outside the image, an empty model or a
        wrong ``out`` buffer.
    """
    camera, Ts, (x0, y0, w, h), intrinsics, window = _prepare_splats(model, Ts_cam_obj, camera, roi)
    shape = (len(Ts), h, w)
    if out is None:
        out = np.empty(shape, dtype=np.float32)
    elif (
        not isinstance(out, np.ndarray)
        or out.shape != shape
        or out.dtype != np.float32
        or not out.flags.c_contiguous
    ):
        raise ValueError(
            f"out must be a C-contiguous float32 array of shape {shape}, "
            f"got {getattr(out, 'dtype', type(out))} {getattr(out, 'shape', '')}"
        )
    if len(Ts) == 0:
        return out
    n_chunks = min(len(Ts), numba.get_num_threads())
    _splat_poses(
        *model._kernel_arrays,
        Ts,
        intrinsics,
        window,
        out,
        n_chunks,
    )
    return out


def render_inliers(
    model: SplatModel,
    Ts_cam_obj: np.ndarray,
    camera: CameraModel,
    roi: tuple[int, int, int, int],
    observed: np.ndarray,
    threshold: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel inliers of many poses against an observed depth, without keeping the renders.

    Renders exactly as :func:`render_depth` and counts, per pose, the RoI pixels
    where both the rendering and ``observed`` have depth and the two differ by
    less than ``threshold``: the particle filter's weights. The depth images stay
    in a per-thread scratch buffer and are never written out, which saves the
    ``P x h x w`` output and a second pass over it.

    Parameters
    ----------
    model, Ts_cam_obj, camera, roi
        As for :func:`render_depth`.
    observed : (h, w) float
        Observed depth in the RoI, metres, 0 where there is none (or where the
        pixel does not belong to the object).
    threshold : float
        Inlier threshold on ``|rendered - observed|``, metres (> 0).

    Returns
    -------
    inliers : (P,) int64
        Pixels rendered and observed that agree within ``threshold``.
    drawn : (P,) int64
        Pixels rendered inside the bounding box of the observed pixels (only
        those can be inliers, so only that box is rendered and scored).

    Raises
    ------
    ValueError
        As :func:`render_depth`, or on an ``observed`` of the wrong shape or a
        non-positive threshold.
    """
    camera, Ts, (x0, y0, w, h), intrinsics, window = _prepare_splats(model, Ts_cam_obj, camera, roi)
    observed = np.ascontiguousarray(observed, dtype=np.float32)
    if observed.shape != (h, w):
        raise ValueError(f"observed must have the RoI's shape {(h, w)}, got {observed.shape}")
    if not (math.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be a positive number of metres, got {threshold}")
    inliers = np.zeros(len(Ts), dtype=np.int64)
    drawn = np.zeros(len(Ts), dtype=np.int64)
    observed = np.where(np.isfinite(observed) & (observed > 0), observed, 0.0)
    rows = np.flatnonzero(observed.any(axis=1))
    cols = np.flatnonzero(observed.any(axis=0))
    if len(Ts) == 0 or len(rows) == 0:
        return inliers, drawn
    # Splats outside the observed pixels' box can neither be inliers nor hide one.
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    box = np.array([x0 + c0, y0 + r0, c1 - c0, r1 - r0])
    try:
        _, _, _, _, window = _prepare_splats(model, Ts, camera, box)
    except ValueError:  # the observed pixels all lie outside the image
        return inliers, drawn
    n_chunks = min(len(Ts), numba.get_num_threads())
    crop = np.ascontiguousarray(observed[r0:r1, c0:c1], dtype=np.float32)
    _splat_counts(
        *model._kernel_arrays,
        Ts,
        intrinsics,
        window,
        crop,
        crop,
        np.float32(threshold),
        np.float32(np.inf),
        inliers,
        drawn,
        np.zeros(len(Ts), dtype=np.int64),
        n_chunks,
    )
    return inliers, drawn


def render_scores(
    model: SplatModel,
    Ts_cam_obj: np.ndarray,
    camera: CameraModel,
    roi: tuple[int, int, int, int],
    observed: np.ndarray,
    scene: np.ndarray,
    threshold: float,
    margin: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Inliers and see-through pixels of many poses in a whole RoI.

    Renders as :func:`render_depth` and counts, per pose, the inliers of
    :func:`render_inliers` (rendered and ``observed`` within ``threshold``) and the
    rendered pixels that lie more than ``margin`` in front of ``scene``, the depth
    the camera saw there whatever it belongs to: a model drawn where the camera
    saw through to the table or the floor cannot be there. Unlike
    :func:`render_inliers`, every pixel of the RoI is rendered and scored.

    Parameters
    ----------
    model, Ts_cam_obj, camera, roi
        As for :func:`render_depth`.
    observed : (h, w) float
        The object's observed depth in the RoI, metres, 0 elsewhere.
    scene : (h, w) float
        All the observed depth in the RoI (the object's and the rest), metres,
        0 where there is none.
    threshold : float
        Inlier threshold on ``|rendered - observed|``, metres (> 0).
    margin : float
        How far in front of ``scene`` a rendered pixel must be to count as seen
        through, metres (>= 0).

    Returns
    -------
    inliers : (P,) int64
    through : (P,) int64
        Rendered pixels more than ``margin`` in front of ``scene``.

    Raises
    ------
    ValueError
        As :func:`render_inliers`, or on a ``scene`` of the wrong shape or a
        negative margin.
    """
    camera, Ts, (x0, y0, w, h), intrinsics, window = _prepare_splats(model, Ts_cam_obj, camera, roi)
    arrays = []
    for name, a in (("observed", observed), ("scene", scene)):
        a = np.ascontiguousarray(a, dtype=np.float32)
        if a.shape != (h, w):
            raise ValueError(f"{name} must have the RoI's shape {(h, w)}, got {a.shape}")
        arrays.append(np.ascontiguousarray(np.where(np.isfinite(a) & (a > 0), a, 0.0), np.float32))
    if not (math.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be a positive number of metres, got {threshold}")
    if not (math.isfinite(margin) and margin >= 0):
        raise ValueError(f"margin must be a non-negative number of metres, got {margin}")
    inliers = np.zeros(len(Ts), dtype=np.int64)
    through = np.zeros(len(Ts), dtype=np.int64)
    if len(Ts) == 0:
        return inliers, through
    n_chunks = min(len(Ts), numba.get_num_threads())
    _splat_counts(
        *model._kernel_arrays,
        Ts,
        intrinsics,
        window,
        arrays[0],
        arrays[1],
        np.float32(threshold),
        np.float32(margin),
        inliers,
        np.zeros(len(Ts), dtype=np.int64),
        through,
        n_chunks,
    )
    return inliers, through


def _prepare_splats(model, Ts_cam_obj, camera, roi):
    """Shared validation of :func:`render_depth` and :func:`render_inliers`.

    Returns the camera, the float32 poses, the RoI, ``(fx, fy, cx, cy)`` float32
    and the window ``(c_lo, c_hi, r_lo, r_hi, x0, y0)`` int64: the in-image part
    of the RoI in full-image pixels and the RoI origin. Splats are placed in
    full-image pixels and shifted by whole pixels, so that a crop renders exactly
    the pixels of the full image.
    """
    if not isinstance(model, SplatModel):
        raise TypeError(f"model must be a SplatModel, got {type(model).__name__}")
    if model.n_points == 0:
        raise ValueError("model has no surface points")
    camera, Ts, (x0, y0, w, h), bounds = _prepare(Ts_cam_obj, camera, roi, np.float32)
    if w * h >= _MAX_PIXELS:
        raise ValueError(
            f"roi of {w} x {h} pixels is too large for the splat renderer "
            f"(at most {_MAX_PIXELS - 1} pixels); render it in tiles"
        )
    intrinsics = np.array([camera.fx, camera.fy, camera.cx, camera.cy], np.float32)
    c_lo, c_hi, r_lo, r_hi = bounds
    window = np.array([c_lo + x0, c_hi + x0, r_lo + y0, r_hi + y0, x0, y0], np.int64)
    return camera, Ts, (x0, y0, w, h), intrinsics, window


@njit(fastmath=_EXACT, error_model="numpy", cache=True)
def _scratch(starts, h, w):
    """One thread's scratch: an empty ``h x w`` image (plus slack), the splat list of
    the largest run of blocks and a flag per block.
    """
    n_block = _RUN_POINTS
    for k in range(starts.shape[0] - 1):
        n_block = max(n_block, starts[k + 1] - starts[k])
    buf = np.full(h * w + 3 * w + _PAD, _FAR, np.float32)
    splats = np.empty(_FIELDS * n_block, np.float32)
    return buf, splats, np.empty(starts.shape[0] - 1, np.float32)


@njit(parallel=True, fastmath=_EXACT, error_model="numpy", cache=True)
def _splat_poses(soa, starts, cones, sphere, Ts, intr, window, out, n_chunks):
    """Render every pose into ``out[p]`` (numba, prange over contiguous chunks of poses).

    Each chunk owns its scratch image and splat lists, so that nothing is shared
    between threads and nothing is allocated per pose.
    """
    n_poses, h, w = out.shape
    for chunk in prange(n_chunks):
        buf, splats, flags = _scratch(starts, h, w)
        for p in range(chunk * n_poses // n_chunks, (chunk + 1) * n_poses // n_chunks):
            _render_pose(soa, starts, cones, sphere, Ts[p], intr, window, w, buf, splats, flags)
            _drain_depth(buf, out[p].reshape(h * w))
        store_fence()


@njit(fastmath=_EXACT, error_model="numpy", cache=True)
def _drain_depth(buf, flat):
    """``flat[q] = buf[q]`` where a pixel was drawn, else 0, and the scratch image
    ``buf`` cleared, for the whole image (numba).

    One pass over the whole image, eight pixels at a time
    (:func:`~.zbuffer.drain_depth8`), the output stored with a non-temporal
    hint: hundreds of poses' images are far larger than the caches, and ordinary
    stores of them evict the model and the scratch image, which made writing the
    output cost a quarter of the render. A buffer that is not 4-byte aligned is
    written plainly.
    """
    n = flat.size
    zero = np.float32(0.0)
    address = flat.ctypes.data
    head = min(((32 - address % 32) % 32) // 4, n) if address % 4 == 0 else n
    for q in range(head):  # up to the first 32-byte boundary
        d = buf[q]
        flat[q] = d if d < _EMPTY else zero
        buf[q] = _FAR
    n8 = (n - head) // 8
    for k in range(n8):
        q = numba.uint64(head + 8 * k)
        drain_depth8(flat, q, buf, q, _EMPTY)
    for q in range(head + 8 * n8, n):
        d = buf[q]
        flat[q] = d if d < _EMPTY else zero
        buf[q] = _FAR


@njit(parallel=True, fastmath=_EXACT, error_model="numpy", cache=True)
def _splat_counts(
    soa,
    starts,
    cones,
    sphere,
    Ts,
    intr,
    window,
    observed,
    scene,
    threshold,
    margin,
    inliers,
    drawn,
    through,
    n_chunks,
):
    """Inlier, drawn and see-through pixel counts of every pose (numba, prange over
    chunks of poses); ``margin = inf`` counts no see-through pixel.
    """
    n_poses = Ts.shape[0]
    h, w = observed.shape
    obs = observed.reshape(h * w)
    seen = scene.reshape(h * w)
    for chunk in prange(n_chunks):
        buf, splats, flags = _scratch(starts, h, w)
        for p in range(chunk * n_poses // n_chunks, (chunk + 1) * n_poses // n_chunks):
            _render_pose(soa, starts, cones, sphere, Ts[p], intr, window, w, buf, splats, flags)
            # Score and empty the whole image in one branch-free pass with unsigned
            # indices, so that the loop vectorises.
            n_in, n_drawn, n_through = 0, 0, 0
            for k in range(h * w):
                q = numba.uint64(k)
                d, o, a = buf[q], obs[q], seen[q]
                hit = d < _EMPTY
                n_drawn += hit
                n_in += hit & (o > 0) & (abs(d - o) < threshold)
                n_through += hit & (a > 0) & (d < a - margin)
                buf[q] = _FAR
            inliers[p] = n_in
            drawn[p] = n_drawn
            through[p] = n_through


@njit(fastmath=_EXACT, error_model="numpy", cache=True, inline="always")
def _pose_terms(T):
    """The rotation and translation entries of ``T`` and the optical centre in the object frame."""
    r00, r01, r02, t0 = T[0, 0], T[0, 1], T[0, 2], T[0, 3]
    r10, r11, r12, t1 = T[1, 0], T[1, 1], T[1, 2], T[1, 3]
    r20, r21, r22, t2 = T[2, 0], T[2, 1], T[2, 2], T[2, 3]
    ex = -(r00 * t0 + r10 * t1 + r20 * t2)  # -R^T t
    ey = -(r01 * t0 + r11 * t1 + r21 * t2)
    ez = -(r02 * t0 + r12 * t1 + r22 * t2)
    return r00, r01, r02, t0, r10, r11, r12, t1, r20, r21, r22, t2, ex, ey, ez


@njit(fastmath=_EXACT, error_model="numpy", cache=True)
def _render_pose(soa, starts, cones, sphere, T, intr, window, w, buf, splats, flags):
    """Z-buffer one pose ``T (4, 4) float32`` into the scratch image ``buf`` (numba).

    ``buf`` holds ``h * w`` pixels (plus slack) of the RoI, row-major, and must be
    empty (:data:`_FAR`) on entry; pixels still above :data:`_EMPTY` afterwards
    are empty. The caller empties it again after use, in the pass that reads it
    (:func:`_drain_depth`, the scoring in :func:`_splat_counts`): tracking the
    range each pose drew into, to clear only that, cost more in the setup loop
    than it saved.
    """
    if not _sphere_visible(sphere, T, intr, window):
        return
    terms = _pose_terms(T)
    ex, ey, ez = terms[12], terms[13], terms[14]
    # Consecutive blocks that face the camera are set up and drawn as one run of
    # up to _RUN_POINTS points: a call per block costs about as much as 30 points.
    cap = splats.size // _FIELDS
    s, e = 0, 0
    n_blocks = cones.shape[1]
    _facing_blocks(cones, ex, ey, ez, flags)
    for k in range(n_blocks + 1):
        kept = k < n_blocks and flags[k] > 0
        if kept and starts[k] == e and starts[k + 1] - s <= cap:
            e = starts[k + 1]  # extend the run
            continue
        if e > s:
            big = _setup_splats(soa, s, e, T, intr, window, w, splats)
            _rasterise(e - s, big, w, splats, buf)
        s, e = (starts[k], starts[k + 1]) if kept else (0, 0)


@njit(fastmath=_EXACT, error_model="numpy", cache=True)
def _facing_blocks(cones, ex, ey, ez, flags):
    """``flags[k] = 1`` where block ``k`` may face the optical centre ``e``, else 0 (numba).

    A block is culled when its cone bound shows that every point faces away, and,
    if its normals are coherent (within :data:`_COHERENT` of their mean), when its
    mean normal faces away from the ray to its centroid: a better estimate of the
    surface's orientation than each point's own normal, which drops the few
    points near a face's silhouette that noise turned towards the camera. One
    branch-free loop over the field-major ``cones (8, n_blocks)``, vectorised.
    """
    e_norm = math.sqrt(ex * ex + ey * ey + ez * ez)
    rows = cones.reshape(cones.size)
    n = numba.uint64(cones.shape[1])
    zero = np.float32(0.0)
    for j in range(cones.shape[1]):
        k = numba.uint64(j)
        ax, ay, az = rows[k], rows[n + k], rows[n + n + k]
        delta, d_min = rows[3 * n + k], rows[4 * n + k]
        dx, dy, dz = ex - rows[5 * n + k], ey - rows[6 * n + k], ez - rows[7 * n + k]
        front = ax * ex + ay * ey + az * ez + delta * e_norm - d_min >= zero
        toward = ax * dx + ay * dy + az * dz >= zero
        flags[k] = np.float32(1.0) if front & ((delta >= _COHERENT) | toward) else zero


@njit(fastmath=_EXACT, error_model="numpy", cache=True)
def _sphere_visible(sphere, T, intr, window):
    """Whether the model's bounding sphere can reach the RoI for pose ``T`` (numba)."""
    cx_o, cy_o, cz_o, rad = sphere[0], sphere[1], sphere[2], sphere[3]
    x = T[0, 0] * cx_o + T[0, 1] * cy_o + T[0, 2] * cz_o + T[0, 3]
    y = T[1, 0] * cx_o + T[1, 1] * cy_o + T[1, 2] * cz_o + T[1, 3]
    z = T[2, 0] * cx_o + T[2, 1] * cy_o + T[2, 2] * cz_o + T[2, 3]
    z_far = z + rad
    if z_far < _MIN_DEPTH:
        return False  # wholly behind the camera
    z_near = z - rad
    if z_near <= _MIN_DEPTH:
        return True  # straddles the camera plane: no cheap bound
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    # Image extent of the box around the sphere (x / z is monotonic in z).
    x_lo, x_hi, y_lo, y_hi = x - rad, x + rad, y - rad, y + rad
    u_lo = fx * x_lo / (z_near if x_lo < 0 else z_far) + cx
    u_hi = fx * x_hi / (z_far if x_hi < 0 else z_near) + cx
    v_lo = fy * y_lo / (z_near if y_lo < 0 else z_far) + cy
    v_hi = fy * y_hi / (z_far if y_hi < 0 else z_near) + cy
    return u_hi > window[0] - 1 and u_lo < window[1] and v_hi > window[2] - 1 and v_lo < window[3]


@njit(fastmath=_EXACT, error_model="numpy", cache=True)
def _setup_splats(soa, s, e, T, intr, window, w, splats):
    """Project, cull and clip points ``s:e`` for pose ``T`` (numba; branch-free, vectorised).

    Splat ``j`` (point ``s + j``) is ``(b, n_c4, n_r4, z0, g_c, g_r, n_c, n_r) =
    splats[j + k * cap]`` for ``k = 0 .. 7`` and ``cap = splats.size // 8``: it
    covers ``n_r`` rows of ``n_c`` pixels from the flat scratch index ``b``, with
    depth ``z0 + g_c * dc + g_r * dr`` at offset ``(dr, dc)``; ``n_c4, n_r4`` are
    its sizes clipped to 4. A splat with nothing to draw has ``b`` and all sizes
    0 and ``z0 =`` :data:`_FAR`, so that the rasteriser can write it like any
    other without a branch. All are float32 (the integers are exact below 2^24).
    One output array, field-major, is what lets the compiler prove the loop safe
    to vectorise without interleaving the fields across vector lanes.

    Projections are not clamped: they stay finite (``z >= 1 mm``), and only a
    drawn splat's corner, inside the window, is ever converted to an integer.

    Returns
    -------
    big : int
        1 if any splat is larger than 4 pixels either way, else 0 (an integer
        reduction: a float one keeps the loop from vectorising).
    """
    r00, r01, r02, t0, r10, r11, r12, t1, r20, r21, r22, t2, ex, ey, ez = _pose_terms(T)
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    col_lo, col_hi = np.float32(window[0]), np.float32(window[1])
    row_lo, row_hi = np.float32(window[2]), np.float32(window[3])
    x0, y0, wf = np.float32(window[4]), np.float32(window[5]), np.float32(w)
    inv_fx, inv_fy = np.float32(1.0) / fx, np.float32(1.0) / fy
    cap_u, cap_v = _MAX_SLOPE * inv_fx, _MAX_SLOPE * inv_fy
    one, half, zero = np.float32(1.0), np.float32(0.5), np.float32(0.0)
    max_side = np.float32(MAX_SPLAT_PIXELS)
    # The rows of ``soa`` read through one flat view with unsigned offsets: numba
    # compiles a signed index with a wraparound test (and a 2-D index with the
    # array's runtime strides), either of which turns the loop's loads into gathers.
    rows = soa.reshape(soa.size)
    n = numba.uint64(soa.shape[1])
    o1 = n
    o2, o3 = o1 + n, o1 + n + n
    o4, o5 = o3 + n, o3 + n + n
    o6, o7 = o5 + n, o5 + n + n
    first = numba.uint64(s)
    f1 = numba.uint64(splats.size // _FIELDS)
    f2, f3 = f1 + f1, f1 + f1 + f1
    f4, f5 = f3 + f1, f3 + f1 + f1
    f6, f7 = f5 + f1, f5 + f1 + f1
    largest = np.int32(0)  # the largest splat side, pixels
    for j in range(e - s):
        i = first + numba.uint64(j)
        px, py, pz = rows[i], rows[o1 + i], rows[o2 + i]
        nx, ny, nz = rows[o3 + i], rows[o4 + i], rows[o5 + i]
        facing = nx * ex + ny * ey + nz * ez - rows[o6 + i]  # n . (eye - p)
        z = r20 * px + r21 * py + r22 * pz + t2
        front = (facing >= zero) & (z >= _MIN_DEPTH)
        # One division gives both 1 / z and z^2 / facing (facing >= 1e-12, so that a
        # zero normal, never culled, still projects correctly).
        facing = max(facing, np.float32(1e-12))
        z = max(z, _MIN_DEPTH)
        inv = one / (z * facing)
        iz = facing * inv
        u = fx * (r00 * px + r01 * py + r02 * pz + t0) * iz + cx
        v = fy * (r10 * px + r11 * py + r12 * pz + t1) * iz + cy
        side = np.float32(2.0) * rows[o7 + i] * iz
        # Bounding box of the splat's disc seen along z: its half-width along image
        # x is radius * sqrt(1 - n_x^2) for the camera-frame normal n, and along y
        # radius * sqrt(1 - n_y^2), so that surfaces seen obliquely stay thin.
        n_x = r00 * nx + r01 * ny + r02 * nz
        n_y = r10 * nx + r11 * ny + r12 * nz
        thin_c = math.sqrt(max(one - n_x * n_x, _MIN_FORESHORTENING))
        thin_r = math.sqrt(max(one - n_y * n_y, _MIN_FORESHORTENING))
        size_c = np.ceil(min(fx * side * thin_c, max_side))
        size_r = np.ceil(min(fy * side * thin_r, max_side))
        c0 = np.floor(u - half * size_c + one)  # round(u - (n_c - 1) / 2)
        r0 = np.floor(v - half * size_r + one)
        c_start, c_stop = max(c0, col_lo), min(c0 + size_c, col_hi)
        r_start, r_stop = max(r0, row_lo), min(r0 + size_r, row_hi)
        n_c, n_r = c_stop - c_start, r_stop - r_start
        drawn = front & (n_c > zero) & (n_r > zero)
        n_c = n_c if drawn else zero
        n_r = n_r if drawn else zero
        b = max((r_start - y0) * wf + (c_start - x0), zero)
        # Tangent plane n_cam . X = n . (p - eye): dz/du = z^2 n_x / (fx * facing).
        k = z * z * z * inv
        g_c = min(max(n_x * k * inv_fx, -cap_u * z), cap_u * z)
        g_r = min(max(n_y * k * inv_fy, -cap_v * z), cap_v * z)
        q = numba.uint64(j)
        b = b if drawn else zero
        splats[q] = b
        splats[f1 + q] = min(n_c, _SMALL)
        splats[f2 + q] = min(n_r, _SMALL)
        splats[f3 + q] = z + g_c * (c_start - u) + g_r * (r_start - v) if drawn else _FAR
        splats[f4 + q] = g_c
        splats[f5 + q] = g_r
        splats[f6 + q] = n_c
        splats[f7 + q] = n_r
        largest = max(largest, np.int32(max(n_c, n_r)))
    return int(largest > 4)


@njit(fastmath=_EXACT, error_model="numpy", cache=True)
def _rasterise(n, big, w, splats, buf):
    """Z-buffer ``n`` splats (from :func:`_setup_splats`) into the flat scratch image (numba).

    Pixel ``(dr, dc)`` of a splat gets ``z0 + dc * g_c + dr * g_r`` (the rows
    summed in float32). Every splat's first 4 x 4 pixels (nearly all splats are
    no larger) are written as four rows of four lanes by
    :func:`~.zbuffer.splat_min4x4`, with no branch on its size or on whether it is
    drawn at all: those branches are unpredictable and cost more than the writes.
    Only when ``big`` a second pass writes the larger splats whole, eight
    lanes at a time (the minimum makes writing a pixel twice harmless). Indices
    are unsigned, so that no negative-index wraparound is compiled in.
    """
    wu = numba.uint64(w)
    f1 = numba.uint64(splats.size // _FIELDS)
    f2, f3 = f1 + f1, f1 + f1 + f1
    f4, f5 = f3 + f1, f3 + f1 + f1
    f6, f7 = f5 + f1, f5 + f1 + f1
    for j in range(n):
        q = numba.uint64(j)
        b = numba.uint64(int(splats[q]))
        z0, g_c, g_r = splats[f3 + q], splats[f4 + q], splats[f5 + q]
        splat_min4x4(buf, b, wu, z0, g_c, g_r, splats[f1 + q], splats[f2 + q])
    if not big:
        return
    eight, f8 = numba.uint64(8), np.float32(8.0)
    for j in range(n):  # only near the camera
        q = numba.uint64(j)
        n_c, n_r = int(splats[f6 + q]), int(splats[f7 + q])
        if n_c <= 4 and n_r <= 4:
            continue
        b = numba.uint64(int(splats[q]))
        z0, g_c, g_r = splats[f3 + q], splats[f4 + q], splats[f5 + q]
        for _ in range(n_r):
            p, zp, left = b, z0, n_c
            while left > 0:
                row_min8(buf, p, zp, g_c, min(left, 8))
                p += eight
                zp += f8 * g_c
                left -= 8
            b += wu
            z0 += g_r


# ------------------------------------------------------------------ raycasting
def raycast_depth(
    volume: TSDFVolume,
    Ts_cam_obj: np.ndarray,
    camera: CameraModel,
    roi: tuple[int, int, int, int],
) -> np.ndarray:
    """Ray-march the TSDF for many poses into an RoI: the reference path (numba).

    Each RoI pixel's ray is taken into the object frame with ``inv(T_cam_obj)``
    and sampled every half voxel; the TSDF is trilinearly interpolated, and a
    sample counts only if its eight voxels are observed (weight > 0) and its value
    lies inside the truncation band. The first step from a positive to a
    non-positive valid sample is the surface, refined linearly between the two.
    A ray that runs from free space into unseen voxels therefore finds nothing.

    Parameters
    ----------
    volume : TSDFVolume
        The object model (its ``tsdf``, ``weight``, ``origin``, ``voxel_size`` and
        ``truncation`` are read).
    Ts_cam_obj : (P, 4, 4) or (4, 4) float
        Poses of the object in the camera frame (float64 inside).
    camera : CameraModel
        Full-image intrinsics.
    roi : (x0, y0, w, h) int
        Window of the full image; see the module docstring for clipping.

    Returns
    -------
    (P, h, w) float32
        Depth along the optical axis, metres; 0 where the ray finds no surface.

    Raises
    ------
    ValueError
        On a wrong pose shape or an RoI outside the image.
    """
    camera, Ts, (x0, y0, w, h), bounds = _prepare(Ts_cam_obj, camera, roi, np.float64)
    out = np.zeros((len(Ts), h, w), dtype=np.float32)
    if len(Ts) == 0:
        return out
    # Compare against the truncation as stored (float32), just inside it.
    trunc = float(np.float32(volume.truncation)) * (1.0 - 1e-6)
    raycast_kernel(
        np.ascontiguousarray(volume.tsdf, dtype=np.float32),
        np.ascontiguousarray(volume.weight, dtype=np.float32),
        np.asarray(volume.origin, dtype=np.float64),
        float(volume.voxel_size),
        trunc,
        Ts,
        camera.fx,
        camera.fy,
        camera.cx - x0,
        camera.cy - y0,
        *bounds,
        out,
    )
    return out
