"""TSDF figures: integration speed against Open3D, rendering speed, accuracy, U shrinkage.

Usage: python benchmarks/bench_tsdf.py [--views 30] [--seed 0] [--no-open3d]

The scene: the built-in cracker box (0.16 x 0.06 x 0.21 m) resting on the
simulated table, seen by the L515-like camera (640x480, noisy depth) from
``--views`` viewpoints on a ring about 0.7 m away. Poses and object masks come
from the simulator (this is an evaluation of the TSDF alone, with known poses).

- ``integrate_ms``: median ms per frame to fuse the views (with carving) into
  a 20 cm cube of 1 mm voxels around the object; ``integrate_ns_per_voxel`` is
  that over the voxels the volume holds. ``open3d_ns_per_voxel`` is the same
  for Open3D's dense ``UniformTSDFVolume`` (CPU) on the same cube and frames;
  ``integrate_ratio`` = ours / Open3D's. Open3D's ``VoxelBlockGrid`` ms per
  frame is printed for reference (it keeps only blocks near the surface and
  carves nothing).
- ``render_ms``: median ms to render 625 poses into a 160x160 RoI with the fast
  path, into one output buffer reused from call to call (``render_depth(...,
  out=buf)``), as a renderer called in a loop would; ``render_alloc_ms`` the
  same with a new output array every call: its 64 MB of fresh pages cost the
  operating system about 9 ms on the machines here, whatever the renderer does.
  ``raycast_ms`` is the reference path (ray marching the TSDF) on the same
  poses, timed on 25 of them and scaled to 625, and ``render_speedup`` the
  ratio raycast / fast path measured in the same run.
- ``chamfer_mm``: symmetric Chamfer distance (mm) between the surface of the
  model (initialised from the torso camera's view, then fused with the other
  views) and the ground-truth mesh's points that some view saw.
- ``u_shrink``: that model's conservative volume after all views over after the first.

The last line is one JSON object with these keys.
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from lifelong_manip.geometry.chamfer import chamfer_symmetric
from lifelong_manip.geometry.frame import encode_depth
from lifelong_manip.geometry.plane import Plane
from lifelong_manip.geometry.se3 import look_at, se3_exp
from lifelong_manip.robot import default_camera
from lifelong_manip.sim.sensor import RGBDSensor
from lifelong_manip.sim.tasks import Task
from lifelong_manip.sim.world import SimWorld
from lifelong_manip.tsdf import TSDFConfig, TSDFVolume
from lifelong_manip.tsdf.render import SplatModel, raycast_depth, render_depth


def capture_views(n_views: int, seed: int):
    """Noisy frames of the cracker box from a ring of viewpoints, with truth for scoring."""
    rng = np.random.default_rng(seed)
    frames, masks, seen_depths = [], [], []
    with SimWorld(with_robot=False) as world:
        task = Task(0, "cracker_box", face=0, yaw=0.5, xy=(0.45, 0.0))
        body = world.setup_task(task)
        mesh = world.judge.object_mesh(body)
        centre = mesh.bounding_box.centroid
        base = default_camera(world.layout)
        for i in range(n_views):
            # The first view is the robot's torso camera; the others circle the object.
            azimuth = np.pi + 2 * np.pi * i / n_views
            elevation = np.deg2rad(40 + 15 * np.sin(3 * azimuth))
            eye = centre + 0.7 * np.array(
                [
                    np.cos(azimuth) * np.cos(elevation),
                    np.sin(azimuth) * np.cos(elevation),
                    np.sin(elevation),
                ]
            )
            camera = base if i == 0 else base.with_pose(look_at(eye, centre))
            sensor = RGBDSensor(camera=camera)
            perfect = sensor.render_perfect(world.client)
            frame = sensor.corrupt(perfect, rng)
            frames.append(frame)
            masks.append(perfect.segmentation == body)
            seen_depths.append(np.where(perfect.segmentation == body, perfect.depth, 0.0))
    return frames, masks, seen_depths, centre, mesh


def seen_ground_truth(mesh, frames, seen_depths, n_points=100_000):
    """Points of the true surface that at least one view saw (depth agrees within 3 mm)."""
    points = mesh.sample(n_points, seed=0)
    seen = np.zeros(len(points), bool)
    for frame, depth in zip(frames, seen_depths, strict=True):
        uv, z = frame.camera.project_world(points)
        inside = frame.camera.in_image(uv)
        u = np.clip(np.round(uv[:, 0]).astype(int), 0, frame.camera.width - 1)
        v = np.clip(np.round(uv[:, 1]).astype(int), 0, frame.camera.height - 1)
        d = np.where(inside, depth[v, u], 0.0)
        seen |= inside & (d > 0) & (np.abs(d - z) < 0.003)
    return points[seen]


def fuse(frames, masks, volume):
    """Fuse every view into ``volume`` (object static); returns the median ms per frame."""
    times = []
    for frame, mask in zip(frames, masks, strict=True):
        T_cam_obj = frame.camera.T_cam_world @ volume.T_world_obj
        t0 = time.perf_counter()
        volume.integrate(frame.depth, frame.camera, T_cam_obj, mask=mask, rgb=frame.rgb)
        times.append(time.perf_counter() - t0)
    return 1000 * float(np.median(times))


def cube_volume(centre, size, config):
    """A cube of side ``size`` (m) around a world point, axes along the world's."""
    T = np.eye(4)
    T[:3, 3] = centre
    return TSDFVolume.from_bounds(np.full(3, -size / 2), np.full(3, size / 2), config, T)


