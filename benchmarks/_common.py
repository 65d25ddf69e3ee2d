"""What several benchmarks share: the machine they ran on, the in-hand sequence."""

from __future__ import annotations

import numpy as np

from lifelong_manip.experiments.machine import cpu_model, machine
from lifelong_manip.geometry.se3 import make_transform, rotation_about_axis

__all__ = ["cpu_model", "machine", "turn_poses"]


def turn_poses(T0: np.ndarray, n_frames: int) -> list[np.ndarray]:
    """The in-hand sequence ``n_frames x (4, 4)`` from the pose ``T0 (4, 4)``.

    Lift to 0.3 m in front of the camera in the first fifth, then turn 180
    degrees about the vertical (``bench_pose.py`` and ``bench_baseline.py``).
    """
    lift = np.array([0.40, 0.0, 0.30]) - T0[:3, 3]
    n_lift = max(n_frames // 5, 1)
    poses = []
    for k in range(1, n_frames + 1):
        a = min(k / n_lift, 1.0)
        turn = max(k - n_lift, 0) / max(n_frames - n_lift, 1) * np.pi
        R = rotation_about_axis(np.array([0.0, 0.0, 1.0]), turn) @ T0[:3, :3]
        poses.append(make_transform(R, T0[:3, 3] + a * lift))
    return poses
