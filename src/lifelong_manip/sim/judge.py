"""The ground-truth judge: the only reader of the simulator's truth.

Object poses, ground-truth meshes, containment in the target region, and
contacts between bodies. Metrics and experiment scoring use it; perception,
pose estimation, recognition, memory, planning and the pipeline must not.

While a task runs (:meth:`GroundTruthJudge.start_task`), the world calls
:meth:`GroundTruthJudge.observe` after every physics step and the judge records
every unexpected contact:

- a robot link with the table, the bin, the torso, the camera mast or the floor;
- a robot link with the other arm;
- a robot link other than its tool's with the task object;
- the task object with anything but a tool, except the bin's floor and its
  resting contact with the table before it is lifted (again, after it was
  let go: put back down to be picked again).

A released object that comes to lean on a bin wall as it settles, with no tool
on it for :data:`SETTLE_AFTER` seconds, is recorded too, as a *settling*
contact (``ContactEvent.settling``): reported, but no failure, as an object may
rest against the wall of a bin. The same contact while a tool holds or touches
the object (a hand carrying it into the wall, or dragging it there on the way
out) is a collision and fails the task.

:meth:`GroundTruthJudge.verdict` then checks that the object lies at rest
entirely inside the target region and was not dropped. A task succeeds when
there was no unexpected contact and the object is inside.

At rest means that the object's pose stayed put over the last
:data:`REST_WINDOW` seconds of simulated time (within :data:`REST_TRANSLATION`
and :data:`REST_ROTATION`). The instantaneous velocity is not used: pybullet's
contact solver gives an object lying on several convex pieces velocity spikes
of up to 1 rad/s while its pose stays within a fraction of a millimetre.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, field

import numpy as np
import pybullet as p
import trimesh

from ..robot.region import TargetRegion
from .objects import ObjectAsset, get_object_pose

__all__ = [
    "REST_ROTATION",
    "REST_TRANSLATION",
    "REST_WINDOW",
    "Contact",
    "ContactEvent",
    "GroundTruthJudge",
    "TaskVerdict",
]

#: A reported contact point counts as a contact when it penetrates (distance < 0)
#: or pushes with more than this normal force (N).
CONTACT_FORCE = 1e-3
#: A released object touching a bin wall this long (s) after any tool last touched
#: it is settling there, not pushed.
SETTLE_AFTER = 0.1
#: A release with the object's lowest point this far above any support is a drop (m).
DROP_HEIGHT = 0.03
#: Simulated time over which the object's pose must stay put to count as at rest (s).
REST_WINDOW = 0.5
#: Largest displacement of the object's origin within the window, at rest (m).
REST_TRANSLATION = 0.002
#: Largest rotation of the object within the window, at rest (rad).
REST_ROTATION = float(np.deg2rad(2.0))
_REST_STEPS = 120  # poses kept: REST_WINDOW at the world's 240 Hz


@dataclass(frozen=True)
class Contact:
    """One contact point between two bodies (world frame, metres).

    ``distance`` is negative when the bodies penetrate.
    """

    body_a: int
    body_b: int
    link_a: int
    link_b: int
    position_a: tuple[float, float, float]
    position_b: tuple[float, float, float]
    normal: tuple[float, float, float]
    distance: float


def _contacts(points) -> list[Contact]:
    return [
        Contact(c[1], c[2], c[3], c[4], tuple(c[5]), tuple(c[6]), tuple(c[7]), float(c[8]))
        for c in points
    ]


@dataclass(frozen=True)
class ContactEvent:
    """An unexpected contact, recorded once per pair of parts at its first instant.

    Attributes
    ----------
    time : float
        Simulated time of the first contact (s).
    a, b : str
        The two parts, e.g. ``"left arm panda_link6"``, ``"object"``, ``"bin wall"``.
    depth : float
        Deepest penetration seen for this pair (m, positive).
    settling : bool
        The released object touched a bin wall with no tool on it (see the
        module docstring): reported, not a failure.
    """

    time: float
    a: str
    b: str
    depth: float
    settling: bool = False

    def describe(self) -> str:
        """One line for people: who touched what, when."""
        what = "settled against" if self.settling else "touched"
        return f"{self.a} {what} {self.b} at t = {self.time:.2f} s ({1000 * self.depth:.1f} mm)"


@dataclass
class TaskVerdict:
    """The judge's word on one task.

    Attributes
    ----------
    success : bool
        No unexpected contact (settling ones aside), and the object at rest
        inside the region, released, not dropped.
    inside : bool
        Every vertex of the true mesh inside the target region (1 mm tolerance).
    at_rest : bool
        The object's pose stayed put over the last :data:`REST_WINDOW` seconds.
    dropped : bool
        The object left a tool during a motion, or was released from too high.
    held : bool
        A tool still holds the object.
    contacts : list of ContactEvent
        The unexpected contacts, first first (settling ones included, flagged).
    reason : str
        Why the task failed (``""`` on success).
    """

    success: bool
    inside: bool
    at_rest: bool
    dropped: bool
    held: bool
    contacts: list[ContactEvent] = field(default_factory=list)
    reason: str = ""

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        d = asdict(self)
        d["contacts"] = [asdict(c) for c in self.contacts]
        return d


class GroundTruthJudge:
    """Reads the truth of a simulated world.

    Parameters
    ----------
    client : int
        PyBullet client id.
    objects : dict[int, ObjectAsset]
        Task objects by body id (the world keeps this up to date).
    static_bodies : dict[str, int], optional
        The cell's static bodies by name (``"table"``, ``"bin"``, ...).
    robot : DualArmRobot, optional
        The arms' bodies.
    region : TargetRegion, optional
        The target region.
    """

    def __init__(
        self,
        client: int,
        objects: dict[int, ObjectAsset],
        static_bodies: dict[str, int] | None = None,
        robot=None,
        region: TargetRegion | None = None,
    ) -> None:
        self.client = client
        self._objects = objects
        self._static = {b: name for name, b in (static_bodies or {}).items()}
        self._robot = robot
        self.region = region
        self._arm_of = {} if robot is None else {b: a for a, b in robot.bodies.items()}
        self._task: int | None = None
        self._events: dict[tuple[str, str], ContactEvent] = {}
        self._holders: set[str] = set()
        self._lifted = False
        self._dropped: list[str] = []
        self._track: deque[tuple[float, np.ndarray]] = deque(maxlen=_REST_STEPS + 1)

    # ------------------------------------------------------------- truth
    def _asset(self, body: int) -> ObjectAsset:
        if body not in self._objects:
            raise ValueError(f"body {body} is not a task object; known: {sorted(self._objects)}")
        return self._objects[body]

    def object_pose(self, body: int) -> np.ndarray:
        """True pose ``T_world_obj (4, 4)`` of a task object."""
        self._asset(body)
        return get_object_pose(body, self.client)

    def object_mesh(self, body: int, frame: str = "world") -> trimesh.Trimesh:
        """Ground-truth mesh of a task object, in the ``"world"`` or ``"object"`` frame."""
        mesh = self._asset(body).mesh.copy()
        if frame == "object":
            return mesh
        if frame != "world":
            raise ValueError(f"frame must be 'world' or 'object', got {frame!r}")
        mesh.apply_transform(self.object_pose(body))
        return mesh

    def inside_region(
        self, body: int, region: TargetRegion | None = None, tol: float = 0.0
    ) -> bool:
        """Whether the whole object (every vertex of its true mesh) is inside the region."""
        region = region or self.region
        if region is None:
            raise ValueError("no target region given")
        return bool(np.all(region.contains(self.object_mesh(body).vertices, tol)))

    def contacts(self, body_a: int, body_b: int | None = None) -> list[Contact]:
        """Contact points of ``body_a`` (with ``body_b`` only, if given) after the last step."""
        kwargs = {} if body_b is None else {"bodyB": body_b}
        return _contacts(p.getContactPoints(bodyA=body_a, physicsClientId=self.client, **kwargs))

    def in_collision(self, body_a: int, body_b: int, margin: float = 0.0) -> bool:
        """Whether two bodies are closer than ``margin`` (penetrating if margin is 0)."""
        points = p.getClosestPoints(
            body_a, body_b, distance=max(margin, 0.0), physicsClientId=self.client
        )
        return (
            any(c[8] < margin - 1e-4 for c in points)
            if margin > 0
            else any(c[8] < -1e-4 for c in points)
        )

    def colliding_bodies(self, body: int, candidates: list[int], margin: float = 0.0) -> list[int]:
        """Which of ``candidates`` ``body`` is in collision with."""
        return [b for b in candidates if b != body and self.in_collision(body, b, margin)]

    # ------------------------------------------------------ task watching
    def start_task(self, body: int) -> None:
        """Start watching a task with task object ``body``: the records are cleared."""
        self._asset(body)
        self._task = body
        self._events = {}
        self._holders = set()
        self._lifted = False
        self._dropped = []
        self._touched = -np.inf
        self._track.clear()

    def stop_task(self) -> None:
        """Stop watching (the records stay readable through :meth:`verdict`)."""
        self._task = None

    def set_held(self, arm: str, held: bool) -> None:
        """The back end says that ``arm``'s tool now holds (or no longer holds) the object."""
        if held:
            self._holders.add(arm)
        else:
            self._holders.discard(arm)

    def note_lost(self, arm: str, why: str) -> None:
        """The back end says the object left ``arm``'s tool during a motion (a drop)."""
        self._holders.discard(arm)
        self._dropped.append(f"the object left the {arm} arm's tool: {why}")

    def note_release(self, arm: str) -> None:
        """The back end released the object from ``arm``: a drop if it hangs in the air."""
        self._holders.discard(arm)
        body = self._task
        if body is None or self._holders:
            return
        self._lifted = False  # free now: the next tool lifts it again
        supports = [b for b, n in self._static.items() if n in ("table", "bin")]
        gap = min(
            (
                c[8]
                for s in supports
                for c in p.getClosestPoints(body, s, distance=1.0, physicsClientId=self.client)
            ),
            default=np.inf,
        )
        if gap > DROP_HEIGHT:
            self._dropped.append(f"released {100 * gap:.1f} cm above its support")

    def _name(self, body: int, link: int, position) -> str:
        if body == self._task:
            return "object"
        if body in self._arm_of:
            arm = self._arm_of[body]
            return f"{arm} arm {self._robot.link_name(arm, link)}"
        if body in self._static:
            name = self._static[body]
            if name == "bin" and self.region is not None:
                floor = position[2] <= self.region.floor_z + 0.003
                return "bin floor" if floor else "bin wall"
            return name
        if body in self._objects:
            return f"object {self._objects[body].name}"
        return f"body {body}"

    def _expected(self, a: str, b: str) -> bool:
        pair = {a, b}
        if "object" in pair:
            other = b if a == "object" else a
            if other == "bin floor":
                return True
            if other == "table":
                # Resting there: before the lift (again, once put back down).
                return not self._lifted
            if " arm " in other:
                arm, link = other.split(" arm ")
                return link in self._robot.specs[arm].tool.links
            return False
        return False

    def observe(self, time: float) -> None:
        """Record the object's pose and the unexpected contacts after a physics step.

        The world calls this after every step.
        """
        body = self._task
        if body is None:
            return
        self._track.append((float(time), get_object_pose(body, self.client)))
        if self._robot is None:
            return
        seen = []
        for arm_body in self._arm_of:
            seen += p.getContactPoints(bodyA=arm_body, physicsClientId=self.client)
        object_points = p.getContactPoints(bodyA=body, physicsClientId=self.client)
        seen += object_points
        if self._holders and not self._lifted:
            table = next((b for b, n in self._static.items() if n == "table"), None)
            if not any(c[2] == table for c in object_points):
                self._lifted = True
        if self._holders or any(c[2] in self._arm_of for c in object_points):
            self._touched = float(time)
        free = float(time) - self._touched > SETTLE_AFTER
        for c in seen:
            if c[8] >= 0.0 and c[9] <= CONTACT_FORCE:
                continue
            if c[1] == c[2]:
                continue  # self-contact within one arm
            a = self._name(c[1], c[3], c[5])
            b = self._name(c[2], c[4], c[6])
            if a.split(" arm ")[0] == b.split(" arm ")[0] and " arm " in a and " arm " in b:
                continue
            if self._expected(a, b):
                continue
            pair = tuple(sorted((a, b)))
            settling = free and pair == ("bin wall", "object")
            key = (*pair, settling)
            old = self._events.get(key)
            depth = max(-float(c[8]), 0.0)
            if old is None:
                self._events[key] = ContactEvent(time, pair[0], pair[1], depth, settling)
            elif depth > old.depth:
                self._events[key] = ContactEvent(old.time, pair[0], pair[1], depth, settling)

    @property
    def unexpected_contacts(self) -> list[ContactEvent]:
        """The unexpected contacts recorded so far in this task, in time order."""
        return sorted(self._events.values(), key=lambda e: e.time)

    def at_rest(self, body: int | None = None) -> bool:
        """Whether the object's pose stayed put over the last :data:`REST_WINDOW` seconds.

        Uses the poses recorded by :meth:`observe` while the object is watched; with
        less than a window of them (another body, or too few steps since
        :meth:`start_task`), falls back to the instantaneous velocity
        (under 0.02 m/s and 0.2 rad/s).
        """
        body = self._task if body is None else body
        track = [T for t, T in self._track] if body == self._task else []
        span = self._track[-1][0] - self._track[0][0] if track else 0.0
        if len(track) < 2 or span < REST_WINDOW - 1e-6:
            lin, ang = p.getBaseVelocity(body, physicsClientId=self.client)
            return bool(np.linalg.norm(lin) < 0.02 and np.linalg.norm(ang) < 0.2)
        last = track[-1]
        moves = np.array([np.linalg.norm(T[:3, 3] - last[:3, 3]) for T in track])
        cosines = np.array([(np.trace(T[:3, :3].T @ last[:3, :3]) - 1.0) / 2.0 for T in track])
        turns = np.arccos(np.clip(cosines, -1.0, 1.0))
        return bool(moves.max() <= REST_TRANSLATION and turns.max() <= REST_ROTATION)

    def verdict(self, body: int | None = None) -> TaskVerdict:
        """Success or failure of the watched task, with the reason."""
        body = self._task if body is None else body
        if body is None:
            raise ValueError("no task is being watched: call start_task(body) first")
        inside = self.inside_region(body, tol=0.001)
        at_rest = self.at_rest(body)
        contacts = self.unexpected_contacts
        held = bool(self._holders)
        reasons = [e.describe() for e in contacts if not e.settling][:3]
        reasons += self._dropped
        if held:
            reasons.append("the object is still held")
        if not inside:
            reasons.append("the object is not inside the target region")
        elif not at_rest:
            reasons.append("the object is not at rest")
        return TaskVerdict(
            success=not reasons,
            inside=inside,
            at_rest=at_rest,
            dropped=bool(self._dropped),
            held=held,
            contacts=contacts,
            reason="; ".join(reasons),
        )