def open3d_figures(frames, centre, size, config):
    """Open3D's dense UniformTSDFVolume on the same cube, and its VoxelBlockGrid."""
    import open3d as o3d

    volume = cube_volume(centre, size, config)
    length = size
    resolution = int(round(length / volume.voxel_size))
    uniform = o3d.pipelines.integration.UniformTSDFVolume(
        length=length,
        resolution=resolution,
        sdf_trunc=volume.truncation,
        color_type=o3d.pipelines.integration.TSDFVolumeColorType.RGB8,
    )
    # Open3D's volume spans [0, length]^3 of its own frame; put our box's corner there.
    T_obj_o3d = np.eye(4)
    T_obj_o3d[:3, 3] = volume.bounds[0]
    T_world_o3d = volume.T_world_obj @ T_obj_o3d
    times = []
    for frame in frames:
        cam = frame.camera
        intrinsic = o3d.camera.PinholeCameraIntrinsic(
            cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy
        )
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(frame.rgb)),
            o3d.geometry.Image(np.ascontiguousarray(frame.depth)),
            depth_scale=1.0,
            depth_trunc=3.0,
            convert_rgb_to_intensity=False,
        )
        extrinsic = cam.T_cam_world @ T_world_o3d
        t0 = time.perf_counter()
        uniform.integrate(rgbd, intrinsic, extrinsic)
        times.append(time.perf_counter() - t0)
    uniform_ms = 1000 * float(np.median(times))
    uniform_voxels = resolution**3

    device = o3d.core.Device("CPU:0")
    vbg = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight", "color"),
        attr_dtypes=(o3d.core.float32, o3d.core.float32, o3d.core.float32),
        attr_channels=((1), (1), (3)),
        voxel_size=volume.voxel_size,
        block_resolution=8,
        block_count=40_000,
        device=device,
    )
    vbg_times = []
    for frame in frames:
        cam = frame.camera
        K = o3d.core.Tensor(cam.K, o3d.core.float64)
        ext = o3d.core.Tensor(cam.T_cam_world, o3d.core.float64)
        depth = o3d.t.geometry.Image(o3d.core.Tensor(encode_depth(frame.depth, 4000.0)))
        color = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(frame.rgb)))
        t0 = time.perf_counter()
        blocks = vbg.compute_unique_block_coordinates(depth, K, ext, 4000.0, 1.2)
        vbg.integrate(blocks, depth, color, K, K, ext, 4000.0, 1.2)
        vbg_times.append(time.perf_counter() - t0)
    return uniform_ms, uniform_voxels, 1000 * float(np.median(vbg_times))


