"""URDFs of the two arms: a Franka Panda with a suction cup, and one with its gripper.

Both derive from ``franka_panda/panda.urdf`` in ``pybullet_data``. The suction
arm keeps the seven links up to the flange (``panda_link8``) and gets a cup in
place of the hand; the gripper arm is the stock Panda with its parallel hand.
Mesh paths are made absolute so the generated files work from a cache folder.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from pathlib import Path

import pybullet_data

from ..cache import cache_dir, content_hash
from ..fileio import atomic_write_text

__all__ = [
    "SUCTION_CUP_LENGTH",
    "SUCTION_CUP_RADIUS",
    "gripper_arm_urdf",
    "suction_arm_urdf",
]

logger = logging.getLogger(__name__)

#: Distance from the flange (``panda_link8``) to the cup's contact point (m).
SUCTION_CUP_LENGTH = 0.10
#: Outer radius of the suction cup's lip (m).
SUCTION_CUP_RADIUS = 0.018

_PANDA = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
_HAND_LINKS = {"panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_grasptarget"}


def _absolute_meshes(root: ET.Element) -> None:
    mesh_root = _PANDA.parent
    for mesh in root.iter("mesh"):
        name = mesh.get("filename", "")
        if name.startswith("package://"):
            name = name[len("package://") :]
        mesh.set("filename", str((mesh_root / name).resolve()))


def _suction_cup_link() -> list[ET.Element]:
    """The cup body (stem + bellows) and the tool-tip frame, attached to the flange."""
    stem_len = SUCTION_CUP_LENGTH - 0.02
    cup = ET.fromstring(
        f"""
<link name="suction_cup">
  <inertial>
    <origin xyz="0 0 {SUCTION_CUP_LENGTH / 2}"/>
    <mass value="0.3"/>
    <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0002"/>
  </inertial>
  <visual>
    <origin xyz="0 0 {stem_len / 2}"/>
    <geometry><cylinder radius="0.012" length="{stem_len}"/></geometry>
    <material name="suction_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  </visual>
  <visual>
    <origin xyz="0 0 {stem_len + 0.01}"/>
    <geometry><cylinder radius="{SUCTION_CUP_RADIUS}" length="0.02"/></geometry>
    <material name="suction_blue"><color rgba="0.15 0.3 0.7 1"/></material>
  </visual>
  <collision>
    <origin xyz="0 0 {SUCTION_CUP_LENGTH / 2}"/>
    <geometry><cylinder radius="{SUCTION_CUP_RADIUS}" length="{SUCTION_CUP_LENGTH}"/></geometry>
  </collision>
</link>"""
    )
    cup_joint = ET.fromstring(
        """
<joint name="suction_cup_joint" type="fixed">
  <parent link="panda_link8"/><child link="suction_cup"/>
  <origin xyz="0 0 0" rpy="0 0 0"/>
</joint>"""
    )
    tip = ET.fromstring(
        """
<link name="suction_tip">
  <inertial><mass value="0.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
  </inertial>
</link>"""
    )
    tip_joint = ET.fromstring(
        f"""
<joint name="suction_tip_joint" type="fixed">
  <parent link="suction_cup"/><child link="suction_tip"/>
  <origin xyz="0 0 {SUCTION_CUP_LENGTH}" rpy="0 0 0"/>
</joint>"""
    )
    return [cup, cup_joint, tip, tip_joint]


def _write_once(text: str, stem: str) -> Path:
    folder = cache_dir() / "robot"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}-{content_hash(text, length=12)}.urdf"
    if not path.exists():
        atomic_write_text(path, text)
        logger.debug("wrote %s", path)
    return path


def suction_arm_urdf() -> Path:
    """Path of the Panda-with-suction-cup URDF (generated once, cached)."""
    root = ET.parse(_PANDA).getroot()
    root.set("name", "panda_suction")
    for element in list(root):
        if element.tag == "link" and element.get("name") in _HAND_LINKS:
            root.remove(element)
        elif element.tag == "joint":
            child = element.find("child")
            if child is not None and child.get("link") in _HAND_LINKS:
                root.remove(element)
    root.extend(_suction_cup_link())
    _absolute_meshes(root)
    return _write_once(ET.tostring(root, encoding="unicode"), "panda_suction")


def gripper_arm_urdf() -> Path:
    """Path of the Panda-with-parallel-gripper URDF (the stock one, absolute mesh paths)."""
    root = ET.parse(_PANDA).getroot()
    root.set("name", "panda_gripper")
    _absolute_meshes(root)
    return _write_once(ET.tostring(root, encoding="unicode"), "panda_gripper")
