"""The baseline (Mitash et al. 2020) against the proposed system, on the same simulated views.

Usage: python benchmarks/bench_baseline.py [--seed 1] [--ap-frames 40] [--track-frames 300]
       [--objects cracker_box,sugar_box,...] [--skip-track]

Both systems see the same noisy frames (``SimWorld`` without the robot, the
object placed by the script; the simulator's truth only places and scores).

- **Representation** (each built-in object at a random resting pose of seed
  ``--seed``): both models are initialised from the torso camera's first view
  (segmentation from depth, ``find_table``); then an active-perception turn,
  the object lifted to 0.3 m in front of the camera and turned 180 degrees about
  z in ``--ap-frames`` frames, is fused into both at the true poses, so that the
  figures compare the representations alone (the trackers are measured below).
  ``u_volume_ratio_first`` and ``u_volume_ratio_after_ap``: the baseline's
  conservative volume (occupied + unseen cells) over the TSDF model's U, mean
  over the objects. ``chamfer_mm_baseline`` and ``chamfer_mm_proposed``: mean
  distance from each one's observed surface S (the occupied cells' points; the
  TSDF's zero crossings) to the true mesh, after the turn; ``chamfer_gt_mm_*``
  the other side (the paper's one-sided D, from the mesh's samples to S), which
  also counts what was never seen. ``update_ms_baseline``,
  ``update_ms_proposed``: median time of one frame's fusion into each
  representation during the turn; ``init_ms_*`` the first view's
  initialisation; ``mib_*`` the memory of the grids.
- **Tracking**: the in-hand sequence of ``benchmarks/bench_pose.py``'s
  ``tracking()``, built the same way (the cracker box lifted to 0.3 m in front of
  the camera in the first fifth of ``--track-frames`` frames, then turned 180
  degrees about z; the hand's forward kinematics err by 0.5 mm and 0.2 degrees
  per frame), rendered once and given to both trackers:
  ``icp_track_err_mm``, ``icp_track_err_deg``, ``icp_track_fps`` (the
  baseline's ICP and grid fusion) next to ``track_err_mm``, ``track_err_deg``,
  ``track_fps`` (the proposed particle-filter tracker and TSDF fusion), fps of
  tracking and fusion, not the simulator; ``icp_track_failed`` frames the ICP
  refused (the pose then follows the hand), ``track_lost``, ``icp_track_lost``
  whether a tracker lost the object, and each one's ``u_volume_*_tracked`` and
  ``chamfer_mm_*_tracked`` after the tracked sequence.

The last line is one JSON object with these keys.
"""

from __future__ import annotations

import argparse
import json
import logging
import time

import numpy as np
import trimesh

from _common import machine, turn_poses  # benchmarks/ is on sys.path when run as a script
from lifelong_manip.baseline import (
    OccupancyConfig,
    OccupancyEstimator,
    OccupancyGrid,
    TSDFEstimator,
)
from lifelong_manip.geometry.chamfer import nearest_distances
from lifelong_manip.geometry.se3 import (
    invert_transform,
    se3_exp,
)
from lifelong_manip.perception import find_table, segment_object
from lifelong_manip.pose import pose_errors
from lifelong_manip.sim.objects import BUILTIN_OBJECTS, builtin_object, set_object_pose
from lifelong_manip.sim.tasks import generate_tasks
from lifelong_manip.sim.world import SimWorld
from lifelong_manip.tsdf import TSDFConfig, TSDFVolume

logger = logging.getLogger("bench_baseline")


def _mesh_samples(mesh: trimesh.Trimesh, n: int = 40000) -> np.ndarray:
    points, _ = trimesh.sample.sample_surface_even(mesh, n, seed=0)
    return np.asarray(points)


def _chamfers(surface_model: np.ndarray, T_asset_model: np.ndarray, gt: np.ndarray):
    """(S to mesh, mesh to S) mean distances in mm; NaN for an empty S."""
    if len(surface_model) == 0:
        return float("nan"), float("nan")
    p = surface_model @ T_asset_model[:3, :3].T + T_asset_model[:3, 3]
    return 1000 * nearest_distances(p, gt).mean(), 1000 * nearest_distances(gt, p).mean()


def _box_mask(depth, camera, T_world_obj, lo, hi) -> np.ndarray:
    """Valid pixels whose points lie in the box ``[lo, hi]`` of the object frame."""
    pts = camera.depth_to_points(depth, frame="world")
    v, u = np.nonzero(depth > 0)
    T = invert_transform(T_world_obj)
    q = pts @ T[:3, :3].T + T[:3, 3]
    inside = np.all((q >= lo) & (q <= hi), axis=1)
    mask = np.zeros(depth.shape, bool)
    mask[v[inside], u[inside]] = True
    return mask


