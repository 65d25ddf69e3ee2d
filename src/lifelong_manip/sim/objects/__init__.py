"""Objects of the simulation: built-in YCB-like objects and user meshes.

An :class:`ObjectAsset` describes one rigid object: ground-truth mesh in the object
frame (bounding-box centre, z up, metres), textured visual OBJ, convex collision pieces,
mass and stable resting rotations. :func:`create_object_body` adds one to a pybullet
world; :func:`get_object_pose` / :func:`set_object_pose` read and set ``T_world_obj``
(pybullet's own base pose is that of the centre of mass, not of the object frame).

Generated files live in ``$LIFELONG_MANIP_CACHE`` (default
``~/.cache/lifelong_manip``).

Examples
--------
>>> import pybullet
>>> client = pybullet.connect(pybullet.DIRECT)
>>> asset = builtin_object("mustard_bottle")
>>> body = create_object_body(asset, asset.resting_pose(0, yaw=0.3, xy=(0.5, 0.0)), client)
"""

from lifelong_manip.cache import CACHE_ENV_VAR, cache_dir
from lifelong_manip.sim.objects.asset import ObjectAsset
from lifelong_manip.sim.objects.builtin import BUILTIN_OBJECTS, builtin_object
from lifelong_manip.sim.objects.bullet import create_object_body, get_object_pose, set_object_pose
from lifelong_manip.sim.objects.catalog import load_objects
from lifelong_manip.sim.objects.user import load_user_object

__all__ = [
    "BUILTIN_OBJECTS",
    "CACHE_ENV_VAR",
    "ObjectAsset",
    "builtin_object",
    "cache_dir",
    "create_object_body",
    "get_object_pose",
    "load_objects",
    "load_user_object",
    "set_object_pose",
]
