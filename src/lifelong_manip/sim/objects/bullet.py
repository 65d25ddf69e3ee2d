"""Creating and posing pybullet bodies for :class:`ObjectAsset` objects.

pybullet reports and resets a body's base pose as the pose of its inertial frame. The
bodies made here use the object frame as their inertial frame, so
``getBasePositionAndOrientation`` gives ``T_world_obj`` directly (centre of mass at the
object frame origin, see :attr:`ObjectAsset.inertia`). :func:`get_object_pose` and
:func:`set_object_pose` are the same as (4, 4) matrices, and also correct for bodies
whose inertial frame differs.
"""

from __future__ import annotations

import logging

import numpy as np
import pybullet

from lifelong_manip.geometry.se3 import transform_from_quaternion, transform_to_quaternion
from lifelong_manip.sim.objects.asset import ObjectAsset

logger = logging.getLogger(__name__)

LATERAL_FRICTION = 0.8
ROLLING_FRICTION = 0.001  # m; resists rolling so that round parts come to rest
SPINNING_FRICTION = 0.001  # m; resists spinning about the contact normal


def _position_quaternion(pose: np.ndarray) -> tuple[list[float], list[float]]:
    """Split a (4, 4) pose into a position and a pybullet quaternion (x, y, z, w)."""
    quat, position = transform_to_quaternion(np.asarray(pose, dtype=np.float64).reshape(4, 4))
    return position.tolist(), quat.tolist()


def _pose(position, quaternion) -> np.ndarray:
    """(4, 4) pose from a position and a pybullet quaternion (x, y, z, w)."""
    return transform_from_quaternion(np.asarray(quaternion, dtype=np.float64), position)


def create_object_body(
    asset: ObjectAsset,
    T_world_obj: np.ndarray,  # noqa: N803 (robotics frame notation)
    client_id: int,
    lateral_friction: float = LATERAL_FRICTION,
    rolling_friction: float = ROLLING_FRICTION,
    spinning_friction: float = SPINNING_FRICTION,
) -> int:
    """Add an object to a pybullet world as a dynamic rigid body.

    Visual: the textured OBJ of the asset, its texture applied explicitly
    (``loadTexture`` + ``changeVisualShape``); collision: a compound of the convex pieces;
    a URDF asset is loaded with ``loadURDF`` instead. Mass from the asset; inertial frame
    = object frame, so pybullet's base pose is ``T_world_obj``.

    Parameters
    ----------
    asset : ObjectAsset
        The object.
    T_world_obj : (4, 4) float ndarray
        Initial pose of the object frame in the world frame, metres.
    client_id : int
        pybullet physics client.
    lateral_friction, rolling_friction, spinning_friction : float
        Contact friction coefficients of the body.

    Returns
    -------
    int
        pybullet body unique id.
    """
    position, quaternion = _position_quaternion(T_world_obj)
    if asset.urdf_path is not None:
        body = pybullet.loadURDF(
            str(asset.urdf_path),
            basePosition=position,
            baseOrientation=quaternion,
            globalScaling=asset.urdf_scaling,
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=client_id,
        )
        if body < 0:
            raise RuntimeError(f"pybullet could not load {asset.urdf_path}")
    else:
        body = _create_multibody(asset, position, quaternion, client_id)
        if asset.texture_path is not None:
            texture = pybullet.loadTexture(str(asset.texture_path), physicsClientId=client_id)
            if texture < 0:
                logger.warning("pybullet could not load texture %s", asset.texture_path)
            else:
                pybullet.changeVisualShape(
                    body, -1, textureUniqueId=texture, physicsClientId=client_id
                )
    pybullet.changeDynamics(
        body,
        -1,
        mass=asset.mass,
        localInertiaDiagonal=asset.inertia_diagonal.tolist(),
        lateralFriction=lateral_friction,
        rollingFriction=rolling_friction,
        spinningFriction=spinning_friction,
        physicsClientId=client_id,
    )
    return body


def _create_multibody(
    asset: ObjectAsset, position: list[float], quaternion: list[float], client_id: int
) -> int:
    """Body from the asset's visual OBJ and convex collision pieces."""
    files = [str(p) for p in asset.collision_paths]
    if not files:
        raise ValueError(f"{asset.name} has no collision pieces")
    if len(files) == 1:
        collision = pybullet.createCollisionShape(
            pybullet.GEOM_MESH, fileName=files[0], physicsClientId=client_id
        )
    else:
        collision = pybullet.createCollisionShapeArray(
            shapeTypes=[pybullet.GEOM_MESH] * len(files),
            fileNames=files,
            meshScales=[[1.0, 1.0, 1.0]] * len(files),
            physicsClientId=client_id,
        )
    visual = pybullet.createVisualShape(
        pybullet.GEOM_MESH, fileName=str(asset.visual_path), physicsClientId=client_id
    )
    if collision < 0 or visual < 0:
        raise RuntimeError(f"pybullet could not create the shapes of {asset.name}")
    return pybullet.createMultiBody(
        baseMass=asset.mass,
        baseCollisionShapeIndex=collision,
        baseVisualShapeIndex=visual,
        basePosition=position,
        baseOrientation=quaternion,
        baseInertialFramePosition=[0.0, 0.0, 0.0],
        baseInertialFrameOrientation=[0.0, 0.0, 0.0, 1.0],
        physicsClientId=client_id,
    )


def _inertial_offset(body_id: int, client_id: int) -> np.ndarray:
    """``T_obj_inertial``: the body's inertial frame in its base (object) frame, (4, 4)."""
    info = pybullet.getDynamicsInfo(body_id, -1, physicsClientId=client_id)
    return _pose(info[3], info[4])


def get_object_pose(body_id: int, client_id: int) -> np.ndarray:
    """Current pose of an object body's object frame.

    Parameters
    ----------
    body_id : int
        Body created by :func:`create_object_body`.
    client_id : int
        pybullet physics client.

    Returns
    -------
    (4, 4) float64 ndarray
        ``T_world_obj``.
    """
    position, quaternion = pybullet.getBasePositionAndOrientation(
        body_id, physicsClientId=client_id
    )
    return _pose(position, quaternion) @ np.linalg.inv(_inertial_offset(body_id, client_id))


def set_object_pose(
    body_id: int,
    T_world_obj: np.ndarray,  # noqa: N803 (robotics frame notation)
    client_id: int,
    reset_velocity: bool = True,
) -> None:
    """Teleport an object body so that its object frame is at ``T_world_obj``.

    Parameters
    ----------
    body_id : int
        Body created by :func:`create_object_body`.
    T_world_obj : (4, 4) float ndarray
        New pose of the object frame, world frame, metres.
    client_id : int
        pybullet physics client.
    reset_velocity : bool
        Also set the linear and angular velocity to zero.
    """
    T_world_inertial = np.asarray(T_world_obj, dtype=np.float64) @ _inertial_offset(  # noqa: N806
        body_id, client_id
    )
    position, quaternion = _position_quaternion(T_world_inertial)
    pybullet.resetBasePositionAndOrientation(
        body_id, position, quaternion, physicsClientId=client_id
    )
    if reset_velocity:
        pybullet.resetBaseVelocity(
            body_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=client_id
        )