# ---------------------------------------------------------------- representation
def representation(world, name: str, seed: int, n_frames: int) -> dict:
    rng = np.random.default_rng([seed, sum(map(ord, name))])
    asset = builtin_object(name)
    gt = _mesh_samples(asset.mesh)
    task = generate_tasks({name: 1}, rng, world.layout, {name: asset})[0]
    body = world.setup_task(task, asset)
    T0 = world.judge.object_pose(body)
    frame = world.capture(rng)
    table = find_table(frame, rng)
    mask = segment_object(frame, table, workspace=world.layout.workspace())
    t0 = time.perf_counter()
    volume = TSDFVolume.from_first_view(frame, mask, table)
    t1 = time.perf_counter()
    grid = OccupancyGrid.from_first_view(frame, mask, table)
    t2 = time.perf_counter()
    out = {
        "name": name,
        "u_first_tsdf": volume.conservative_volume(),
        "u_first_grid": grid.conservative_volume(),
        "init_ms_proposed": 1000 * (t1 - t0),
        "init_ms_baseline": 1000 * (t2 - t1),
        "mib_proposed": volume.nbytes / 2**20,
        "mib_baseline": grid.nbytes / 2**20,
        "true_volume": float(abs(asset.mesh.volume)),
    }
    # Frames of the model frames at the true poses (each model's frame moves with the object).
    Tv = invert_transform(T0) @ volume.T_world_obj
    Tg = invert_transform(T0) @ grid.T_world_obj
    tv, tg = [], []
    for T in turn_poses(T0, n_frames):
        set_object_pose(body, T, world.client.id)
        f = world.capture(rng)
        cam = f.camera
        T_wv, T_wg = T @ Tv, T @ Tg
        mv = _box_mask(f.depth, cam, T_wv, *volume.bounds)
        mg = _box_mask(f.depth, cam, T_wg, *grid.bounds)
        a = time.perf_counter()
        volume.integrate(f.depth, cam, cam.T_cam_world @ T_wv, mask=mv, rgb=f.rgb)
        b = time.perf_counter()
        grid.integrate(f.depth, cam, cam.T_cam_world @ T_wg, mask=mg)
        c = time.perf_counter()
        tv.append(b - a)
        tg.append(c - b)
    out["u_ap_tsdf"] = volume.conservative_volume()
    out["u_ap_grid"] = grid.conservative_volume()
    out["update_ms_proposed"] = 1000 * float(np.median(tv))
    out["update_ms_baseline"] = 1000 * float(np.median(tg))
    out["chamfer_proposed"], out["chamfer_gt_proposed"] = _chamfers(
        volume.surface_points()[0], Tv, gt
    )
    out["chamfer_baseline"], out["chamfer_gt_baseline"] = _chamfers(
        grid.surface_points()[0], Tg, gt
    )
    out["n_surface_proposed"] = len(volume.surface_points()[0])
    out["n_surface_baseline"] = len(grid.surface_points()[0])
    return out


# ---------------------------------------------------------------------- tracking
def tracking(world, n_frames: int, seed: int) -> dict:
    """Both trackers on the same in-hand frames of the cracker box."""
    rng = np.random.default_rng(seed)
    asset = builtin_object("cracker_box")
    gt = _mesh_samples(asset.mesh)
    task = generate_tasks({"cracker_box": 1}, rng, world.layout)[0]
    body = world.setup_task(task)
    first = world.capture(rng)
    table = find_table(first, rng)
    mask = segment_object(first, table, workspace=world.layout.workspace())
    T0 = world.judge.object_pose(body)
    poses = turn_poses(T0, n_frames)
    noise_rng = np.random.default_rng(7)
    frames, ees = [], []
    for T in poses:
        set_object_pose(body, T, world.client.id)
        frames.append(world.capture(rng))
        xi = np.concatenate(
            [noise_rng.normal(0, 0.0005, 3), noise_rng.normal(0, np.deg2rad(0.2), 3)]
        )
        ees.append(T @ se3_exp(xi))
    out = {}
    systems = {
        "proposed": TSDFEstimator(np.random.default_rng(seed)),
        "baseline": OccupancyEstimator(np.random.default_rng(seed)),
    }
    for key, est in systems.items():
        est.initialize(first, mask, table)
        T_asset_model = invert_transform(T0) @ est.T_world_obj
        est.grasped(T0)
        errors, elapsed, failed, lost = [], 0.0, 0, False
        for f, ee, T in zip(frames, ees, poses, strict=True):
            t0 = time.perf_counter()
            r = est.update(f, ee)
            elapsed += time.perf_counter() - t0
            failed += not r.ok
            lost |= r.lost
            errors.append(pose_errors(r.T_world_obj @ invert_transform(T_asset_model), T))
        errors = np.array(errors)
        e = est.estimate()
        ch, _ = _chamfers(e.surface, T_asset_model, gt)
        prefix = "" if key == "proposed" else "icp_"
        out[f"{prefix}track_err_mm"] = 1000 * float(errors[:, 0].mean())
        out[f"{prefix}track_err_deg"] = float(errors[:, 1].mean())
        out[f"{prefix}track_fps"] = n_frames / elapsed
        out[f"{prefix}track_failed"] = int(failed)
        out[f"{prefix}track_lost"] = bool(lost)
        out[f"u_volume_{key}_tracked"] = e.volume
        out[f"chamfer_mm_{key}_tracked"] = ch
    return out


