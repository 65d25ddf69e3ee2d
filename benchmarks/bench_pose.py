"""Pose figures: render + score speed against two peers, registration, rejection, tracking.

Usage: python benchmarks/bench_pose.py [--poses 4] [--real-poses 1] [--seed 1]
       [--track-fps 30] [--track-runs 3] [--skip-real] [--skip-track] [--calibrate]

Frames are simulated (noisy camera, segmentation from depth) and cached under
``--cache`` (default ``/tmp/lifelong_manip_bench_pose``), so that a second run or
a calibration does not render them again; the simulator's truth only scores.

- ``render_score_ms``: rendering and scoring 625 poses of the cracker box's full
  model in the RoI of its frame (``render_inliers``), median; ``numpy_ms`` the
  same poses, RoI and model points with ``peer_numpy_render.py`` (float32,
  back-face culling, z-buffer by sorting, threads), ``open3d_ms`` with Open3D's
  ``RaycastingScene`` on the true mesh (ray casting the RoI's pixels, compiled);
  ``speedup_numpy`` and ``speedup_open3d`` are peer / ours. ``render_scores_ms``:
  the same poses scored as registration's search weighs them (inliers and
  see-through pixels over the whole RoI, ``render_scores``; no peer does this
  work). ``ms_per_iter``: one whole iteration of Algorithm 1 (diffusion, rendering
  and scoring, resampling), timed in the particle filter's own loop.
- Registration, over ``--poses`` random resting poses of each built-in object
  (seed ``--seed``): ``accept_true_positive`` the fraction where the object's own
  full (ground-truth mesh) model is accepted, whatever its pose;
  ``accept_true_positive_partial`` the same for a model fused from the torso
  camera's first view of another pose of the object (one side only);
  ``reject_true_negative`` the fraction of wrong pairings (each other object's
  full model on the frame) that are rejected, ``reject_true_negative_partial``
  the same with the other objects' one-side models. ``register_success``: accepted full
  models within 1 cm and 10 degrees, the rotation error taken up to the object's
  declared proper symmetries (``ObjectAsset.symmetries``), over all poses;
  ``register_success_accepted`` the same over the accepted ones;
  ``register_success_adds`` within 1 cm ADD-S; ``register_success_partial`` the
  partial model's success (symmetric rotation). ``register_s``: median seconds of
  one registration of a right model, as timed when its trial ran (trials are
  cached with the frames).
- The same on the real YCB objects of ``--ycb`` (default ``../shared/ycb-dev``,
  skipped with a reason when missing): ``accept_true_positive_real`` (own mesh
  model) and ``reject_true_negative_real`` (every other object's mesh), over
  ``--real-poses`` poses each.
- ``--calibrate``: choose the rejection thresholds (``min_explained``,
  ``max_see_through`` and their ``_partial`` twins) on the built-ins' frames of
  ``--seed`` from the tests of every hypothesis checked, print them and the rates
  they give; report on another seed.
- ``track_err_mm``, ``track_err_deg``, ``track_fps``, ``track_frames``: the
  suction arm picks the cracker box by physics, lifts it and turns it 180 degrees
  in front of the camera (the planner's active perception), frames at
  ``--track-fps`` of robot time; from the grasp on, every frame is masked by the
  robot's model and the box tracked and fused from the arm's forward kinematics,
  as the pipeline does; ``--track-runs`` such runs, each on a new random pose of
  the box. Errors are means over all held frames against the simulator's truth;
  ``track_fps`` counts the mask, tracking and fusion, not the simulator;
  ``track_mask_ms`` is the mask's share per frame.
  ``track_model_mm``: the 90th percentile distance of the fused model's surface
  points from the true surface (layers fused at wrong poses lie off it).
  ``*_filter_only``: the same runs (same poses of the box) with the tracker
  fusing at the particle filter's pose, without the ICP refinement
  (``TrackerConfig.refine=None``, the paper's tracker). ``*_always_correct``:
  the same runs with every frame's fit taken over the hand's prediction
  (``TrackerConfig.correction_margin=None``).
  ``track_false_lost``: frames wrongly reported lost while held.
  ``track_lost_frame``: the cup then lets go while the arm turns back; the most
  frames the tracker took to report the box lost over the runs (-1: one never did).

The last line is one JSON object with these keys.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import time
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import trimesh

from _common import cpu_model  # benchmarks/ is on sys.path when run as a script
from lifelong_manip.baseline import TSDFEstimator
from lifelong_manip.geometry.camera import CameraModel
from lifelong_manip.geometry.chamfer import nearest_distances
from lifelong_manip.geometry.frame import RGBDFrame
from lifelong_manip.geometry.plane import Plane
from lifelong_manip.geometry.se3 import make_transform, transform_points
from lifelong_manip.geometry.so3 import random_rotations
from lifelong_manip.perception import find_table, segment_object
from lifelong_manip.pipeline import PipelineConfig
from lifelong_manip.planning import ManipulationPlanner, TaskPlan, execute_plan
from lifelong_manip.pose import (
    ParticleFilter,
    ParticleFilterConfig,
    add_s_distance,
    pose_errors,
    pose_success,
    roi_of_mask,
)
from lifelong_manip.sim.backend import SimRobot
from lifelong_manip.sim.objects import (
    BUILTIN_OBJECTS,
    builtin_object,
    load_user_object,
)
from lifelong_manip.sim.tasks import generate_tasks
from lifelong_manip.sim.world import SimWorld
from lifelong_manip.tsdf import TSDFVolume
from lifelong_manip.tsdf.render import SplatModel, render_inliers, render_scores
from lifelong_manip.tsdf.storage import load_volume, save_volume
from peer_numpy_render import render_and_score

logger = logging.getLogger("bench_pose")

_HERE = Path(__file__).resolve().parent
DEFAULT_YCB = _HERE.parent.parent / "shared" / "ycb-dev"
PARTIAL_TP_FLOOR = 0.93


# ------------------------------------------------------------------------ frames
def _save_frame(path: Path, frame, mask, table, truth) -> None:
    np.savez_compressed(
        path,
        rgb=frame.rgb,
        depth=frame.depth,
        camera=json.dumps(frame.camera.to_dict()),
        mask=mask,
        table=np.concatenate([table.normal, [table.d]]),
        truth=truth,
    )


def _load_frame(path: Path):
    data = np.load(path)
    camera = CameraModel.from_dict(json.loads(str(data["camera"])))
    frame = RGBDFrame(data["rgb"], data["depth"], camera)
    table = Plane(data["table"][:3], float(data["table"][3]))
    return frame, data["mask"], table, data["truth"]


def object_frames(world, asset, n_poses, seed, cache: Path):
    """``n_poses + 1`` noisy frames of one object at random resting poses (cached).

    Returns a list of ``(frame, mask, table, T_world_obj_true)``; the first is the
    view the partial model is fused from.
    """
    folder = cache / f"seed{seed}" / asset.name
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"{k:03d}.npz" for k in range(n_poses + 1)]
    if not all(p.exists() for p in paths):
        rng = np.random.default_rng([seed, sum(map(ord, asset.name))])
        tasks = generate_tasks({asset.name: n_poses + 1}, rng, world.layout, {asset.name: asset})
        for task, path in zip(tasks, paths, strict=True):
            if path.exists():
                continue
            body = world.setup_task(task, asset)
            frame = world.capture(rng)
            table = find_table(frame, rng)
            mask = segment_object(frame, table, workspace=world.layout.workspace())
            _save_frame(path, frame, mask, table, world.judge.object_pose(body))
    return [_load_frame(p) for p in paths]


def partial_model(frames, asset, cache: Path, seed: int):
    """The model fused from the first frame and its asset-frame offset ``T_asset_model``."""
    path = cache / f"seed{seed}" / asset.name / "partial.tsdf"
    frame, mask, table, truth = frames[0]
    volume = load_volume(path) if path.exists() else None
    if volume is None:
        volume = TSDFVolume.from_first_view(frame, mask, table)
        save_volume(volume, path)
    return volume, np.linalg.inv(truth) @ volume.T_world_obj


# ------------------------------------------------------------------------ speed
def _open3d_peer(mesh, Ts_cam_obj, K, roi, observed, threshold, batch=16):
    """Open3D ``RaycastingScene`` on the true mesh: inliers ``(P,)``, seconds (render + score).

    The RoI's rays of ``batch`` poses at a time are cast in one call (all threads).
    """
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)),
    )
    x0, y0, w, h = roi
    u, v = np.meshgrid(np.arange(x0, x0 + w), np.arange(y0, y0 + h))
    dirs = np.stack(
        [(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], -1
    ).reshape(-1, 3)
    obs = observed.reshape(-1)
    t0 = time.perf_counter()
    scores = np.zeros(len(Ts_cam_obj), np.int64)
    for s in range(0, len(Ts_cam_obj), batch):
        T_obj_cam = np.linalg.inv(Ts_cam_obj[s : s + batch])
        d = np.einsum("pij,nj->pni", T_obj_cam[:, :3, :3], dirs)  # object-frame rays
        o = np.broadcast_to(T_obj_cam[:, None, :3, 3], d.shape)
        rays = np.concatenate([o, d], -1).astype(np.float32).reshape(-1, 6)
        hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(len(d), -1)
        # The rays' camera z component is 1, so the hit distance t is the depth.
        scores[s : s + batch] = np.count_nonzero((obs > 0) & (np.abs(hit - obs) < threshold), 1)
    return scores, time.perf_counter() - t0


def speed(frames, rng, repeats=5, n_iterations=10):
    """Ms of render + score of 625 poses: ours, numpy peer, Open3D; and one iteration."""
    frame, mask, _, _ = frames[1]
    mesh = builtin_object("cracker_box").mesh
    model = SplatModel.from_mesh(mesh)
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
    K, thr = frame.camera.K, config.inlier_threshold
    points, normals = model.points.astype(np.float32), model.normals.astype(np.float32)

    def timed(fn):
        fn()
        out = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
        return 1000 * float(np.median(out))

    scene = np.where(frame.valid, frame.depth, 0)[y0 : y0 + h, x0 : x0 + w].astype(np.float32)
    t_iter = timed(
        lambda: pf._search(
            model, T_centre_obj, centre, radius, frame.camera, roi, observed, scene, rng
        )
    )
    ours_ms = timed(lambda: render_inliers(model, Ts, frame.camera, roi, observed, thr))
    margin = config.free_margin
    scores_ms = timed(
        lambda: render_scores(model, Ts, frame.camera, roi, observed, scene, thr, margin)
    )
    spacing = model.spacing
    peer_ms = timed(lambda: render_and_score(points, normals, Ts, K, roi, observed, thr, spacing))
    ours_w = render_inliers(model, Ts, frame.camera, roi, observed, thr)[0]
    peer_w = render_and_score(points, normals, Ts, K, roi, observed, thr, spacing)
    agree = float(np.corrcoef(ours_w, peer_w)[0, 1])
    try:
        _open3d_peer(mesh, Ts[:16], K, roi, observed, thr)
        runs = [_open3d_peer(mesh, Ts, K, roi, observed, thr) for _ in range(2)]
        o3d_ms = 1000 * float(np.median([t for _, t in runs]))
        o3d_w = runs[0][0]
        agree_o3d = float(np.corrcoef(ours_w, o3d_w)[0, 1])
    except ImportError as err:
        logger.warning("Open3D peer skipped: %s", err)
        o3d_ms, agree_o3d = float("nan"), float("nan")
    return {
        "ms_per_iter": t_iter / n_iterations,
        "render_score_ms": ours_ms,
        "render_scores_ms": scores_ms,
        "numpy_ms": peer_ms,
        "open3d_ms": o3d_ms,
        "speedup_numpy": peer_ms / ours_ms,
        "speedup_open3d": o3d_ms / ours_ms,
        "weights_corr_numpy": agree,
        "weights_corr_open3d": agree_o3d,
        "distance_m": float(np.linalg.norm(centre)),
        "roi": roi,
        "n_points": model.n_points,
    }


# ----------------------------------------------------------------- registration
def _trial(pf, model, frame, mask, table, rng):
    result = pf.estimate(model, frame, mask, table, rng)
    return result


def _checks(result):
    return [
        (c.explained, c.see_through, c.beta_free, c.beta_collide, c.residual, c.explained_tight)
        for c in result.checks
    ]


def _accepted(checks, cfg, partial=False):
    """The index of the first check passing ``cfg``'s thresholds, or -1."""
    need = cfg.min_explained_partial if partial else cfg.min_explained
    limit = cfg.max_see_through_partial if partial else cfg.max_see_through
    for i, (ex, st, bf, bc, *_) in enumerate(checks):
        if ex >= need and st < limit and bf < cfg.beta_free and bc < cfg.beta_collide:
            return i
    return -1


