"""Where everything stands in the simulated work cell.

World frame: origin on the table top at the front edge, in front of the robot's
torso; x points away from the robot across the table, y to the robot's left,
z up. The table top is the plane ``z = 0``.

Default layout (metres)::

                 y
                 ^      left arm (suction) base (0.0, +0.30)
                 |
     torso ---- o-------------------> x      pick area x 0.33..0.58, y -0.14..0.14
     (camera on |                            handoff zone around (0.36, 0, 0.30)
      its mast) |                            target bin centred at (0.52, -0.34)
                 right arm (gripper) base (0.0, -0.30)

The camera sits on the torso mast at about 0.6 m above the table, looking down
at the pick area from about 0.7 m away.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["SceneLayout", "Box2D"]


@dataclass(frozen=True)
class Box2D:
    """An axis-aligned rectangle on the table, ``[x_min, x_max] x [y_min, y_max]`` (m)."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    def __post_init__(self) -> None:
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError(f"empty rectangle: {self}")

    @property
    def center(self) -> np.ndarray:
        """Centre ``(x, y)`` of the rectangle."""
        return np.array([(self.x_min + self.x_max) / 2, (self.y_min + self.y_max) / 2])

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Whether points ``(n, 2)`` lie inside, ``(n,) bool``."""
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        return (
            (xy[:, 0] >= self.x_min)
            & (xy[:, 0] <= self.x_max)
            & (xy[:, 1] >= self.y_min)
            & (xy[:, 1] <= self.y_max)
        )

    def grown(self, margin: float) -> Box2D:
        """The rectangle grown by ``margin`` on every side."""
        return Box2D(
            self.x_min - margin, self.x_max + margin, self.y_min - margin, self.y_max + margin
        )

    def grid(self, n: int) -> np.ndarray:
        """An ``n x n`` grid of points covering the rectangle, ``(n*n, 2)``."""
        xs = np.linspace(self.x_min, self.x_max, n)
        ys = np.linspace(self.y_min, self.y_max, n)
        return np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)


@dataclass(frozen=True)
class SceneLayout:
    """Positions and sizes of the work cell; see the module docstring for the frame.

    Attributes
    ----------
    table_size : (3,) float
        Table top extent along x, y and its thickness (m). The top is at z = 0.
    table_x_min : float
        x of the table's front edge (the robot's side).
    torso_center_xy : (2,) float
        Centre of the torso column.
    torso_size : (3,) float
        Torso box size (m); it stands on the floor below the table.
    arm_base_left, arm_base_right : (3,) float
        Positions of the two Panda bases (their link0 frame), facing +x.
    camera_eye, camera_target : (3,) float
        Camera optical centre and the point it looks at; the image "up" is +z.
    pick_area : Box2D
        Where the centres of task objects are placed.
    object_margin : float
        How far an object's footprint may reach beyond the pick area; the
        footprints stay within ``pick_area.grown(object_margin)``, clear of the bin.
    handoff_center : (3,) float
        Centre of the shared zone where the arms hand objects over, in front of
        the camera. ``handoff_radius`` is its size.
    bin_center_xy : (2,) float
        Centre of the target bin on the table.
    bin_inner_size : (3,) float
        Inner size of the bin along x, y, z (m). The default is shallower than any
        of the built-in objects standing up is tall, so each must lie down in it, and
        wide enough for the parallel gripper's hand (about 0.21 m across) to place
        an object lying down.
    bin_wall : float
        Thickness of the bin's walls and floor.
    """

    table_size: tuple[float, float, float] = (1.0, 1.5, 0.04)
    table_x_min: float = -0.05
    torso_center_xy: tuple[float, float] = (-0.42, 0.0)
    torso_size: tuple[float, float, float] = (0.16, 0.26, 1.45)
    arm_base_left: tuple[float, float, float] = (0.0, 0.30, 0.0)
    arm_base_right: tuple[float, float, float] = (0.0, -0.30, 0.0)
    camera_eye: tuple[float, float, float] = (0.02, 0.0, 0.62)
    camera_target: tuple[float, float, float] = (0.45, -0.09, 0.0)
    pick_area: Box2D = field(default_factory=lambda: Box2D(0.33, 0.58, -0.14, 0.14))
    object_margin: float = 0.06
    handoff_center: tuple[float, float, float] = (0.36, 0.0, 0.30)
    handoff_radius: float = 0.05
    bin_center_xy: tuple[float, float] = (0.52, -0.34)
    bin_inner_size: tuple[float, float, float] = (0.27, 0.24, 0.17)
    bin_wall: float = 0.01

    def workspace(self, height: float = 0.45) -> tuple[np.ndarray, np.ndarray]:
        """World box ``(lo (3,), hi (3,))`` where task objects stand: the objects' area
        above the table up to ``height``. Perception uses it to ignore the bin.
        """
        area = self.pick_area.grown(self.object_margin)
        return (
            np.array([area.x_min, area.y_min, -0.02]),
            np.array([area.x_max, area.y_max, height]),
        )

    def __post_init__(self) -> None:
        if any(s <= 0 for s in self.bin_inner_size):
            raise ValueError(f"bin_inner_size must be positive, got {self.bin_inner_size}")
        if self.bin_wall <= 0:
            raise ValueError(f"bin_wall must be positive, got {self.bin_wall}")