def render_figure(volume, frame, n_poses=625, roi_size=160, repeats=10, n_raycast=25):
    """Fast-path render times of ``n_poses`` perturbed poses into a roi_size^2 RoI.

    Returns ``(reused_ms, alloc_ms, raycast_ms, n_points)``: medians over
    ``repeats`` calls into a reused output buffer and into a new array each call,
    and the reference raycast's time for ``n_raycast`` of the poses, scaled to
    ``n_poses``.
    """
    model = SplatModel.from_volume(volume)
    T_cam_obj = frame.camera.T_cam_world @ volume.T_world_obj
    rng = np.random.default_rng(1)
    xi = np.concatenate([rng.normal(0, 0.01, (n_poses, 3)), rng.normal(0, 0.1, (n_poses, 3))], 1)
    Ts = T_cam_obj[None] @ se3_exp(xi)
    # Centred on the model's bounding-box centre (the object frame's origin is a
    # corner of the initial box, and an RoI around it would cut the object off).
    centre = 0.5 * (model.points.min(axis=0) + model.points.max(axis=0))
    uv, _ = frame.camera.project((T_cam_obj[:3, :3] @ centre + T_cam_obj[:3, 3])[None])
    x0 = int(np.clip(uv[0, 0] - roi_size / 2, 0, frame.camera.width - roi_size))
    y0 = int(np.clip(uv[0, 1] - roi_size / 2, 0, frame.camera.height - roi_size))
    roi = (x0, y0, roi_size, roi_size)
    out = render_depth(model, Ts, frame.camera, roi)  # JIT warm-up
    reused, fresh = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        render_depth(model, Ts, frame.camera, roi, out=out)
        reused.append(time.perf_counter() - t0)
    for _ in range(repeats):
        t0 = time.perf_counter()
        render_depth(model, Ts, frame.camera, roi)
        fresh.append(time.perf_counter() - t0)
    raycast_depth(volume, Ts[:2], frame.camera, roi)  # JIT warm-up
    t0 = time.perf_counter()
    raycast_depth(volume, Ts[:n_raycast], frame.camera, roi)
    raycast_ms = 1000 * (time.perf_counter() - t0) * n_poses / n_raycast
    return (
        1000 * float(np.median(reused)),
        1000 * float(np.median(fresh)),
        raycast_ms,
        len(model.points),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-open3d", action="store_true")
    args = parser.parse_args()

    frames, masks, seen_depths, centre, mesh = capture_views(args.views, args.seed)
    config = TSDFConfig()
    # Speed: a 20 cm cube of 1 mm voxels around the object, every view (after a warm-up).
    fuse(frames[:1], masks[:1], cube_volume(centre, 0.2, config))
    cube = cube_volume(centre, 0.2, config)
    integrate_ms = fuse(frames, masks, cube)
    ns_per_voxel = integrate_ms * 1e6 / cube.n_voxels
    with tempfile.TemporaryDirectory() as tmp:
        cube_mb = cube.save(Path(tmp) / "cube.tsdf").stat().st_size / 1e6
    del cube
    # The paper's model: initialised from the torso camera's view, then the other views.
    table = Plane.from_point_normal(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    volume = TSDFVolume.from_first_view(frames[0], masks[0], table, config)
    u_first = volume.conservative_volume()
    fuse(frames[1:], masks[1:], volume)
    u_last = volume.conservative_volume()
    with tempfile.TemporaryDirectory() as tmp:
        saved_mb = volume.save(Path(tmp) / "model.tsdf").stat().st_size / 1e6

    points, _, _ = volume.surface_points()
    T = volume.T_world_obj
    fused_world = points @ T[:3, :3].T + T[:3, 3]
    gt_seen = seen_ground_truth(mesh, frames, seen_depths)
    chamfer_mm = 1000 * chamfer_symmetric(fused_world, gt_seen)
    render_ms, render_alloc_ms, raycast_ms, n_splats = render_figure(volume, frames[0])

    o3d_ms = o3d_ns = vbg_ms = ratio = None
    if not args.no_open3d:
        try:
            o3d_ms, o3d_voxels, vbg_ms = open3d_figures(frames, centre, 0.2, config)
            o3d_ns = o3d_ms * 1e6 / o3d_voxels
            ratio = ns_per_voxel / o3d_ns
        except ImportError as err:
            print(f"Open3D not available ({err}); pip install '.[bench]' (needs libusb-1.0-0)")

    nx, ny, nz = volume.shape
    print(
        f"cracker box, {args.views} noisy 640x480 views at ~0.7 m, 1 mm voxels, "
        f"truncation {volume.truncation * 1000:g} mm"
    )
    print("speed: a 20 cm cube (8.0 M voxels) for ours and Open3D's dense volume alike")
    print(
        f"model from the first view: {nx}x{ny}x{nz} = {volume.n_voxels / 1e6:.2f} M voxels, "
        f"{volume.nbytes / 2**20:.0f} MiB; process peak RSS "
        f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB"
    )
    print(f"{'figure':34s} {'value':>10s}")
    rows = [
        ("integrate ms / frame (ours)", integrate_ms),
        ("integrate ns / voxel (ours)", ns_per_voxel),
        ("integrate ms / frame (Open3D dense)", o3d_ms),
        ("integrate ns / voxel (Open3D dense)", o3d_ns),
        ("ratio ours / Open3D per voxel", ratio),
        ("Open3D VoxelBlockGrid ms / frame", vbg_ms),
        (f"render 625 poses, 160x160 ms ({n_splats} pts)", render_ms),
        ("  the same, new output array each", render_alloc_ms),
        ("  raycast (reference path) ms", raycast_ms),
        ("  speedup fast path / raycast", raycast_ms / render_ms),
        ("chamfer mm (symmetric, seen part)", chamfer_mm),
        ("U after all / U after first view", u_last / u_first),
        ("saved model file MB", saved_mb),
        ("saved 20 cm cube file MB", cube_mb),
    ]
    for name, value in rows:
        print(f"{name:34s} {'n/a' if value is None else f'{value:10.3f}':>10s}")
    print(
        json.dumps(
            {
                "integrate_ms": integrate_ms,
                "integrate_ns_per_voxel": ns_per_voxel,
                "open3d_ns_per_voxel": o3d_ns,
                "integrate_ratio": ratio,
                "open3d_voxelblockgrid_ms": vbg_ms,
                "render_ms": render_ms,
                "render_alloc_ms": render_alloc_ms,
                "raycast_ms": raycast_ms,
                "render_speedup": raycast_ms / render_ms,
                "chamfer_mm": chamfer_mm,
                "u_shrink": u_last / u_first,
                "volume_mib": volume.nbytes / 2**20,
                "saved_mb": saved_mb,
                "saved_cube_mb": cube_mb,
            }
        )
    )


if __name__ == "__main__":
    main()
