"""The sphere collision checker: conservative covers, named collisions, and the exact peer."""

import numpy as np
import pytest
import trimesh

from lifelong_manip.planning.collision import (
    _MAX_EDGE,
    AttachedObject,
    CollisionModel,
    fit_spheres,
)
from lifelong_manip.planning.exact import ExactCollisionPeer
from lifelong_manip.robot import RobotModel, StaticCell

pytest.importorskip("coal")


@pytest.fixture(scope="module")
def model():
    return RobotModel()


@pytest.fixture(scope="module")
def cell():
    return StaticCell.from_layout()


@pytest.fixture(scope="module")
def cm(model, cell):
    return CollisionModel(model, cell)


def test_spheres_contain_every_link_mesh(model, cm):
    for arm, chain in model.chains.items():
        s = cm.spheres[arm]
        P = chain.fk(np.zeros(7))
        for i, g in enumerate(chain.geometry):
            if len(g.faces) == 0:
                continue
            # The mesh finely split: every point of every triangle is near one of these.
            V, _ = trimesh.remesh.subdivide_to_size(g.vertices, g.faces, max_edge=_MAX_EDGE)
            if chain.link_names[i] in ("panda_leftfinger", "panda_rightfinger"):
                continue  # covered in the hand's frame over the stroke: tested below
            sel = s.owner == i
            assert np.all(s.link[sel] == i)
            d = np.linalg.norm(V[:, None] - s.centres[sel][None], axis=2) - s.radii[sel]
            assert np.all(d.min(axis=1) <= 1e-9), (arm, chain.link_names[i])
        del P


def test_finger_spheres_hold_the_fingers_at_any_opening(model, cm):
    arm = "right"
    chain = model.chains[arm]
    s = cm.spheres[arm]
    q = np.array(model.specs[arm].home)
    c, r = cm.sphere_world(arm, q)
    for opening in (0.0, 0.03, 0.08):
        P = chain.fk(q, np.full(2, opening / 2))
        for name in ("panda_leftfinger", "panda_rightfinger"):
            i = chain.link_index[name]
            g = chain.geometry[i]
            V = g.vertices @ P[i, :3, :3].T + P[i, :3, 3]
            sel = s.owner == i
            d = np.linalg.norm(V[:, None] - c[sel][None], axis=2) - r[sel]
            assert np.all(d.min(axis=1) <= 1e-9), (name, opening)


def test_fit_spheres_covers_a_box():
    box = trimesh.creation.box([0.2, 0.05, 0.05])
    sph = fit_spheres(box.vertices, box.faces)
    assert 1 <= len(sph) <= 10
    pts = box.sample(500, seed=0) if hasattr(box, "sample") else box.vertices
    d = np.linalg.norm(pts[:, None] - sph[None, :, :3], axis=2) - sph[None, :, 3]
    assert np.all(d.min(axis=1) <= 1e-9)
    with pytest.raises(ValueError, match="vertices"):
        fit_spheres(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))


def _top_down(xyz):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # tool z (the approach) straight down
    T[:3, 3] = xyz
    return T


def _ik(model, arm, xyz):
    q = model.inverse_kinematics(arm, _top_down(xyz), q_seed=np.array(model.specs[arm].home))
    assert q is not None, (arm, xyz)
    return q


def test_home_poses_are_free_and_a_tool_in_the_table_is_not(model, cm):
    for arm in model.arm_names:
        home = np.array(model.specs[arm].home)
        assert not cm.in_collision(arm, home), cm.why(arm, home)
        assert cm.why(arm, home) is None
    q = _ik(model, "right", (0.45, -0.05, 0.2))
    assert cm.why("right", q) is None
    sunk = _ik(model, "right", (0.45, -0.05, -0.03))  # the tool point 3 cm into the table
    assert cm.in_collision("right", sunk)
    assert "table" in cm.why("right", sunk)


def test_the_other_arm_is_an_obstacle(model, cm):
    q_right = _ik(model, "right", (0.45, -0.05, 0.2))
    q_left = _ik(model, "left", (0.52, -0.1, 0.12))  # reaching across into the right's space
    assert not cm.in_collision("left", q_left), cm.why("left", q_left)
    assert not cm.in_collision("right", q_right), cm.why("right", q_right)
    why = cm.why("left", q_left, other_q=q_right)
    assert why is not None and "right arm" in why
    assert "left arm" in cm.why("right", q_right, other_q=q_left)


