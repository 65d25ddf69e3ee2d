"""PRM* roadmaps: in-view, collision-free nodes and edges, the k-nearest rule, the cache."""

import numpy as np
import pytest

from lifelong_manip.planning import roadmap as roadmap_module
from lifelong_manip.planning.collision import CollisionModel
from lifelong_manip.planning.roadmap import (
    ROADMAP_VERSION,
    Roadmap,
    RoadmapConfig,
    load_or_build,
    roadmap_key,
)
from lifelong_manip.robot import RobotModel, StaticCell, default_camera

SMALL = RoadmapConfig(n_nodes=120, seed=3)


@pytest.fixture(scope="module")
def setup():
    model = RobotModel()
    cell = StaticCell.from_layout()
    return model, CollisionModel(model, cell), default_camera()


@pytest.fixture(scope="module")
def rm(setup):
    model, cm, camera = setup
    return Roadmap.build(model, cm, camera, "right", SMALL)


def test_the_prm_star_rule():
    config = RoadmapConfig()
    k = config.neighbours(1000)
    assert k == int(np.ceil(np.e * (1 + 1 / 7) * np.log(1000)))
    assert config.neighbours(2000) > k
    assert RoadmapConfig(k_prm=1.0).neighbours(1000) == int(np.ceil(np.log(1000)))
    with pytest.raises(ValueError, match="n_nodes"):
        RoadmapConfig(n_nodes=1)


def test_nodes_are_free_in_view_and_include_home_and_task_poses(setup, rm):
    model, cm, camera = setup
    assert rm.arm == "right"
    assert len(rm) >= SMALL.n_nodes + 1
    assert rm.meta["n_task_nodes"] > 0
    np.testing.assert_allclose(rm.nodes[0], model.specs["right"].home)
    assert np.all(cm.states_free("right", rm.nodes))
    lo, hi = model.joint_limits("right")
    assert np.all((rm.nodes >= lo) & (rm.nodes <= hi))
    # Every random node keeps the tool point in the image.
    n_fixed = len(rm) - SMALL.n_nodes
    tips = np.array([model.tool_pose("right", q)[:3, 3] for q in rm.nodes[n_fixed:]])
    uv, z = camera.project_world(tips)
    assert np.all(camera.in_image(uv, margin=SMALL.view_margin)) and np.all(z > SMALL.min_depth)


def test_edges_are_symmetric_free_and_among_the_nearest(setup, rm):
    model, cm, camera = setup
    pairs = rm.edge_pairs()
    assert len(pairs) == rm.n_edges > len(rm)
    for i, j in pairs[:: max(1, len(pairs) // 40)]:
        assert i in rm.adjacency[j] and j in rm.adjacency[i]
        assert cm.segment_free("right", rm.nodes[i], rm.nodes[j])
    # Each edge joins a node to one of its k nearest (k from the PRM* rule).
    k = rm.meta["k"]
    assert k == SMALL.neighbours(len(rm))
    d = np.linalg.norm(rm.nodes[:, None] - rm.nodes[None], axis=2)
    kth = np.sort(d, axis=1)[:, k]
    for i, j in pairs:
        assert d[i, j] <= max(kth[i], kth[j]) + 1e-12


def test_save_and_load_round_trip(rm, tmp_path):
    path = tmp_path / "rm.npz"
    rm.save(path)
    back = Roadmap.load(path)
    np.testing.assert_array_equal(back.nodes, rm.nodes)
    np.testing.assert_array_equal(back.indptr, rm.indptr)
    np.testing.assert_array_equal(back.indices, rm.indices)
    assert back.arm == rm.arm and back.meta["k"] == rm.meta["k"]


def test_a_file_of_another_version_is_refused(rm, tmp_path, monkeypatch):
    path = tmp_path / "old.npz"
    monkeypatch.setattr(roadmap_module, "ROADMAP_VERSION", ROADMAP_VERSION + 1)
    rm.save(path)
    monkeypatch.undo()
    with pytest.raises(ValueError, match="version"):
        Roadmap.load(path)


def test_load_or_build_caches_by_key(setup, tmp_path, monkeypatch):
    model, cm, camera = setup
    config = RoadmapConfig(n_nodes=40, seed=1, task_nodes=False)
    first = load_or_build(model, cm, camera, "left", config, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("roadmap-left-*.npz"))) == 1

    def refuse(*args, **kwargs):
        raise AssertionError("the cached roadmap should have been loaded")

    monkeypatch.setattr(Roadmap, "build", refuse)
    again = load_or_build(model, cm, camera, "left", config, cache_dir=tmp_path)
    np.testing.assert_array_equal(again.nodes, first.nodes)
    assert again.key == first.key == roadmap_key(model, cm, camera, "left", config)
    # Another configuration, camera or margin is another key.
    other = RoadmapConfig(n_nodes=40, seed=2, task_nodes=False)
    assert roadmap_key(model, cm, camera, "left", other) != first.key
    T = camera.T_world_cam.copy()
    T[0, 3] += 0.01
    assert roadmap_key(model, cm, camera.with_pose(T), "left", config) != first.key
    assert roadmap_key(model, cm, camera, "right", config) != first.key


def test_an_unknown_arm_is_refused(setup):
    model, cm, camera = setup
    with pytest.raises(ValueError, match="unknown arm"):
        Roadmap.build(model, cm, camera, "middle", SMALL)
