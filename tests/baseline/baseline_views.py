"""Analytic depth images of an oriented box on a table (numpy ray casting, no simulator)."""

import numpy as np

from lifelong_manip.geometry.camera import CameraModel
from lifelong_manip.geometry.frame import RGBDFrame
from lifelong_manip.geometry.plane import Plane
from lifelong_manip.geometry.se3 import look_at, make_transform

TABLE = Plane(np.array([0.0, 0.0, 1.0]), 0.0)  # z = 0, normal up


def camera_at(eye, target=(0.0, 0.0, 0.05), size=(200, 150), f=220.0) -> CameraModel:
    w, h = size
    T = look_at(np.asarray(eye, float), np.asarray(target, float), up=np.array([0.0, 0.0, 1.0]))
    return CameraModel.from_intrinsics(f, f, (w - 1) / 2, (h - 1) / 2, w, h, T)


def box_pose(extents, xy=(0.0, 0.0), yaw=0.0, z=None) -> np.ndarray:
    """A box's pose resting on the table (or its centre at height ``z``)."""
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    height = extents[2] / 2 if z is None else z
    return make_transform(R, np.array([xy[0], xy[1], height]))


def render(camera, extents, T_world_box, table=True, noise=0.0, rng=None):
    """Depth ``(H, W) float32`` and object mask of a box (and the table plane z = 0)."""
    rays = camera.pixel_rays().reshape(-1, 3)  # camera frame, z = 1
    d_world = rays @ camera.T_world_cam[:3, :3].T
    o = camera.position
    T_box_world = np.linalg.inv(T_world_box)
    ob = T_box_world[:3, :3] @ o + T_box_world[:3, 3]
    db = d_world @ T_box_world[:3, :3].T
    half = np.asarray(extents, float) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - ob) / db
        t2 = (half - ob) / db
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (tmax >= tmin) & (tmin > 0)
    t_box = np.where(hit, tmin, np.inf)
    t_tab = np.full(len(rays), np.inf)
    if table:
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = -o[2] / d_world[:, 2]
        t_tab = np.where(np.isfinite(tt) & (tt > 0), tt, np.inf)
    t = np.minimum(t_box, t_tab)
    mask = (t_box < t_tab).reshape(camera.shape)
    depth = np.where(np.isfinite(t), t, 0.0).reshape(camera.shape)
    if noise > 0:
        depth = np.where(depth > 0, depth + rng.normal(0, noise, depth.shape), 0.0)
    return depth.astype(np.float32), mask


def frame_of(camera, extents, T_world_box, **kw):
    depth, mask = render(camera, extents, T_world_box, **kw)
    rgb = np.zeros((*camera.shape, 3), np.uint8)
    return RGBDFrame(rgb, depth, camera), mask


def box_surface(extents, spacing=0.003):
    """Points ``(n, 3)`` and outward normals on a centred box's faces."""
    half = np.asarray(extents, float) / 2
    pts, nrm = [], []
    for a in range(3):
        b, c = [x for x in range(3) if x != a]
        ub = np.arange(-half[b], half[b] + 1e-9, spacing)
        uc = np.arange(-half[c], half[c] + 1e-9, spacing)
        gb, gc = np.meshgrid(ub, uc, indexing="ij")
        for sign in (-1.0, 1.0):
            p = np.zeros((gb.size, 3))
            p[:, a] = sign * half[a]
            p[:, b] = gb.ravel()
            p[:, c] = gc.ravel()
            n = np.zeros_like(p)
            n[:, a] = sign
            pts.append(p)
            nrm.append(n)
    return np.vstack(pts), np.vstack(nrm)
