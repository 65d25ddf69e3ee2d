"""The work cell's static geometry, as the robot's configuration describes it.

Everything in the cell that does not move: the table, the torso, the camera's
mast and housing, and the target bin. A real robot has the same description
from its cell configuration; the simulator builds its bodies from it, and the
planner checks collisions against it. All boxes are axis-aligned in their own
frame and given in the world frame (see :mod:`lifelong_manip.robot.layout`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.grid_boxes import depth_pixels_in_boxes
from .camera import default_camera
from .layout import SceneLayout
from .region import TargetRegion

__all__ = ["FLOOR_Z", "CellBox", "StaticCell"]

#: Height of the floor below the table top (m).
FLOOR_Z = -0.75


@dataclass(frozen=True)
class CellBox:
    """One static box of the cell.

    Attributes
    ----------
    name : str
        ``"table"``, ``"torso"``, ``"camera_arm"``, ``"camera"`` or a bin part
        (``"bin_floor"``, ``"bin_wall_x+"``, ...).
    body : str
        The rigid body it belongs to (the bin's parts all belong to ``"bin"``).
    half_extents : (3,) float64
        Half sizes along the box's axes (m).
    T_world_box : (4, 4) float64
        Pose of the box's centre.
    rgba : (4,) float
        Colour, for drawing.
    """

    name: str
    body: str
    half_extents: np.ndarray
    T_world_box: np.ndarray
    rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)

    def contains(self, points_world: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether world points ``(n, 3)`` lie in the box grown by ``margin``: ``(n,) bool``."""
        points = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        local = (points - self.T_world_box[:3, 3]) @ self.T_world_box[:3, :3]
        return np.all(np.abs(local) <= self.half_extents + margin, axis=1)


def _box(name, body, half, centre, rgba, R=None) -> CellBox:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = centre
    return CellBox(name, body, np.asarray(half, dtype=np.float64), T, tuple(rgba))


@dataclass(frozen=True)
class StaticCell:
    """The static boxes of a layout and its target region.

    Attributes
    ----------
    layout : SceneLayout
    region : TargetRegion
    boxes : tuple of CellBox
    floor_z : float
    """

    layout: SceneLayout
    region: TargetRegion
    boxes: tuple[CellBox, ...]
    floor_z: float = FLOOR_Z

    @classmethod
    def from_layout(cls, layout: SceneLayout | None = None) -> StaticCell:
        """The cell of a layout (default: :class:`SceneLayout`)."""
        L = layout or SceneLayout()
        tx, ty, tz = L.table_size
        sx, sy, sz = L.torso_size
        eye = np.asarray(L.camera_eye, dtype=np.float64)
        mast_top = eye[2] + 0.05
        mast_x = L.torso_center_xy[0] + sx / 2
        # The camera housing sits just behind the optical centre so it never occludes the view.
        back = eye - 0.035 * default_camera(L).T_world_cam[:3, 2]
        boxes = [
            _box(
                "table",
                "table",
                (tx / 2, ty / 2, tz / 2),
                (L.table_x_min + tx / 2, 0.0, -tz / 2),
                (0.78, 0.74, 0.68, 1.0),
            ),
            _box(
                "torso",
                "torso",
                (sx / 2, sy / 2, sz / 2),
                (*L.torso_center_xy, FLOOR_Z + sz / 2),
                (0.25, 0.27, 0.3, 1.0),
            ),
            _box(
                "camera_arm",
                "camera_arm",
                ((eye[0] - mast_x) / 2 + 0.02, 0.015, 0.015),
                ((eye[0] + mast_x) / 2 - 0.03, 0.0, mast_top),
                (0.2, 0.2, 0.22, 1.0),
            ),
            _box("camera", "camera", (0.013, 0.031, 0.031), back, (0.1, 0.1, 0.1, 1.0)),
        ]
        region = TargetRegion.from_layout(L)
        T = region.T_world_region
        for name, half, centre in region.wall_boxes():
            boxes.append(
                _box(
                    name,
                    "bin",
                    half,
                    T[:3, :3] @ centre + T[:3, 3],
                    (0.55, 0.42, 0.3, 1.0),
                    T[:3, :3],
                )
            )
        return cls(L, region, tuple(boxes))

    def pixel_mask(
        self, camera: CameraModel, depth: np.ndarray, margin: float = 0.006
    ) -> np.ndarray:
        """Which pixels see the static cell: ``(H, W) bool``.

        A valid pixel whose point (world frame) lies in one of :attr:`boxes`
        grown by ``margin`` (m) shows the table, the bin or another static part,
        not a held object: depth noise and calibration error are what the margin
        covers.

        Parameters
        ----------
        camera : CameraModel
            The camera that took ``depth`` (intrinsics and pose).
        depth : (H, W) float
            Metres; 0 or NaN is invalid (never in the mask).
        margin : float
            Metres, >= 0.
        """
        if margin < 0:
            raise ValueError(f"margin must be >= 0, got {margin}")
        depth = np.asarray(depth)
        if depth.shape != camera.shape:
            raise ValueError(f"depth must have shape {camera.shape}, got {depth.shape}")
        boxes = [(b.T_world_box, b.half_extents + margin) for b in self.boxes]
        return depth_pixels_in_boxes(depth, camera.K, camera.T_world_cam, boxes)

    def body_names(self) -> tuple[str, ...]:
        """The static bodies, in order of first appearance (``"table"``, ..., ``"bin"``)."""
        return tuple(dict.fromkeys(b.body for b in self.boxes))

    def boxes_of(self, body: str) -> list[CellBox]:
        """The boxes that make up one static body."""
        found = [b for b in self.boxes if b.body == body]
        if not found:
            raise ValueError(f"unknown static body {body!r}; known: {list(self.body_names())}")
        return found