_THRESHOLDS = ("min_explained", "max_see_through", "min_explained_partial")
_THRESHOLDS += ("max_see_through_partial", "beta_free", "beta_collide")


def _search_key(cfg: ParticleFilterConfig, partial: bool) -> str:
    """The config without the rejection thresholds (and, for a complete model, without
    ``partial_retries``, which it does not use): trials depend on it only."""
    skip = _THRESHOLDS if partial else (*_THRESHOLDS, "partial_retries")
    fields = {k: v for k, v in vars(cfg).items() if k not in skip}
    return hashlib.sha256(repr(sorted(fields.items())).encode()).hexdigest()[:12]


def registration(assets, frames, partials, pf, seed, cache: Path, symmetric=True):
    """Every right and wrong pairing on every frame: a list of trial records.

    Each trial has its own seed (from the pairing), so a record can be cached
    (under ``cache``, keyed by the search's config) and thresholds re-applied
    without running the search again.
    """
    models = {name: SplatModel.from_mesh(a.mesh) for name, a in assets.items()}
    samples = {name: a.mesh.sample(2000, seed=0) for name, a in assets.items()}
    folders = {
        kind: cache / f"seed{seed}" / f"trials-{_search_key(pf.config, kind == 'partial')}"
        for kind in ("full", "partial")
    }
    for folder in folders.values():
        folder.mkdir(parents=True, exist_ok=True)
    trials = []
    for name, asset in assets.items():
        sym = getattr(asset, "symmetries", None)
        for index, (frame, mask, table, truth) in enumerate(frames[name][1:], start=1):
            for other in assets:
                kinds = [("full", models[other])]
                if partials is not None:
                    kinds.append(("partial", partials[other][0]))
                for kind, model in kinds:
                    key = f"{name}-{index:03d}-{other}-{kind}"
                    path = folders[kind] / f"{key}.json"
                    if path.exists():
                        trials.append(json.loads(path.read_text()))
                        continue
                    rng = np.random.default_rng([seed, zlib.crc32(key.encode())])
                    result = _trial(pf, model, frame, mask, table, rng)
                    rec = {
                        "object": name,
                        "model": other,
                        "kind": kind,
                        "right": other == name,
                        "seconds": result.seconds,
                        "checks": _checks(result),
                    }
                    # The pose of each checked hypothesis is scored (for recalibration).
                    if other == name:
                        rec["success"] = []
                        rec["success_adds"] = []
                        for T_cam in _checked_poses(result):
                            T = frame.camera.T_world_cam @ T_cam
                            if kind == "partial":
                                T = T @ np.linalg.inv(partials[name][1])
                            rec["success"].append(
                                bool(pose_success(T, truth, sym if symmetric else None))
                            )
                            rec["success_adds"].append(
                                bool(
                                    np.linalg.norm(T[:3, 3] - truth[:3, 3]) < 0.01
                                    and add_s_distance(samples[name], T, truth) < 0.01
                                )
                            )
                    path.write_text(json.dumps(rec))
                    trials.append(rec)
    return trials