# -------------------------------------------------------------------------- main
def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--ap-frames", type=int, default=40)
    parser.add_argument("--track-frames", type=int, default=300)
    parser.add_argument("--objects", default=",".join(BUILTIN_OBJECTS))
    parser.add_argument("--skip-track", action="store_true")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    names = [n for n in args.objects.split(",") if n]
    # Compile the numba kernels outside the timings.
    rows = []
    with SimWorld(with_robot=False) as world:
        representation(world, names[0], args.seed + 1000, 2)
        for name in names:
            rows.append(representation(world, name, args.seed, args.ap_frames))
        track = {} if args.skip_track else tracking(world, args.track_frames, args.seed)
    print(f"CPU: {machine()}")
    print(
        f"representation, seed {args.seed}, first view + {args.ap_frames}-frame turn at the true "
        "poses (U in cm^3, Chamfer S->mesh / mesh->S in mm, times in ms, memory in MiB)"
    )
    head = (
        f"  {'object':16s} {'U1 grid':>8s} {'U1 tsdf':>8s} {'Uap grid':>8s} {'Uap tsdf':>8s} "
        f"{'ch grid':>11s} {'ch tsdf':>11s} {'upd grid':>8s} {'upd tsdf':>8s} "
        f"{'MiB grid':>8s} {'MiB tsdf':>8s}"
    )
    print(head)
    for r in rows:
        print(
            f"  {r['name']:16s} {r['u_first_grid'] * 1e6:8.0f} {r['u_first_tsdf'] * 1e6:8.0f} "
            f"{r['u_ap_grid'] * 1e6:8.0f} {r['u_ap_tsdf'] * 1e6:8.0f} "
            f"{r['chamfer_baseline']:5.1f}/{r['chamfer_gt_baseline']:5.1f} "
            f"{r['chamfer_proposed']:5.1f}/{r['chamfer_gt_proposed']:5.1f} "
            f"{r['update_ms_baseline']:8.1f} {r['update_ms_proposed']:8.1f} "
            f"{r['mib_baseline']:8.2f} {r['mib_proposed']:8.2f}"
        )

    def mean(key):
        return float(np.mean([r[key] for r in rows]))

    out = {
        "u_volume_ratio_first": float(
            np.mean([r["u_first_grid"] / r["u_first_tsdf"] for r in rows])
        ),
        "u_volume_ratio_after_ap": float(np.mean([r["u_ap_grid"] / r["u_ap_tsdf"] for r in rows])),
        "chamfer_mm_baseline": mean("chamfer_baseline"),
        "chamfer_mm_proposed": mean("chamfer_proposed"),
        "chamfer_gt_mm_baseline": mean("chamfer_gt_baseline"),
        "chamfer_gt_mm_proposed": mean("chamfer_gt_proposed"),
        "update_ms_baseline": mean("update_ms_baseline"),
        "update_ms_proposed": mean("update_ms_proposed"),
        "init_ms_baseline": mean("init_ms_baseline"),
        "init_ms_proposed": mean("init_ms_proposed"),
        "mib_baseline": mean("mib_baseline"),
        "mib_proposed": mean("mib_proposed"),
        "cell_mm_baseline": 1000 * OccupancyConfig().cell_size,
        "voxel_mm_proposed": 1000 * TSDFConfig().voxel_size,
    }
    out.update(track)
    if track:
        print(f"tracking, cracker box, {args.track_frames} in-hand frames (same frames for both):")
        t = track
        print(
            f"  baseline ICP:    {t['icp_track_err_mm']:6.1f} mm {t['icp_track_err_deg']:5.1f}"
            f" deg {t['icp_track_fps']:6.1f} fps, {t['icp_track_failed']} frames refused"
        )
        print(
            f"  proposed filter: {track['track_err_mm']:6.1f} mm {track['track_err_deg']:5.1f}"
            f" deg {track['track_fps']:6.1f} fps, {track['track_failed']} frames refused"
        )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
