"""Analytic depth images of spheres and boxes for TSDF tests (numpy ray casting)."""

import numpy as np

from lifelong_manip.geometry.camera import CameraModel
from lifelong_manip.geometry.se3 import look_at


def camera_looking_at(eye, target=(0.0, 0.0, 0.0), size=(160, 120), f=200.0):
    w, h = size
    T = look_at(np.asarray(eye, float), np.asarray(target, float), up=np.array([0.0, 0.0, 1.0]))
    return CameraModel.from_intrinsics(f, f, (w - 1) / 2, (h - 1) / 2, w, h, T)


def _rays_world(camera):
    rays = camera.pixel_rays().reshape(-1, 3)
    return rays @ camera.T_world_cam[:3, :3].T, rays


def sphere_depth(camera, center, radius, max_incidence_deg=None):
    """Depth (H, W) of a sphere in the world frame; 0 where the ray misses.

    With ``max_incidence_deg``, pixels that see the surface at a larger angle from
    its normal are invalid, as a real depth sensor drops grazing returns.
    """
    d_world, rays = _rays_world(camera)
    o = camera.position
    oc = o - np.asarray(center)
    a = np.sum(d_world**2, axis=1)
    b = 2 * d_world @ oc
    c = oc @ oc - radius**2
    disc = b**2 - 4 * a * c
    t = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0.0)
    t = np.where((disc >= 0) & (t > 0), t, 0.0)
    if max_incidence_deg is not None:
        hit = o + t[:, None] * d_world
        normal = (hit - np.asarray(center)) / radius
        cos = np.abs(np.sum(normal * d_world, axis=1)) / np.linalg.norm(d_world, axis=1)
        t = np.where(cos >= np.cos(np.deg2rad(max_incidence_deg)), t, 0.0)
    return (t * rays[:, 2]).reshape(camera.shape).astype(np.float32)


def box_depth(camera, lo, hi, background_z=None):
    """Depth (H, W) of an axis-aligned world box [lo, hi] (slab method); optional floor z."""
    d_world, rays = _rays_world(camera)
    o = camera.position
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (np.asarray(lo) - o) / d_world
        t2 = (np.asarray(hi) - o) / d_world
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (tmax >= tmin) & (tmin > 0)
    t = np.where(hit, tmin, np.inf)
    if background_z is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            tf = (background_z - o[2]) / d_world[:, 2]
        tf = np.where(tf > 0, tf, np.inf)
        t = np.minimum(t, tf)
    t = np.where(np.isfinite(t), t, 0.0)
    return (t * rays[:, 2]).reshape(camera.shape).astype(np.float32)


def box_sdf(points, lo, hi):
    """Exact signed distance of points (n, 3) to an axis-aligned box (negative inside)."""
    c = (np.asarray(lo) + np.asarray(hi)) / 2
    h = (np.asarray(hi) - np.asarray(lo)) / 2
    q = np.abs(points - c) - h
    outside = np.linalg.norm(np.maximum(q, 0), axis=1)
    inside = np.minimum(q.max(axis=1), 0)
    return outside + inside