def test_obstacle_points_and_the_tool_exception(model, cm):
    arm = "right"
    q = _ik(model, arm, (0.45, -0.05, 0.2))
    tip = model.tool_pose(arm, q)[:3, 3]
    cloud = tip + np.random.default_rng(0).uniform(-0.005, 0.005, size=(50, 3))
    assert cm.in_collision(arm, q, obstacles=cloud)
    assert "obstacle" in cm.why(arm, q, obstacles=cloud)
    assert not cm.in_collision(arm, q, obstacles=cloud, ignore_tool_obstacles=True)
    assert not cm.in_collision(arm, q, obstacles=cloud - np.array([0.0, 0.0, 0.1]))


def test_a_held_object_collides_with_the_table(model, cm):
    arm = "right"
    q = _ik(model, arm, (0.45, -0.05, 0.2))
    grid = np.stack(np.meshgrid(*[np.linspace(-0.02, 0.02, 5)] * 2, indexing="ij"), -1)
    grid = grid.reshape(-1, 2)
    # Tool frame: +z is the approach, straight down here; the tool point is 0.2 m up.
    short = AttachedObject(arm, np.column_stack([grid, np.full(len(grid), 0.15)]))
    long = AttachedObject(arm, np.column_stack([grid, np.full(len(grid), 0.205)]))
    assert not cm.in_collision(arm, q, attached=short), cm.why(arm, q, attached=short)
    assert cm.in_collision(arm, q, attached=long)
    why = cm.why(arm, q, attached=long)
    assert "held object" in why and "table" in why
    # 5 mm above the table: inside the default 1 cm margin, clear at a margin of 0.
    near = np.column_stack([grid, np.full(len(grid), 0.195)])
    assert cm.in_collision(arm, q, attached=AttachedObject(arm, near))
    assert not cm.in_collision(arm, q, attached=AttachedObject(arm, near, margin=0.0))
    with pytest.raises(ValueError, match="margin"):
        AttachedObject(arm, near, margin=-1.0)
    with pytest.raises(ValueError, match="held by arm"):
        cm.in_collision("left", np.array(model.specs["left"].home), attached=short)
    with pytest.raises(ValueError, match="points_tool"):
        AttachedObject(arm, np.zeros((3, 2)))


def test_segments_are_checked_between_their_ends(model, cm):
    arm = "right"
    a = _ik(model, arm, (0.25, -0.28, 0.12))  # beside the bin, low
    b = _ik(model, arm, (0.74, -0.28, 0.12))  # beyond it, low
    c = _ik(model, arm, (0.45, -0.05, 0.2))
    for q in (a, b, c):
        assert not cm.in_collision(arm, q), cm.why(arm, q)
    assert cm.segment_free(arm, c, c)
    assert not cm.segment_free(arm, a, b)  # through the bin
    assert cm.segment_why(arm, a, b) is not None
    assert not cm.segment_free(arm, c, _ik(model, arm, (0.45, -0.05, -0.03)))
    with pytest.raises(ValueError, match="resolution"):
        cm.segment_free(arm, a, c, resolution=0.0)


def test_bad_input_is_refused(cm):
    with pytest.raises(ValueError, match="unknown arm"):
        cm.in_collision("middle", np.zeros(7))
    with pytest.raises(ValueError, match=r"\(7,\)"):
        cm.in_collision("left", np.zeros(6))
    with pytest.raises(ValueError, match="obstacles"):
        cm.in_collision("left", np.zeros(7), obstacles=np.zeros((4, 2)))
    with pytest.raises(ValueError, match="margin"):
        CollisionModel(cm.model, cm.cell, margin=-0.01)


def test_the_spheres_never_miss_what_the_exact_meshes_find(model, cm):
    """Criterion: every state whose exact mesh distance is below the margin is flagged.

    The exact peer is coal's distance between the link meshes (fingers at a
    random opening) and the cell's boxes, the other arm's meshes at home and
    the arm's own link pairs that the checker covers.
    """
    peer = ExactCollisionPeer(model, cm)
    rng = np.random.default_rng(7)
    n, missed, exact_free = 0, 0, 0
    for arm in model.arm_names:
        lo, hi = model.joint_limits(arm)
        qs = rng.uniform(lo, hi, size=(1000, 7))
        for q in qs:
            n += 1
            if cm.in_collision(arm, q):
                continue  # flagged: cannot be a miss
            d = peer.distance(arm, q, rng.uniform(0.0, 0.08), cm.margin)
            exact_free += 1
            missed += d < cm.margin
    assert n == 2000 and exact_free > 200
    assert missed == 0
