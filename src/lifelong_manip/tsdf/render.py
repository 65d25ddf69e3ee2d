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
Per call, points that face away from every pose's camera are dropped. Per pose,
every remaining point costs a back-face test, every front-facing point a
projection (one division) and a few dozen flops to size and place its splat, and
every covered pixel a read-min-write of the z-buffer; then the ``h x w`` image
is written out. The splats are grouped by width, so that the rasteriser's loops
are unrolled and its branches predictable. The point count (set by the spacing)
and the z-buffer updates per covered pixel (about two) dominate.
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

if TYPE_CHECKING:
    import trimesh

    from .volume import TSDFVolume

__all__ = [
    "DEFAULT_SPACING",
    "MAX_SPLAT_PIXELS",
    "SplatModel",
    "clip_roi",
    "raycast_depth",
    "render_depth",
]

logger = logging.getLogger(__name__)

DEFAULT_SPACING = 0.003
"""Target point spacing of a :class:`SplatModel` built from a volume, metres.

An object about 0.7 m from a camera with ``fx`` near 460 px sees 1.5 mm per
pixel, so 3 mm (three 1 mm voxels) is two pixels and a splat seen face on covers
3 x 3 pixels there (its disc has a radius of 0.71 spacings). A 20 cm box
(0.11 m² of surface) keeps about 12k points, half of which face any camera.
Finer spacing costs time roughly in proportion to the number of points and adds
little to a depth likelihood at that distance; coarser spacing is faster (4 mm:
about 7k points) but widens the silhouette, by up to a disc radius.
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
_FAR = np.float32(1e9)  # z-buffer value of an empty pixel while rendering (0 in the output)
_N_WIDTHS = 4  # splats 1 to 4 pixels wide are bucketed by width, wider ones share a bucket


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
    _packed: np.ndarray = field(init=False, repr=False, compare=False)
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
        object.__setattr__(self, "_packed", _pack(points, normals, radii))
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


def _pack(points: np.ndarray, normals: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Rows ``(p, n, n . p, radius)``, ``(n, 8) float32``: one 32-byte line per point."""
    packed = np.zeros((len(points), 8), dtype=np.float32)
    packed[:, 0:3] = points
    packed[:, 3:6] = normals
    packed[:, 6] = np.einsum("ij,ij->i", points.astype(np.float64), normals.astype(np.float64))
    packed[:, 7] = radii
    return packed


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
    then cell, which keeps the renderer's back-face test predictable and its
    memory accesses local.
    """
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    scaled = (points - anchor) / spacing
    cells = np.floor(scaled + 0.5).astype(np.int64)
    axis = np.argmax(np.abs(normals), axis=1)
    side = normals[np.arange(len(normals)), axis] > 0
    keys = np.column_stack([2 * axis + side, cells])
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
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
        Buffer to render into (overwritten); reusing one saves the allocation.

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
    if model.n_points == 0:
        raise ValueError("model has no surface points")
    camera, Ts, (x0, y0, w, h), bounds = _prepare(Ts_cam_obj, camera, roi, np.float32)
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
    intrinsics = np.array([camera.fx, camera.fy, camera.cx, camera.cy], np.float32)
    # In-image part of the RoI in full-image pixels, and the RoI origin. Splats are
    # placed in full-image pixels and then shifted by whole pixels, so that a crop
    # renders exactly the pixels of the full image.
    c_lo, c_hi, r_lo, r_hi = bounds
    window = np.array([c_lo + x0, c_hi + x0, r_lo + y0, r_hi + y0, x0, y0], np.int64)
    n_chunks = min(len(Ts), numba.get_num_threads())
    packed = _front_facing_for_some(model._packed, Ts)
    _splat_poses(packed, model._sphere, Ts, intrinsics, window, out, n_chunks)
    return out


def _front_facing_for_some(packed: np.ndarray, Ts: np.ndarray) -> np.ndarray:
    """The rows of ``packed`` that face at least one of the poses' cameras (numpy).

    Conservative: the optical centres (object frame) are bounded by a sphere
    ``(centre, rho)``, and a point is dropped only if ``n . (e - p) < 0`` for every
    ``e`` in it, i.e. ``n . centre - n . p + rho |n| < 0``. Particles cluster, so
    this removes most back faces once per call instead of once per pose.
    """
    R = Ts[:, :3, :3].astype(np.float64)
    eyes = -np.einsum("pji,pj->pi", R, Ts[:, :3, 3].astype(np.float64))
    centre = 0.5 * (eyes.min(axis=0) + eyes.max(axis=0))
    rho = float(np.linalg.norm(eyes - centre, axis=1).max())
    normals = packed[:, 3:6].astype(np.float64)
    bound = normals @ centre - packed[:, 6] + rho * np.linalg.norm(normals, axis=1)
    keep = bound >= 0
    return packed if keep.all() else np.ascontiguousarray(packed[keep])


@njit(parallel=True, fastmath=True, error_model="numpy", cache=True)
def _splat_poses(packed, sphere, Ts, intr, window, out, n_chunks):
    """Render every pose into ``out[p]`` (numba, prange over contiguous chunks of poses).

    ``intr = (fx, fy, cx, cy)`` of the full image; ``window = (c_lo, c_hi, r_lo,
    r_hi, x0, y0)``: the full-image pixels ``[c_lo, c_hi) x [r_lo, r_hi)`` are
    rendered, pixel ``(c, r)`` into ``out[p, r - y0, c - x0]``. Each chunk owns its
    scratch splat lists, so that nothing is shared between threads and nothing is
    allocated per pose.
    """
    n_poses = Ts.shape[0]
    for chunk in prange(n_chunks):
        splats_i = np.empty((_N_WIDTHS + 1, packed.shape[0], 3), np.int32)
        splats_f = np.empty((_N_WIDTHS + 1, packed.shape[0], 3), np.float32)
        counts = np.zeros(_N_WIDTHS + 1, np.int64)
        for p in range(chunk * n_poses // n_chunks, (chunk + 1) * n_poses // n_chunks):
            _render_pose(packed, sphere, Ts[p], intr, window, splats_i, splats_f, counts, out[p])


@njit(fastmath=True, error_model="numpy", cache=True)
def _render_pose(packed, sphere, T, intr, window, splats_i, splats_f, counts, img):
    """One pose ``T (4, 4) float32`` into ``img (h, w) float32`` (numba)."""
    flat = img.reshape(img.size)
    if not _sphere_visible(sphere, T, intr, window):
        flat[:] = 0.0
        return
    flat[:] = _FAR
    w = img.shape[1]
    _setup_splats(packed, T, intr, window, w, splats_i, splats_f, counts)
    _rasterise_1(splats_i[0], splats_f[0], counts[0], w, flat)
    _rasterise_2(splats_i[1], splats_f[1], counts[1], w, flat)
    _rasterise_3(splats_i[2], splats_f[2], counts[2], w, flat)
    _rasterise_4(splats_i[3], splats_f[3], counts[3], w, flat)
    _rasterise(splats_i[4], splats_f[4], counts[4], w, flat)
    zero = np.float32(0.0)
    for k in range(flat.size):
        flat[k] = flat[k] if flat[k] < _FAR else zero


@njit(fastmath=True, error_model="numpy", cache=True)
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


@njit(fastmath=True, error_model="numpy", cache=True)
def _setup_splats(packed, T, intr, window, w, splats_i, splats_f, counts):
    """Project, cull and clip every point for pose ``T`` into size buckets (numba).

    Splat ``j`` of bucket ``b`` covers ``splats_i[b, j, 2]`` rows of
    ``splats_i[b, j, 1]`` pixels from the flat image index ``splats_i[b, j, 0]``,
    with depth ``z0 + gc * dc + gr * dr`` at offset ``(dr, dc)`` where
    ``splats_f[b, j] = (z0, gc, gr)``. Buckets ``0 .. _N_WIDTHS - 1`` hold the
    splats ``b + 1`` pixels wide, the last one all wider ones; ``counts[b]`` is the
    number of splats in bucket ``b``. Grouping by width lets the rasteriser unroll
    its column loop and keeps its branches predictable.
    """
    r00, r01, r02, t0 = T[0, 0], T[0, 1], T[0, 2], T[0, 3]
    r10, r11, r12, t1 = T[1, 0], T[1, 1], T[1, 2], T[1, 3]
    r20, r21, r22, t2 = T[2, 0], T[2, 1], T[2, 2], T[2, 3]
    # Optical centre in the object frame, -R^T t, for the back-face test.
    ex = -(r00 * t0 + r10 * t1 + r20 * t2)
    ey = -(r01 * t0 + r11 * t1 + r21 * t2)
    ez = -(r02 * t0 + r12 * t1 + r22 * t2)
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    col_lo, col_hi, row_lo, row_hi = window[0], window[1], window[2], window[3]
    x0, y0 = window[4], window[5]
    inv_fx, inv_fy = np.float32(1.0) / fx, np.float32(1.0) / fy
    cap_u, cap_v = _MAX_SLOPE * inv_fx, _MAX_SLOPE * inv_fy
    half, zero = np.float32(0.5), np.float32(0.0)
    max_side = np.float32(MAX_SPLAT_PIXELS)
    counts[:] = 0
    for i in range(packed.shape[0]):
        nx, ny, nz = packed[i, 3], packed[i, 4], packed[i, 5]
        facing = nx * ex + ny * ey + nz * ez - packed[i, 6]  # n . (eye - p)
        if facing < zero:
            continue
        px, py, pz = packed[i, 0], packed[i, 1], packed[i, 2]
        z = r20 * px + r21 * py + r22 * pz + t2
        if z < _MIN_DEPTH:
            continue
        # One division gives both 1 / z and z^2 / facing (facing >= 1e-12 here, so
        # that a zero normal, never culled, still projects correctly).
        facing = max(facing, np.float32(1e-12))
        inv = np.float32(1.0) / (z * facing)
        iz = facing * inv
        u = fx * (r00 * px + r01 * py + r02 * pz + t0) * iz + cx
        v = fy * (r10 * px + r11 * py + r12 * pz + t1) * iz + cy
        side = np.float32(2.0) * packed[i, 7] * iz
        # Bounding box of the splat's disc seen along z: its half-width along image
        # x is radius * sqrt(1 - n_x^2) for the camera-frame normal n, and along y
        # radius * sqrt(1 - n_y^2), so that surfaces seen obliquely stay thin.
        n_x = r00 * nx + r01 * ny + r02 * nz
        n_y = r10 * nx + r11 * ny + r12 * nz
        thin_c = math.sqrt(max(np.float32(1.0) - n_x * n_x, _MIN_FORESHORTENING))
        thin_r = math.sqrt(max(np.float32(1.0) - n_y * n_y, _MIN_FORESHORTENING))
        size_c = np.ceil(min(fx * side * thin_c, max_side))
        size_r = np.ceil(min(fy * side * thin_r, max_side))
        n_c, n_r = int(size_c), int(size_r)
        c0 = int(np.floor(u - half * size_c + np.float32(1.0)))  # round(u - (n_c - 1) / 2)
        r0 = int(np.floor(v - half * size_r + np.float32(1.0)))
        c_start, c_stop = max(c0, col_lo), min(c0 + n_c, col_hi)
        r_start, r_stop = max(r0, row_lo), min(r0 + n_r, row_hi)
        if c_start >= c_stop or r_start >= r_stop:
            continue
        # Tangent plane n_cam . X = n . (p - eye): dz/du = z^2 n_x / (fx * facing).
        k = z * z * z * inv
        g_c = min(max(n_x * k * inv_fx, -cap_u * z), cap_u * z)
        g_r = min(max(n_y * k * inv_fy, -cap_v * z), cap_v * z)
        n_c, n_r = c_stop - c_start, r_stop - r_start
        bucket = min(n_c, _N_WIDTHS + 1) - 1
        j = counts[bucket]
        counts[bucket] = j + 1
        splats_i[bucket, j, 0] = (r_start - y0) * w + (c_start - x0)
        splats_i[bucket, j, 1] = n_c
        splats_i[bucket, j, 2] = n_r
        dc, dr = np.float32(c_start) - u, np.float32(r_start) - v
        splats_f[bucket, j, 0] = z + g_c * dc + g_r * dr
        splats_f[bucket, j, 1] = g_c
        splats_f[bucket, j, 2] = g_r


@njit(fastmath=True, error_model="numpy", cache=True)
def _rasterise_1(splats_i, splats_f, n, w, flat):
    """Z-buffer ``n`` splats one pixel wide into the flat ``(h * w)`` image (numba)."""
    for j in range(n):
        b, n_r = splats_i[j, 0], splats_i[j, 2]
        z0, g_r = splats_f[j, 0], splats_f[j, 2]
        for _ in range(n_r):
            flat[b] = min(flat[b], z0)
            b += w
            z0 += g_r


@njit(fastmath=True, error_model="numpy", cache=True)
def _rasterise_2(splats_i, splats_f, n, w, flat):
    """Z-buffer ``n`` splats two pixels wide into the flat ``(h * w)`` image (numba)."""
    for j in range(n):
        b, n_r = splats_i[j, 0], splats_i[j, 2]
        z0, g_c, g_r = splats_f[j, 0], splats_f[j, 1], splats_f[j, 2]
        for _ in range(n_r):
            flat[b] = min(flat[b], z0)
            flat[b + 1] = min(flat[b + 1], z0 + g_c)
            b += w
            z0 += g_r


@njit(fastmath=True, error_model="numpy", cache=True)
def _rasterise_3(splats_i, splats_f, n, w, flat):
    """Z-buffer ``n`` splats three pixels wide into the flat ``(h * w)`` image (numba)."""
    for j in range(n):
        b, n_r = splats_i[j, 0], splats_i[j, 2]
        z0, g_c, g_r = splats_f[j, 0], splats_f[j, 1], splats_f[j, 2]
        for _ in range(n_r):
            flat[b] = min(flat[b], z0)
            flat[b + 1] = min(flat[b + 1], z0 + g_c)
            flat[b + 2] = min(flat[b + 2], z0 + g_c + g_c)
            b += w
            z0 += g_r


@njit(fastmath=True, error_model="numpy", cache=True)
def _rasterise_4(splats_i, splats_f, n, w, flat):
    """Z-buffer ``n`` splats four pixels wide into the flat ``(h * w)`` image (numba)."""
    for j in range(n):
        b, n_r = splats_i[j, 0], splats_i[j, 2]
        z0, g_c, g_r = splats_f[j, 0], splats_f[j, 1], splats_f[j, 2]
        for _ in range(n_r):
            flat[b] = min(flat[b], z0)
            flat[b + 1] = min(flat[b + 1], z0 + g_c)
            flat[b + 2] = min(flat[b + 2], z0 + g_c + g_c)
            flat[b + 3] = min(flat[b + 3], z0 + g_c + g_c + g_c)
            b += w
            z0 += g_r


@njit(fastmath=True, error_model="numpy", cache=True)
def _rasterise(splats_i, splats_f, n, w, flat):
    """Z-buffer ``n`` splats of any size into the flat ``(h * w)`` image (numba).

    Used for the splats wider than ``_N_WIDTHS`` pixels (poses near the camera,
    coarse models). Rows are written four pixels at a time: LLVM compiles short
    loops of variable length poorly (about three times slower per pixel).
    """
    for j in range(n):
        b, n_c, n_r = splats_i[j, 0], splats_i[j, 1], splats_i[j, 2]
        z0, g_c, g_r = splats_f[j, 0], splats_f[j, 1], splats_f[j, 2]
        g_c2, g_c3, g_c4 = g_c + g_c, g_c + g_c + g_c, g_c + g_c + g_c + g_c
        for _ in range(n_r):
            c, zc = b, z0
            stop = b + n_c
            while c + 4 <= stop:
                flat[c] = min(flat[c], zc)
                flat[c + 1] = min(flat[c + 1], zc + g_c)
                flat[c + 2] = min(flat[c + 2], zc + g_c2)
                flat[c + 3] = min(flat[c + 3], zc + g_c3)
                c += 4
                zc += g_c4
            if c < stop:
                flat[c] = min(flat[c], zc)
            if c + 1 < stop:
                flat[c + 1] = min(flat[c + 1], zc + g_c)
            if c + 2 < stop:
                flat[c + 2] = min(flat[c + 2], zc + g_c2)
            b += w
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
