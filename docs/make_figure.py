"""Regenerate docs/scene.png: the work cell, the camera's colour image and its depth.

Usage: python docs/make_figure.py [--seed 0] [--task 0] [--out docs/scene.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from lifelong_manip.sim.export import depth_visualisation
from lifelong_manip.sim.tasks import paper_protocol, task_by_index
from lifelong_manip.sim.world import SimWorld


def main() -> None:
    """Render a task and write the three-panel picture."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--task", type=int, default=0)
    parser.add_argument("--out", default=str(Path(__file__).with_name("scene.png")))
    args = parser.parse_args()
    task = task_by_index(paper_protocol(args.seed), args.task)
    with SimWorld() as world:
        world.setup_task(task)
        frame = world.capture(np.random.default_rng(args.seed))
        overview = world.overview(640, 480)
    panels = [overview[..., ::-1], frame.rgb[..., ::-1], depth_visualisation(frame.depth)]
    gap = np.full((480, 8, 3), 255, np.uint8)
    image = np.concatenate([panels[0], gap, panels[1], gap, panels[2]], axis=1)
    image = cv2.resize(image, (image.shape[1] * 2 // 3, 320), interpolation=cv2.INTER_AREA)
    cv2.imwrite(args.out, image)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