def _checked_poses(result):
    return [c.T_cam_obj for c in result.checks]


def rates(trials, cfg):
    """Acceptance, rejection and success rates of trial records under ``cfg``'s thresholds."""
    out = {}
    for kind, suffix in (("full", ""), ("partial", "_partial")):
        right = [t for t in trials if t["right"] and t["kind"] == kind]
        wrong = [t for t in trials if not t["right"] and t["kind"] == kind]
        if not right:
            continue
        picks = [_accepted(t["checks"], cfg, kind == "partial") for t in right]
        acc = [p >= 0 for p in picks]
        ok = [p >= 0 and t["success"][p] for p, t in zip(picks, right, strict=True)]
        ok_adds = [p >= 0 and t["success_adds"][p] for p, t in zip(picks, right, strict=True)]
        out[f"accept_true_positive{suffix}"] = _mean(acc)
        out[f"register_success{suffix}"] = _mean(ok)
        out[f"register_success_accepted{suffix}"] = _mean(ok) / max(_mean(acc), 1e-9)
        out[f"register_success_adds{suffix}"] = _mean(ok_adds)
        rejected = [_accepted(t["checks"], cfg, kind == "partial") < 0 for t in wrong]
        out[f"reject_true_negative{suffix}"] = _mean(rejected)
    return out


