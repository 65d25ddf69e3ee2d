"""A stored model's registration: a rejected one's best hypotheses refined and tested again."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from lifelong_manip.perception import find_table, segment_object
from lifelong_manip.pipeline import LifelongPipeline, PipelineConfig
from lifelong_manip.pose import ParticleFilter, PoseResult, pose_errors
from lifelong_manip.sim.tasks import Task
from lifelong_manip.sim.world import SimWorld
from lifelong_manip.tsdf import TSDFConfig, TSDFVolume

TSDF = TSDFConfig(voxel_size=0.002, truncation_voxels=3.0)


@pytest.fixture(scope="module")
def view():
    """A cracker box on the table: one noisy frame, its mask, the table, its model."""
    with SimWorld(with_robot=False) as world:
        world.setup_task(Task(0, "cracker_box", 0, 0.5, (0.45, 0.02)))
        frame = world.capture(np.random.default_rng(0))
    table = find_table(frame, np.random.default_rng(0))
    mask = segment_object(frame, table, workspace=world.layout.workspace())
    # The model fused from this very view: its frame's true pose is its T_world_obj.
    model = TSDFVolume.from_first_view(frame, mask, table, TSDF)
    return frame, mask, table, model


class _Memory:
    def __init__(self, model):
        self.model = model

    def load_model(self, object_id):
        return self.model.copy()


def _pipeline(model, monkeypatch, result_of, **config):
    """A proposed pipeline whose particle filter returns ``result_of(frame, truth)``."""
    pipe = LifelongPipeline.__new__(LifelongPipeline)
    pipe.config = PipelineConfig(system="proposed", tsdf=TSDF, **config)
    pipe.memory = _Memory(model)
    pipe.rng = np.random.default_rng(0)
    pipe._excluded_boxes = list

    def estimate(self, volume, frame, mask, table, rng):
        return result_of(frame, model.T_world_obj)

    monkeypatch.setattr(ParticleFilter, "estimate", estimate)
    return pipe


def _off(T_world_obj, frame, metres):
    """``T_world_obj`` moved toward the camera by ``metres``."""
    T = T_world_obj.copy()
    T[:3, 3] += (
        (frame.camera.position - T[:3, 3])
        / np.linalg.norm(frame.camera.position - T[:3, 3])
        * metres
    )
    return T


def _result(frame, T_world_obj, accepted):
    pf = ParticleFilter()
    return pf, PoseResult(
        accepted,
        frame.camera.T_cam_world @ T_world_obj if accepted else None,
        T_world_obj if accepted else None,
        0,
        0.0,
        0.0,
        0.0,
        0.0,
        "" if accepted else "every hypothesis failed the rejection tests (test)",
    )


def test_a_right_model_off_by_a_centimetre_is_accepted_once_refined(view, monkeypatch):
    frame, mask, table, model = view
    pf = ParticleFilter()

    def rejected(frame, truth):
        # The particle filter's best lands 1 cm nearer the camera: the box then stands
        # in space the camera saw through, and fails the tests as it is.
        T_cam = frame.camera.T_cam_world @ _off(truth, frame, 0.01)
        (check,) = pf.check(model, T_cam, frame, mask, table)
        assert not check.passed
        return replace(_result(frame, truth, False)[1], checks=(check,))

    pipe = _pipeline(model, monkeypatch, rejected)
    estimator, reason = pipe._register("obj-000001", frame, mask, table)
    assert estimator is not None, reason
    t_err, r_err = pose_errors(estimator.T_world_obj, model.T_world_obj)
    assert t_err < 0.004 and r_err < 3.0  # degrees
    # Without the second look, the same hypothesis is rejected with the filter's reason.
    pipe = _pipeline(model, monkeypatch, rejected, refine_rejected=0)
    estimator, reason = pipe._register("obj-000001", frame, mask, table)
    assert estimator is None and "failed the rejection tests" in reason


def test_no_worse_compares_the_refined_pose_with_the_filters(view):
    frame, mask, table, model = view
    pf = ParticleFilter()
    truth, off = model.T_world_obj, _turned(model.T_world_obj, 12.0)
    assert LifelongPipeline._no_worse(pf, model, frame, mask, table, off, truth)
    assert not LifelongPipeline._no_worse(pf, model, frame, mask, table, truth, off)


def test_refine_rejected_must_not_be_negative():
    with pytest.raises(ValueError, match="refine_rejected >= 0, got -1"):
        PipelineConfig(refine_rejected=-1)


def _turned(T_world_obj, degrees):
    """``T_world_obj`` turned about the world's vertical through its origin."""
    a = np.deg2rad(degrees)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    T = T_world_obj.copy()
    T[:3, :3] = R @ T[:3, :3]
    return T


def test_a_refinement_far_from_the_filters_pose_must_pass_the_tests(view, monkeypatch):
    frame, mask, table, model = view

    def accepted(frame, truth):
        return _result(frame, _turned(truth, 12.0), True)[1]

    # ICP corrects the 12 degrees; the corrected pose passes the tests and stands.
    pipe = _pipeline(model, monkeypatch, accepted)
    estimator, reason = pipe._register("obj-000001", frame, mask, table)
    assert estimator is not None, reason
    t_err, r_err = pose_errors(estimator.T_world_obj, model.T_world_obj)
    assert t_err < 0.004 and r_err < 1.0  # degrees
    # A correction that fails the tests and scores worse is refused: the filter's
    # pose stands.
    pipe = _pipeline(model, monkeypatch, accepted)
    monkeypatch.setattr(LifelongPipeline, "_no_worse", staticmethod(lambda *a: False))
    estimator, _ = pipe._register("obj-000001", frame, mask, table)
    _, r_err = pose_errors(estimator.T_world_obj, model.T_world_obj)
    assert r_err == pytest.approx(12.0, abs=1e-6)
    # Within refine_tested_beyond the refined pose is taken untested, as before.
    pipe = _pipeline(model, monkeypatch, accepted, refine_tested_beyond=(0.05, 20.0))
    estimator, _ = pipe._register("obj-000001", frame, mask, table)
    _, r_err = pose_errors(estimator.T_world_obj, model.T_world_obj)
    assert r_err < 1.0
