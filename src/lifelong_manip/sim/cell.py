"""The work cell's static bodies, built from the robot's description of its cell.

:class:`~lifelong_manip.robot.cell.StaticCell` says where the table, torso,
camera mast and bin are; this module creates them as static pybullet bodies
(the bin as one body of five boxes) and adds the floor.
"""

from __future__ import annotations

import pybullet as p

from ..geometry.se3 import quaternion_from_rotation
from ..robot.cell import CellBox, StaticCell

__all__ = ["build_cell"]


def _create(boxes: list[CellBox], client: int) -> int:
    """One static body made of boxes; its frame is the first box's."""
    T0 = boxes[0].T_world_box
    R0t = T0[:3, :3].T
    half = [b.half_extents.tolist() for b in boxes]
    centres = [(R0t @ (b.T_world_box[:3, 3] - T0[:3, 3])).tolist() for b in boxes]
    quats = [quaternion_from_rotation(R0t @ b.T_world_box[:3, :3]).tolist() for b in boxes]
    col = p.createCollisionShapeArray(
        [p.GEOM_BOX] * len(boxes),
        halfExtents=half,
        collisionFramePositions=centres,
        collisionFrameOrientations=quats,
        physicsClientId=client,
    )
    vis = p.createVisualShapeArray(
        [p.GEOM_BOX] * len(boxes),
        halfExtents=half,
        visualFramePositions=centres,
        visualFrameOrientations=quats,
        rgbaColors=[list(b.rgba) for b in boxes],
        physicsClientId=client,
    )
    body = p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=T0[:3, 3].tolist(),
        baseOrientation=quaternion_from_rotation(T0[:3, :3]).tolist(),
        physicsClientId=client,
    )
    p.changeVisualShape(body, -1, specularColor=[0.05, 0.05, 0.05], physicsClientId=client)
    return body


def build_cell(cell: StaticCell, client: int) -> dict[str, int]:
    """Create the cell's static bodies and the floor; returns body ids by name."""
    bodies = {name: _create(cell.boxes_of(name), client) for name in cell.body_names()}
    floor = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    bodies["floor"] = p.createMultiBody(
        0, floor, -1, basePosition=[0, 0, cell.floor_z], physicsClientId=client
    )
    return bodies