def _mean(values):
    return float(np.mean(values)) if len(values) else float("nan")


def calibrate(trials, base: ParticleFilterConfig):
    """Thresholds that best separate right from wrong pairings on these trials.

    For complete (mesh) models and for partial (TSDF) models separately, over a
    grid of ``(min_explained, max_see_through)``: for complete models the pair
    maximising the smaller of the true-negative and the true-positive rate; for
    partial ones the pair maximising the true-negative rate among those that
    accept at least :data:`PARTIAL_TP_FLOOR` of the right ones (the goal, 0.90,
    and a margin). Among ties, the one in the middle of the plateau. Returns the
    tuned config and the plateau sizes.
    """
    tuned, ties = base, {}
    for kind, ex_name, st_name in (
        ("full", "min_explained", "max_see_through"),
        ("partial", "min_explained_partial", "max_see_through_partial"),
    ):
        group = [t for t in trials if t["kind"] == kind]
        if not group:
            continue
        suffix = "" if kind == "full" else "_partial"
        table = []
        for ex in np.round(np.arange(0.50, 1.0, 0.01), 2):
            for st in np.round(np.arange(0.02, 0.41, 0.01), 2):
                cfg = replace(base, **{ex_name: float(ex), st_name: float(st)})
                r = rates(group, cfg)
                tn, tp = r[f"reject_true_negative{suffix}"], r[f"accept_true_positive{suffix}"]
                if kind == "full":
                    score = min(tn, tp)
                else:  # the goal is on right partial models: keep it, reject what remains
                    score = tn if tp >= PARTIAL_TP_FLOOR else tp - 1.0
                table.append((score, float(ex), float(st)))
        top = max(row[0] for row in table)
        plateau = np.array([row[1:] for row in table if row[0] >= top - 1e-9])
        mid = np.argmin(np.sum((plateau - np.median(plateau, axis=0)) ** 2, axis=1))
        tuned = replace(tuned, **{ex_name: plateau[mid][0], st_name: plateau[mid][1]})
        ties[kind] = len(plateau)
    return tuned, ties


