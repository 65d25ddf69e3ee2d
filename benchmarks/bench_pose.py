"""Pose figures: one iteration's speed against a numpy peer, registration success, rejection,
tracking.

Usage: python benchmarks/bench_pose.py [--poses 50] [--track-frames 300] [--seed 0]

- ``ms_per_iter``: one whole iteration of Algorithm 1 with 625 particles (diffusion,
  rendering and scoring, resampling) in the RoI of an object about 0.7 m away,
  timed in the particle filter's own loop, median; ``render_score_ms`` its
  rendering and scoring alone (``render_inliers``); ``peer_ms_per_iter`` the same
  iteration with ``peer_numpy_render.py`` (vectorised numpy, one point per pixel)
  rendering and scoring the same RoI; ``speedup`` = peer / ours.
- ``register_success``: fraction of ``--poses`` random resting poses per built-in
  object (noisy camera, segmentation from depth) where the full (ground-truth mesh)
  model is registered within 1 cm and 10 degrees, or within 1 cm ADD-S: the
  procedural objects are symmetric in shape (boxes under half turns, the bottles
  about their axis), which depth alone cannot tell apart. ``register_success_strict``
  counts 1 cm and 10 degrees only. ``register_success_partial``: the same with a model
  fused from the torso camera's view of another pose of the object (one side only).
- ``register_s``: median seconds of one whole registration (full model).
- ``reject_true_negative``: fraction of trials in which another object's model is
  rejected (no registration) on the frame.
- ``track_err_mm``, ``track_err_deg``, ``track_fps``: a scripted ``--track-frames``
  in-hand motion (lift, turn 180 degrees about z in front of the camera) of the
  cracker box, tracked from a model initialised from its first view and fused along
  the way; the hand's forward kinematics carry a small error (0.5 mm, 0.2 degrees per
  frame); fps counts tracking and fusion, not the simulator.

The last line is one JSON object with these keys.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from lifelong_manip.geometry.se3 import make_transform, rotation_about_axis, se3_exp
from lifelong_manip.geometry.so3 import random_rotations
from lifelong_manip.perception import find_table, segment_object
from lifelong_manip.pose import (
    ParticleFilter,
    ParticleFilterConfig,
    Tracker,
    TrackerConfig,
    add_s_distance,
    pose_errors,
    roi_of_mask,
)
from lifelong_manip.sim.objects import BUILTIN_OBJECTS, builtin_object, set_object_pose
from lifelong_manip.sim.tasks import generate_tasks
from lifelong_manip.sim.world import SimWorld
from lifelong_manip.tsdf import TSDFVolume
from lifelong_manip.tsdf.render import SplatModel, render_inliers
from peer_numpy_render import render_and_score


def iteration_speed(world, rng, repeats=10, n_iterations=10):
    """Ms per iteration of Algorithm 1 (ours, its render + score, the peer's), same RoI.

    The whole iteration (diffusion, rendering and scoring, resampling) is timed in
    the particle filter's own search loop (``ParticleFilter._search``, which
    ``estimate`` runs), over ``n_iterations`` iterations from a uniform start;
    rendering and scoring alone (``render_inliers``) and the numpy peer on 625
    random poses about the object. The peer's iteration is its render + score
    plus the same diffusion and resampling time as ours.
    """
    task = generate_tasks({"cracker_box": 1}, rng, world.layout)[0]
    world.setup_task(task)
    frame = world.capture(rng)
    table = find_table(frame, rng)
    mask = segment_object(frame, table, workspace=world.layout.workspace())
    model = SplatModel.from_mesh(builtin_object("cracker_box").mesh)
    roi = roi_of_mask(mask & frame.valid, 0.3, frame.camera.shape)
    x0, y0, w, h = roi
    observed = np.where(mask, frame.depth, 0)[y0 : y0 + h, x0 : x0 + w].astype(np.float32)
    centre = frame.camera.depth_to_points(frame.depth, mask=mask).mean(axis=0)
    Ts = make_transform(random_rotations(625, rng), centre + rng.normal(0, 0.01, (625, 3)))
    config = ParticleFilterConfig(n_iterations=n_iterations)
    pf = ParticleFilter(config)
    model_centre = model.points.mean(axis=0).astype(np.float64)
    T_centre_obj = make_transform(np.eye(3), -model_centre)
    radius = float(np.max(np.linalg.norm(model.points - model_centre, axis=1)))

    def search():
        pf._search(model, T_centre_obj, centre, radius, frame.camera, roi, observed, rng)

    def ours():
        render_inliers(model, Ts, frame.camera, roi, observed, config.inlier_threshold)

    def peer():
        points = model.points.astype(np.float64)
        render_and_score(points, Ts, frame.camera.K, roi, observed, config.inlier_threshold)

    search()
    ours()
    t_search, t_ours, t_peer = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        search()
        t_search.append((time.perf_counter() - t0) / n_iterations)
        t0 = time.perf_counter()
        ours()
        t_ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        peer()
        t_peer.append(time.perf_counter() - t0)
    iteration, render_score = 1000 * np.median(t_search), 1000 * np.median(t_ours)
    peer_iteration = 1000 * np.median(t_peer) + max(iteration - render_score, 0.0)
    distance = float(np.linalg.norm(centre))
    return iteration, render_score, peer_iteration, distance, roi, model.n_points


def _success(result, truth, points):
    if not result.accepted:
        return False, False
    t_err, r_err = pose_errors(result.T_world_obj, truth)
    strict = t_err < 0.01 and r_err < 10.0
    return strict or add_s_distance(points, result.T_world_obj, truth) < 0.01, strict


def registration(world, n_poses, rng):
    """Success rates, times and true negatives over random poses of every object."""
    pf = ParticleFilter()
    full = {name: SplatModel.from_mesh(builtin_object(name).mesh) for name in BUILTIN_OBJECTS}
    samples = {name: builtin_object(name).mesh.sample(2000, seed=0) for name in BUILTIN_OBJECTS}
    rows = {}
    times, negatives = [], []
    for i, name in enumerate(BUILTIN_OBJECTS):
        tasks = generate_tasks({name: n_poses + 1}, rng, world.layout)
        # The partial model: the torso camera's first view of the first pose.
        body = world.setup_task(tasks[0])
        frame = world.capture(rng)
        table = find_table(frame, rng)
        mask = segment_object(frame, table, workspace=world.layout.workspace())
        partial = TSDFVolume.from_first_view(frame, mask, table)
        T_partial = partial.T_world_obj  # object frame of the partial model at that pose
        T_true0 = world.judge.object_pose(body)
        T_asset_partial = np.linalg.inv(T_true0) @ T_partial
        ok = ok_strict = ok_partial = 0
        for task in tasks[1:]:
            body = world.setup_task(task)
            truth = world.judge.object_pose(body)
            frame = world.capture(rng)
            table = find_table(frame, rng)
            mask = segment_object(frame, table, workspace=world.layout.workspace())
            result = pf.estimate(full[name], frame, mask, table, rng)
            times.append(result.seconds)
            good, strict = _success(result, truth, samples[name])
            ok += good
            ok_strict += strict
            result_p = pf.estimate(partial, frame, mask, table, rng)
            if result_p.accepted:
                result_p = _as_asset_pose(result_p, T_asset_partial)
            ok_partial += _success(result_p, truth, samples[name])[0]
            other = BUILTIN_OBJECTS[(i + 1) % len(BUILTIN_OBJECTS)]
            negatives.append(not pf.estimate(full[other], frame, mask, table, rng).accepted)
        rows[name] = (ok / n_poses, ok_strict / n_poses, ok_partial / n_poses)
    return rows, float(np.median(times)), float(np.mean(negatives))


def _as_asset_pose(result, T_asset_partial):
    """The asset frame's pose from a partial model's pose (for scoring against the truth)."""
    from dataclasses import replace

    T_world_asset = result.T_world_obj @ np.linalg.inv(T_asset_partial)
    return replace(result, T_world_obj=T_world_asset)


def tracking(world, n_frames, rng):
    """Mean errors (mm, deg) and fps of tracking + fusion over a scripted in-hand motion."""
    task = generate_tasks({"cracker_box": 1}, rng, world.layout)[0]
    body = world.setup_task(task)
    frame = world.capture(rng)
    table = find_table(frame, rng)
    mask = segment_object(frame, table, workspace=world.layout.workspace())
    volume = TSDFVolume.from_first_view(frame, mask, table)
    T0 = world.judge.object_pose(body)
    # Lift to 0.3 m in front of the camera in the first fifth, then turn 180 degrees.
    lift = np.array([0.40, 0.0, 0.30]) - T0[:3, 3]
    n_lift = max(n_frames // 5, 1)
    poses = []
    for k in range(1, n_frames + 1):
        a = min(k / n_lift, 1.0)
        turn = max(k - n_lift, 0) / max(n_frames - n_lift, 1) * np.pi
        R = rotation_about_axis(np.array([0.0, 0.0, 1.0]), turn) @ T0[:3, :3]
        poses.append(make_transform(R, T0[:3, 3] + a * lift))
    # The object frame of the model is not the asset's: carry it along.
    T_asset_model = np.linalg.inv(T0) @ volume.T_world_obj
    tracker = Tracker(volume, volume.T_world_obj, rng, TrackerConfig())
    ee_prev = T0
    errors, elapsed = [], 0.0
    noise_rng = np.random.default_rng(7)
    for T in poses:
        set_object_pose(body, T, world.client.id)
        frame = world.capture(rng)
        xi = np.concatenate(
            [noise_rng.normal(0, 0.0005, 3), noise_rng.normal(0, np.deg2rad(0.2), 3)]
        )
        ee = T @ se3_exp(xi)
        t0 = time.perf_counter()
        result = tracker.step(frame, ee_prev, ee)
        elapsed += time.perf_counter() - t0
        ee_prev = ee
        errors.append(pose_errors(result.T_world_obj @ np.linalg.inv(T_asset_model), T))
    errors = np.array(errors)
    return 1000 * errors[:, 0].mean(), errors[:, 1].mean(), n_frames / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=50)
    parser.add_argument("--track-frames", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    with SimWorld(with_robot=False) as world:
        ours_ms, render_ms, peer_ms, dist, roi, n_pts = iteration_speed(world, rng)
        rows, register_s, true_negative = registration(world, args.poses, rng)
        track_mm, track_deg, track_fps = tracking(world, args.track_frames, rng)
    success = float(np.mean([r[0] for r in rows.values()]))
    strict = float(np.mean([r[1] for r in rows.values()]))
    partial = float(np.mean([r[2] for r in rows.values()]))
    print(
        f"one iteration, 625 particles, object at {dist:.2f} m, RoI {roi[2]}x{roi[3]}, "
        f"{n_pts} model points"
    )
    print(f"{'':28s} {'value':>10s}")
    print(f"{'ms per iteration (ours)':28s} {ours_ms:10.1f}")
    print(f"{'  of which render + score':28s} {render_ms:10.1f}")
    print(f"{'ms per iteration (numpy)':28s} {peer_ms:10.1f}")
    print(f"{'speedup':28s} {peer_ms / ours_ms:10.1f}")
    print(f"registration over {args.poses} poses per object (full / strict / one-side model)")
    for name, (a, b, c) in rows.items():
        print(f"  {name:26s} {a:6.2f} {b:6.2f} {c:6.2f}")
    print(f"{'median s per registration':28s} {register_s:10.2f}")
    print(f"{'wrong model rejected':28s} {true_negative:10.2f}")
    print(
        f"tracking {args.track_frames} frames: {track_mm:.1f} mm, {track_deg:.1f} deg, "
        f"{track_fps:.1f} fps"
    )
    print(
        json.dumps(
            {
                "ms_per_iter": ours_ms,
                "render_score_ms": render_ms,
                "peer_ms_per_iter": peer_ms,
                "speedup": peer_ms / ours_ms,
                "register_success": success,
                "register_success_strict": strict,
                "register_success_partial": partial,
                "register_s": register_s,
                "reject_true_negative": true_negative,
                "track_err_mm": track_mm,
                "track_err_deg": track_deg,
                "track_fps": track_fps,
            }
        )
    )


if __name__ == "__main__":
    main()
