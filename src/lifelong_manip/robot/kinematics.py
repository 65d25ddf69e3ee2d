"""Forward and inverse kinematics of one arm, read from its URDF.

:class:`KinematicChain` parses a URDF's joint tree once into flat arrays
(each joint's fixed origin, axis, type and parent) and computes the world pose
of every link from the joint positions in a numba kernel, so that a planner can
afford it per collision check. :meth:`KinematicChain.inverse_kinematics` is
damped least squares on the geometric Jacobian, restarted from several seeds.

Link frames are the URDF's (the same frames pybullet reports as a link's
world frame). Each link also carries its collision geometry (meshes, boxes,
cylinders, spheres) as triangle meshes in the link frame, for pixel masks and
collision models.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numba as nb
import numpy as np
import trimesh

__all__ = ["KinematicChain", "LinkGeometry"]

logger = logging.getLogger(__name__)

_FIXED, _REVOLUTE, _PRISMATIC = 0, 1, 2
_TYPES = {"fixed": _FIXED, "revolute": _REVOLUTE, "continuous": _REVOLUTE, "prismatic": _PRISMATIC}


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _origin(element: ET.Element | None) -> np.ndarray:
    T = np.eye(4)
    if element is None:
        return T
    xyz = [float(v) for v in element.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in element.get("rpy", "0 0 0").split()]
    T[:3, :3] = _rpy_matrix(rpy)
    T[:3, 3] = xyz
    return T


def _geometry_mesh(geometry: ET.Element, urdf_dir: Path) -> trimesh.Trimesh | None:
    child = next(iter(geometry), None)
    if child is None:
        return None
    if child.tag == "mesh":
        path = Path(child.get("filename", ""))
        if not path.is_absolute():
            path = urdf_dir / path
        mesh = trimesh.load(path, force="mesh", process=False)
        scale = child.get("scale")
        if scale:
            mesh.apply_scale([float(s) for s in scale.split()])
        return mesh
    if child.tag == "box":
        return trimesh.creation.box([float(s) for s in child.get("size").split()])
    if child.tag == "cylinder":
        return trimesh.creation.cylinder(
            radius=float(child.get("radius")), height=float(child.get("length")), sections=16
        )
    if child.tag == "sphere":
        return trimesh.creation.icosphere(subdivisions=1, radius=float(child.get("radius")))
    return None


@dataclass
class LinkGeometry:
    """Collision geometry of one link, in the link frame.

    Attributes
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    """

    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    faces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))


@nb.njit(cache=True, fastmath=False)
def _fk_kernel(q, T_base, origins, axes, types, parents, qslot, out):
    """World poses of every link: ``out[0]`` is the root, ``out[j + 1]`` the child of joint j."""
    out[0] = T_base
    n = origins.shape[0]
    M = np.empty((4, 4))
    for j in range(n):
        P = out[parents[j]]
        G = origins[j]
        # M = P @ G
        for r in range(4):
            for c in range(4):
                M[r, c] = (
                    P[r, 0] * G[0, c] + P[r, 1] * G[1, c] + P[r, 2] * G[2, c] + P[r, 3] * G[3, c]
                )
        t = types[j]
        if t == 0:
            out[j + 1] = M
            continue
        v = q[qslot[j]]
        ax, ay, az = axes[j, 0], axes[j, 1], axes[j, 2]
        J = np.eye(4)
        if t == 1:
            c, s = np.cos(v), np.sin(v)
            C = 1.0 - c
            J[0, 0] = c + ax * ax * C
            J[0, 1] = ax * ay * C - az * s
            J[0, 2] = ax * az * C + ay * s
            J[1, 0] = ay * ax * C + az * s
            J[1, 1] = c + ay * ay * C
            J[1, 2] = ay * az * C - ax * s
            J[2, 0] = az * ax * C - ay * s
            J[2, 1] = az * ay * C + ax * s
            J[2, 2] = c + az * az * C
        else:
            J[0, 3] = ax * v
            J[1, 3] = ay * v
            J[2, 3] = az * v
        for r in range(4):
            for c2 in range(4):
                out[j + 1, r, c2] = (
                    M[r, 0] * J[0, c2]
                    + M[r, 1] * J[1, c2]
                    + M[r, 2] * J[2, c2]
                    + M[r, 3] * J[3, c2]
                )


@nb.njit(cache=True)
def _rot_log(R):
    """Rotation vector of a rotation matrix (3,)."""
    c = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
    c = min(1.0, max(-1.0, c))
    theta = np.arccos(c)
    w = np.empty(3)
    w[0] = R[2, 1] - R[1, 2]
    w[1] = R[0, 2] - R[2, 0]
    w[2] = R[1, 0] - R[0, 1]
    s = np.sin(theta)
    if theta < 1e-6:
        return 0.5 * w
    if np.pi - theta < 1e-4:
        # Near a half-turn: the axis from the diagonal.
        axis = np.empty(3)
        for i in range(3):
            axis[i] = np.sqrt(max((R[i, i] + 1.0) / 2.0, 0.0))
        if R[0, 1] + R[1, 0] < 0 and axis[0] > 0:
            axis[1] = -axis[1]
        if R[0, 2] + R[2, 0] < 0 and axis[0] > 0:
            axis[2] = -axis[2]
        if R[1, 2] + R[2, 1] < 0 and axis[1] > 0:
            axis[2] = -axis[2]
        return theta * axis
    return theta / (2.0 * s) * w


@nb.njit(cache=True)
def _ik_kernel(
    seeds,
    target,
    link,
    n_arm,
    lower,
    upper,
    extra,
    T_base,
    origins,
    axes,
    types,
    parents,
    qslot,
    pos_tol,
    rot_tol,
    max_iters,
    lam2,
):
    """Damped least squares from each seed; returns (found, q)."""
    n_links = origins.shape[0] + 1
    poses = np.empty((n_links, 4, 4))
    qq = np.zeros(n_arm + extra.shape[0])
    qq[n_arm:] = extra
    J = np.zeros((6, n_arm))
    e = np.empty(6)
    for s in range(seeds.shape[0]):
        q = seeds[s].copy()
        for i in range(n_arm):
            q[i] = min(max(q[i], lower[i]), upper[i])
        for _ in range(max_iters):
            qq[:n_arm] = q
            _fk_kernel(qq, T_base, origins, axes, types, parents, qslot, poses)
            T = poses[link]
            for i in range(3):
                e[i] = target[i, 3] - T[i, 3]
            dR = target[:3, :3] @ T[:3, :3].T
            w = _rot_log(dR)
            e[3], e[4], e[5] = w[0], w[1], w[2]
            pe = np.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
            re = np.sqrt(e[3] ** 2 + e[4] ** 2 + e[5] ** 2)
            if pe <= pos_tol and re <= rot_tol:
                return True, q
            norm = np.sqrt(pe * pe + re * re)
            if norm > 0.2:
                for i in range(6):
                    e[i] *= 0.2 / norm
            J[:, :] = 0.0
            child = link
            while child > 0:
                k = child - 1
                if types[k] != 0 and qslot[k] < n_arm:
                    F = poses[parents[k]] @ origins[k]
                    a = F[:3, :3] @ axes[k]
                    col = qslot[k]
                    if types[k] == 1:
                        d = T[:3, 3] - F[:3, 3]
                        J[0, col] = a[1] * d[2] - a[2] * d[1]
                        J[1, col] = a[2] * d[0] - a[0] * d[2]
                        J[2, col] = a[0] * d[1] - a[1] * d[0]
                        J[3, col] = a[0]
                        J[4, col] = a[1]
                        J[5, col] = a[2]
                    else:
                        J[0, col] = a[0]
                        J[1, col] = a[1]
                        J[2, col] = a[2]
                child = parents[k]
            A = J @ J.T
            for i in range(6):
                A[i, i] += lam2
            dq = J.T @ np.linalg.solve(A, e)
            for i in range(n_arm):
                q[i] = min(max(q[i] + dq[i], lower[i]), upper[i])
    return False, seeds[0]


class KinematicChain:
    """The joint tree of one arm's URDF, its FK, Jacobian and IK.

    Parameters
    ----------
    urdf : str or Path
        The arm's URDF (mesh paths absolute or relative to the file).
    T_world_base : (4, 4) float64
        Pose of the URDF's root link in the world.
    arm_joints : sequence of str
        The actuated joints, in the order of a joint vector ``q``.
    extra_joints : sequence of str
        Further movable joints (e.g. fingers), driven by :meth:`fk`'s ``extra``.
    """

    def __init__(
        self,
        urdf: str | Path,
        T_world_base: np.ndarray,
        arm_joints: tuple[str, ...],
        extra_joints: tuple[str, ...] = (),
    ) -> None:
        urdf = Path(urdf)
        if not urdf.is_file():
            raise FileNotFoundError(f"URDF not found: {urdf}")
        root = ET.parse(urdf).getroot()
        self.T_world_base = np.asarray(T_world_base, dtype=np.float64).copy()
        joints = root.findall("joint")
        children = {j.find("child").get("link") for j in joints}
        link_names = [link.get("name") for link in root.findall("link")]
        roots = [name for name in link_names if name not in children]
        if len(roots) != 1:
            raise ValueError(f"{urdf}: expected one root link, found {roots}")
        # Order joints from the root outward.
        by_parent: dict[str, list[ET.Element]] = {}
        for j in joints:
            by_parent.setdefault(j.find("parent").get("link"), []).append(j)
        self.link_names: list[str] = [roots[0]]
        ordered: list[ET.Element] = []
        stack = [roots[0]]
        while stack:
            parent = stack.pop(0)
            for j in by_parent.get(parent, []):
                ordered.append(j)
                child = j.find("child").get("link")
                self.link_names.append(child)
                stack.append(child)
        index = {name: i for i, name in enumerate(self.link_names)}
        movable = tuple(arm_joints) + tuple(extra_joints)
        self.joint_names = [j.get("name") for j in ordered]
        n = len(ordered)
        self._origins = np.zeros((n, 4, 4))
        self._axes = np.zeros((n, 3))
        self._types = np.zeros(n, dtype=np.int64)
        self._parents = np.zeros(n, dtype=np.int64)
        self._qslot = np.zeros(n, dtype=np.int64)
        lower, upper = np.full(len(movable), -np.inf), np.full(len(movable), np.inf)
        for k, j in enumerate(ordered):
            kind = j.get("type")
            if kind not in _TYPES:
                raise ValueError(f"{urdf}: joint {j.get('name')!r} has unsupported type {kind!r}")
            self._origins[k] = _origin(j.find("origin"))
            axis = j.find("axis")
            a = np.array(
                [float(v) for v in (axis.get("xyz") if axis is not None else "1 0 0").split()]
            )
            self._axes[k] = a / max(np.linalg.norm(a), 1e-12)
            self._parents[k] = index[j.find("parent").get("link")]
            name = j.get("name")
            if name in movable:
                self._types[k] = _TYPES[kind]
                slot = movable.index(name)
                self._qslot[k] = slot
                limit = j.find("limit")
                if limit is not None and kind != "continuous":
                    lower[slot] = float(limit.get("lower", "-inf"))
                    upper[slot] = float(limit.get("upper", "inf"))
            else:
                self._types[k] = _FIXED
        missing = [name for name in movable if name not in self.joint_names]
        if missing:
            raise ValueError(f"{urdf}: no joints named {missing}")
        self.n_arm = len(arm_joints)
        self.n_movable = len(movable)
        self.lower, self.upper = lower[: self.n_arm], upper[: self.n_arm]
        self.extra_lower, self.extra_upper = lower[self.n_arm :], upper[self.n_arm :]
        self.link_index = index
        self.geometry: list[LinkGeometry] = []
        links = {link.get("name"): link for link in root.findall("link")}
        for name in self.link_names:
            parts = []
            for col in links[name].findall("collision"):
                geometry = col.find("geometry")
                mesh = _geometry_mesh(geometry, urdf.parent) if geometry is not None else None
                if mesh is not None:
                    mesh.apply_transform(_origin(col.find("origin")))
                    parts.append(mesh)
            if parts:
                mesh = trimesh.util.concatenate(parts)
                self.geometry.append(
                    LinkGeometry(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64))
                )
            else:
                self.geometry.append(LinkGeometry())
        self._qbuf = np.zeros(self.n_movable)

    # ----------------------------------------------------------------- FK
    def check_q(self, q: np.ndarray) -> np.ndarray:
        """``q`` as float64 ``(n_arm,)``, or a ValueError naming the shape received."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (self.n_arm,):
            raise ValueError(f"joint positions must have shape ({self.n_arm},), got {q.shape}")
        return q

    def fk(self, q: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
        """World poses of every link ``(n_links, 4, 4)``, in :attr:`link_names` order.

        Parameters
        ----------
        q : (n_arm,) float
            Arm joint positions (rad).
        extra : (n_extra,) float, optional
            Positions of the extra joints (m for the fingers); default 0.
        """
        qq = self._qbuf.copy()
        qq[: self.n_arm] = self.check_q(q)
        if extra is not None:
            qq[self.n_arm :] = extra
        out = np.empty((len(self.link_names), 4, 4))
        _fk_kernel(
            qq,
            self.T_world_base,
            self._origins,
            self._axes,
            self._types,
            self._parents,
            self._qslot,
            out,
        )
        return out

    def link_pose(self, link: str, q: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
        """Pose ``T_world_link (4, 4)`` of one named link."""
        if link not in self.link_index:
            raise ValueError(f"no link {link!r}; links: {sorted(self.link_index)}")
        return self.fk(q, extra)[self.link_index[link]]

    def jacobian(self, q: np.ndarray, link: str) -> tuple[np.ndarray, np.ndarray]:
        """The link's pose and geometric Jacobian ``(6, n_arm)`` (linear rows first), world."""
        poses = self.fk(q)
        target = self.link_index[link]
        T = poses[target]
        # The joints on the path from the root to the link.
        J = np.zeros((6, self.n_arm))
        child = target
        while child > 0:
            k = child - 1  # joint k's child is link k + 1
            if self._types[k] != _FIXED and self._qslot[k] < self.n_arm:
                frame = poses[self._parents[k]] @ self._origins[k]
                axis = frame[:3, :3] @ self._axes[k]
                if self._types[k] == _REVOLUTE:
                    J[:3, self._qslot[k]] = np.cross(axis, T[:3, 3] - frame[:3, 3])
                    J[3:, self._qslot[k]] = axis
                else:
                    J[:3, self._qslot[k]] = axis
            child = self._parents[k]
        return T, J

    # ----------------------------------------------------------------- IK
    def inverse_kinematics(
        self,
        link: str,
        T_world_link: np.ndarray,
        seeds: list[np.ndarray],
        pos_tol: float = 1e-3,
        rot_tol: float = np.deg2rad(1.0),
        max_iters: int = 150,
        damping: float = 0.05,
    ) -> np.ndarray | None:
        """Joint positions within the limits that put ``link`` at ``T_world_link (4, 4)``, or None.

        Damped least squares from each seed in turn: ``dq = J^T (J J^T + lambda^2 I)^-1 e``
        with the 6-D error ``e`` (position, rotation vector, the step capped at 0.2),
        clamped to the joint limits after each step; one numba kernel.
        """
        T_target = np.asarray(T_world_link, dtype=np.float64)
        if T_target.shape != (4, 4):
            raise ValueError(f"T_world_link must have shape (4, 4), got {T_target.shape}")
        if link not in self.link_index:
            raise ValueError(f"no link {link!r}; links: {sorted(self.link_index)}")
        if not seeds:
            return None
        seeds_arr = np.ascontiguousarray([self.check_q(s) for s in seeds], dtype=np.float64)
        found, q = _ik_kernel(
            seeds_arr,
            np.ascontiguousarray(T_target),
            self.link_index[link],
            self.n_arm,
            self.lower,
            self.upper,
            np.zeros(self.n_movable - self.n_arm),
            self.T_world_base,
            self._origins,
            self._axes,
            self._types,
            self._parents,
            self._qslot,
            float(pos_tol),
            float(rot_tol),
            int(max_iters),
            float(damping) ** 2,
        )
        return q.copy() if found else None