# --------------------------------------------------------------------- tracking
def _suction_look(planner, est, q_home):
    """The suction arm's pick of the estimate and a half turn in front of the camera."""
    arm = planner.suction_arm
    for T_obj_tool, T in planner._pick_poses(est, "suction"):
        p = planner._pick(est, arm, "suction", T_obj_tool, T, q_home)
        look = p and planner._active_perception(est, p)
        pick = look and planner._as_pick(est, p, q_home)
        if pick:
            return pick, look
    raise RuntimeError("no suction pick with a turn in front of the camera for the benchmark")


def tracking(fps: float, rng, variant: str = "ours"):
    """In-hand tracking as the pipeline sees it, on the cracker box.

    ``variant`` "filter_only": the tracker fuses at the particle filter's pose
    alone (``TrackerConfig.refine=None``, the paper's tracker), not at its ICP
    refinement; "always_correct": refined, but every frame's fit replaces the
    hand's prediction (``TrackerConfig.correction_margin=None``).

    The suction arm picks the box (physics), lifts it and turns it 180 degrees in
    front of the camera; every frame from the grasp on, the robot is masked out by
    its model and the box tracked and fused from the arm's forward kinematics
    (:class:`~lifelong_manip.baseline.TSDFEstimator`, as the pipeline does). Then
    the suction lets go while the arm turns back: the tracker must say it lost the
    box. Returns mean errors (mm, deg) against the simulator's truth, frames
    tracked, frames per second of masking + tracking + fusion, false "lost"
    reports while held, the frames it took to report the drop (-1: never), the
    mask's milliseconds per frame and the 90th percentile distance (mm) of the
    fused model's surface points from the true surface at the last held frame
    (layers fused at wrong poses lie off it, in the box's frame).
    """
    pipe = PipelineConfig()
    if variant == "filter_only":
        pipe = replace(pipe, tracker=replace(pipe.tracker, refine=None))
    elif variant == "always_correct":
        pipe = replace(pipe, tracker=replace(pipe.tracker, correction_margin=None))
    elif variant != "ours":
        raise ValueError(f"unknown tracking variant {variant!r}")
    with SimWorld() as world:
        robot = SimRobot(world, rng)
        robot.reset()
        task = generate_tasks({"cracker_box": 1}, rng, world.layout)[0]
        body = world.setup_task(task)
        model, camera = robot.model, robot.camera

        def robot_mask(frame):
            state = robot.joint_states()
            return model.pixel_mask(camera, state, frame.depth, dilate_px=pipe.mask_dilate_px)

        frame = robot.capture()
        table = find_table(frame, rng, exclude=robot_mask(frame))
        mask = segment_object(
            frame, table, exclude=robot_mask(frame), workspace=world.layout.workspace()
        )
        estimator = TSDFEstimator(rng, pipe.tsdf, pipe.tracker)
        estimator.initialize(frame, mask, table)
        T_asset_model = np.linalg.inv(world.judge.object_pose(body)) @ estimator.T_world_obj
        planner = ManipulationPlanner(model, robot.cell, camera, config=pipe.planner)
        arm = planner.suction_arm
        pick, look = _suction_look(planner, estimator.estimate(), planner.home[arm])
        held = [False]
        errors, elapsed, masking, lost = [], [0.0], [0.0], []

        def on_hold(a, holding):
            held[0] = holding
            if holding:
                estimator.grasped(model.tool_pose(a, robot.joint_states().joints[a]))

        def on_frame(frame, state):
            if not held[0]:
                return True
            t0 = time.perf_counter()
            mask_r = model.pixel_mask(camera, state, frame.depth, dilate_px=pipe.mask_dilate_px)
            masking[0] += time.perf_counter() - t0
            result = estimator.update(frame, model.tool_pose(arm, state.joints[arm]), mask_r)
            elapsed[0] += time.perf_counter() - t0
            lost.append(bool(result.lost))
            truth = world.judge.object_pose(body)
            errors.append(pose_errors(result.T_world_obj @ np.linalg.inv(T_asset_model), truth))
            return True

        done = execute_plan(robot, TaskPlan(True, [pick, look]), on_frame, fps, on_hold)
        if not done.success:
            raise RuntimeError(f"the benchmark's pick and turn failed: {done.reason}")
        held_frames = len(lost)
        # Knocked out of the hand: the cup lets go while the arm turns back.
        robot.suction_off()
        after = [0]

        def on_drop(frame, state):
            on_frame(frame, state)
            after[0] += 1
            return not lost[-1]

        # The model against the true surface, in the box's frame (the model's frame
        # is T_asset_model in it, exactly: the model was built at that pose).
        points, _, _ = estimator.volume.surface_points()
        truth_points, _ = trimesh.sample.sample_surface_even(
            world.judge.object_mesh(body, frame="object"), 100_000, seed=0
        )
        off = nearest_distances(transform_points(T_asset_model, points), truth_points)
        model_mm = 1000 * np.quantile(off, 0.9)
        robot.follow_path(arm, look.turn[::-1], on_drop, fps)
    errors = np.array(errors[:held_frames])
    return (
        1000 * errors[:, 0].mean(),
        errors[:, 1].mean(),
        held_frames,
        held_frames / elapsed[0],
        int(sum(lost[:held_frames])),
        after[0] if lost[-1] else -1,
        1000 * masking[0] / max(len(lost), 1),
        float(model_mm),
    )


