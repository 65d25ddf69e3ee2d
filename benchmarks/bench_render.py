"""Milliseconds per RGB-D frame with the EGL plugin and with TinyRenderer, same scene, same run.

Usage: python benchmarks/bench_render.py [--frames 20] [--task 0] [--seed 0]

Both worlds are built in this process (the EGL plugin is per pybullet client)
with the same task object, and render the torso camera's 640x480 frame. The
time per frame covers rendering alone (``render``) and a full noisy capture
(``capture``: render plus the depth and colour noise model). The last line is
a JSON object with ``egl_ms`` and ``tiny_ms`` (full captures) and their ratio.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from lifelong_manip.sim.tasks import paper_protocol
from lifelong_manip.sim.world import SimWorld


def _time_ms(fn, frames: int) -> float:
    fn()  # warm-up (first EGL frame allocates buffers)
    times = []
    for _ in range(frames):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--task", type=int, default=0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    task = paper_protocol(args.seed)[args.task]
    rows = {}
    for name in ("egl", "tiny"):
        try:
            world = SimWorld(renderer=name)
        except RuntimeError as err:
            print(f"{name}: not available ({err})")
            rows[name] = None
            continue
        with world:
            world.setup_task(task)
            rng = np.random.default_rng(0)
            render_ms = _time_ms(
                lambda w=world: w.sensor.render_perfect(w.client, False), args.frames
            )
            capture_ms = _time_ms(lambda w=world, r=rng: w.capture(r), args.frames)
            rows[name] = (render_ms, capture_ms)
    print(f"task {task.index}: {task.object_name}, 640x480, median of {args.frames} frames")
    print(f"{'renderer':10s} {'render ms':>10s} {'capture ms':>11s}")
    for name, row in rows.items():
        if row is None:
            print(f"{name:10s} {'n/a':>10s} {'n/a':>11s}")
        else:
            print(f"{name:10s} {row[0]:10.1f} {row[1]:11.1f}")
    egl = rows["egl"][1] if rows["egl"] else None
    tiny = rows["tiny"][1] if rows["tiny"] else None
    ratio = egl / tiny if egl and tiny else None
    print(json.dumps({"egl_ms": egl, "tiny_ms": tiny, "egl_over_tiny": ratio}))


if __name__ == "__main__":
    main()