def tracking_pairs(fps: float, rng, n_runs: int, max_tries: int = 20):
    """``n_runs`` :func:`tracking` runs of each variant, pose for pose.

    Each run shares a seed (the same pose of the box and the same noise until
    the trackers differ); a seed whose pose has no suction pick with a turn in
    front of the camera is skipped. Returns the lists of results of ours, of the
    filter only and of the tracker that always takes the fit.
    """
    runs, plain, always = [], [], []
    for _ in range(max_tries):
        if len(runs) == n_runs:
            break
        seed = int(rng.integers(0, 2**31))
        try:
            refined = tracking(fps, np.random.default_rng(seed))
        except RuntimeError as err:
            if "no suction pick" not in str(err):
                raise
            continue
        runs.append(refined)
        plain.append(tracking(fps, np.random.default_rng(seed), "filter_only"))
        always.append(tracking(fps, np.random.default_rng(seed), "always_correct"))
    if len(runs) < n_runs:
        raise RuntimeError(f"only {len(runs)} of {n_runs} poses allowed the benchmark's pick")
    return runs, plain, always


# ------------------------------------------------------------------------- main


def _ycb_assets(folder: Path):
    if not folder.is_dir():
        return None, f"{folder} is missing"
    assets = {}
    for sub in sorted(folder.iterdir()):
        if sub.is_dir() and not sub.name.startswith("."):
            asset = load_user_object(sub)
            assets[asset.name] = asset
    if not assets:
        return None, f"{folder} holds no object folders"
    return assets, ""


def run_registration(world, assets, n_poses, seed, cache, pf, partial=True):
    frames = {name: object_frames(world, a, n_poses, seed, cache) for name, a in assets.items()}
    partials = None
    if partial:
        partials = {n: partial_model(frames[n], a, cache, seed) for n, a in assets.items()}
    return frames, registration(assets, frames, partials, pf, seed, cache)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=4)
    parser.add_argument("--real-poses", type=int, default=1)
    parser.add_argument("--track-fps", type=float, default=30.0)
    parser.add_argument("--track-runs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/lifelong_manip_bench_pose"))
    parser.add_argument("--ycb", type=Path, default=DEFAULT_YCB)
    parser.add_argument("--skip-real", action="store_true")
    parser.add_argument("--skip-track", action="store_true")
    parser.add_argument("--calibrate", action="store_true")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    rng = np.random.default_rng(args.seed)
    pf = ParticleFilter()
    cfg = pf.config
    out: dict = {}
    builtins = {name: builtin_object(name) for name in BUILTIN_OBJECTS}
    with SimWorld(with_robot=False) as world:
        frames, trials = run_registration(world, builtins, args.poses, args.seed, args.cache, pf)
        real_trials, real_reason = None, ""
        if not args.skip_real:
            ycb, real_reason = _ycb_assets(args.ycb)
            if ycb is not None:
                _, real_trials = run_registration(
                    world, ycb, args.real_poses, args.seed, args.cache, pf, partial=False
                )
        if not args.calibrate:
            out.update(speed(frames["cracker_box"], rng))

    if not args.calibrate and not args.skip_track:
        # Each run with and without the ICP refinement, on the same pose of the box.
        runs, plain, always = tracking_pairs(args.track_fps, rng, args.track_runs)
        frames_held = [r[2] for r in runs]
        plain_held = [r[2] for r in plain]
        always_held = [r[2] for r in always]
        out.update(
            track_err_mm_always_correct=float(
                np.average([r[0] for r in always], weights=always_held)
            ),
            track_err_deg_always_correct=float(
                np.average([r[1] for r in always], weights=always_held)
            ),
            track_model_mm_always_correct=float(np.mean([r[7] for r in always])),
        )
        out.update(
            track_model_mm=float(np.mean([r[7] for r in runs])),
            track_err_mm_filter_only=float(np.average([r[0] for r in plain], weights=plain_held)),
            track_err_deg_filter_only=float(np.average([r[1] for r in plain], weights=plain_held)),
            track_model_mm_filter_only=float(np.mean([r[7] for r in plain])),
            track_fps_filter_only=float(sum(plain_held) / sum(r[2] / r[3] for r in plain)),
        )
        out.update(
            track_err_mm=float(np.average([r[0] for r in runs], weights=frames_held)),
            track_err_deg=float(np.average([r[1] for r in runs], weights=frames_held)),
            track_frames=int(sum(frames_held)),
            track_fps=float(sum(frames_held) / sum(r[2] / r[3] for r in runs)),
            track_false_lost=int(sum(r[4] for r in runs)),
            track_lost_frame=int(max(r[5] for r in runs) if all(r[5] > 0 for r in runs) else -1),
            track_runs=args.track_runs,
            track_mask_ms=float(np.mean([r[6] for r in runs])),
        )
    cache_file = args.cache / f"trials-seed{args.seed}.json"
    cache_file.write_text(json.dumps({"builtin": trials, "real": real_trials}))
    if args.calibrate:
        tuned, ties = calibrate(trials, cfg)  # the built-ins only
        names = ("min_explained", "max_see_through", "min_explained_partial")
        names += ("max_see_through_partial",)
        chosen = {n: getattr(tuned, n) for n in names}
        print(f"calibrated on seed {args.seed}: {chosen} (plateau sizes {ties})")
        out.update(rates(trials, tuned))
        if real_trials:
            r = rates(real_trials, tuned)
            out.update(
                accept_true_positive_real=r["accept_true_positive"],
                reject_true_negative_real=r["reject_true_negative"],
            )
        out.update(chosen, calibration_seed=args.seed)
        print(json.dumps(out))
        return
    out.update(rates(trials, cfg))
    out["register_s"] = float(np.median([t["seconds"] for t in trials if t["right"]]))
    if real_trials:
        r = rates(real_trials, cfg)
        out.update(
            accept_true_positive_real=r["accept_true_positive"],
            reject_true_negative_real=r["reject_true_negative"],
            register_success_real_adds=r["register_success_adds"],
        )
    else:
        print(f"real objects skipped: {real_reason or '--skip-real'}")
    print(f"CPU: {cpu_model()}, {os.cpu_count()} logical cores")
    print(
        f"render + score 625 poses, object at {out['distance_m']:.2f} m, RoI "
        f"{out['roi'][2]}x{out['roi'][3]}, {out['n_points']} model points"
    )
    for key in (
        "render_score_ms",
        "render_scores_ms",
        "numpy_ms",
        "open3d_ms",
        "speedup_numpy",
        "speedup_open3d",
    ):
        print(f"  {key:34s} {out[key]:10.2f}")
    print(f"  {'ms_per_iter (whole iteration)':34s} {out['ms_per_iter']:10.2f}")
    print(f"registration, seed {args.seed}, {args.poses} poses per built-in object")
    for key in sorted(k for k in out if k.startswith(("accept", "reject", "register"))):
        print(f"  {key:34s} {out[key]:10.3f}")
    if "track_fps" in out:
        print(
            f"tracking {out['track_frames']} frames in the suction ({out['track_runs']} runs): "
            f"{out['track_err_mm']:.1f} mm, {out['track_err_deg']:.1f} deg, "
            f"{out['track_fps']:.1f} fps (the mask {out['track_mask_ms']:.1f} ms of each frame); "
            "knocked out of the "
            f"hand: reported lost after {out['track_lost_frame']} frames "
            f"({out['track_false_lost']} false alarms before)"
        )
        print(f"  {'':34s} {'refined by ICP':>16s} {'filter only':>12s} {'always fit':>12s}")
        for key in ("track_err_mm", "track_err_deg"):
            print(
                f"  {key:34s} {out[key]:16.2f} {out[key + '_filter_only']:12.2f} "
                f"{out[key + '_always_correct']:12.2f}"
            )
        print(
            f"  {'track_model_mm (model off surface, q90)':34s} {out['track_model_mm']:16.2f} "
            f"{out['track_model_mm_filter_only']:12.2f} "
            f"{out['track_model_mm_always_correct']:12.2f}"
        )
        print(f"  {'track_fps':34s} {out['track_fps']:16.1f} {out['track_fps_filter_only']:12.1f}")
    out.pop("roi")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
