"""Stored models registered in turn: the recognised one, then near misses of the features."""

from __future__ import annotations

import numpy as np
import pytest

from lifelong_manip.pipeline import LifelongPipeline, PipelineConfig, TaskRecord, _Timer
from lifelong_manip.robot import RobotState


class _Robot:
    model = None

    def joint_states(self):
        return RobotState({"right": np.zeros(7), "left": np.zeros(7)})


def _pipeline(tmp_path, accept, **config):
    """A proposed pipeline whose registration accepts the ids in ``accept``."""
    memory = LifelongPipeline.open_memory(tmp_path / "mem")
    pipe = LifelongPipeline(
        _Robot(), PipelineConfig(system="proposed", **config), memory=memory, planner=object()
    )
    tried = []

    def register(object_id, frame, mask, table):
        tried.append(object_id)
        if object_id in accept:
            return f"estimator of {object_id}", ""
        return None, f"{object_id} explains too little"

    pipe._register = register
    return pipe, tried


def _run(pipe, nearest, delta=0.07):
    record = TaskRecord(task=0, system="proposed")
    est = pipe._register_candidates(record, _Timer(record.times), nearest, delta, None, None, None)
    return record, est


def test_the_recognised_model_accepted_is_used(tmp_path):
    pipe, tried = _pipeline(tmp_path, {"a"})
    record, est = _run(pipe, [("a", 0.03), ("b", 0.05)])
    assert est == "estimator of a" and tried == ["a"]
    assert record.recognized_id == "a" and record.registered is True
    assert record.candidates == [{"id": "a", "distance": 0.03, "accepted": True}]


def test_a_rejected_recognition_tries_the_next_recognised_object(tmp_path):
    pipe, tried = _pipeline(tmp_path, {"b"})
    record, est = _run(pipe, [("a", 0.05), ("b", 0.065)])
    assert est == "estimator of b" and tried == ["a", "b"]
    assert record.recognized_id == "b" and record.recognition_distance == 0.065
    assert record.registered is True and record.rejection == ""
    assert [c["accepted"] for c in record.candidates] == [False, True]
    assert record.candidates[0]["reason"] == "a explains too little"


def test_behind_a_rejection_a_near_miss_is_not_verified(tmp_path):
    pipe, tried = _pipeline(tmp_path, {"b"})
    record, est = _run(pipe, [("a", 0.05), ("b", 0.11)])
    assert est is None and tried == ["a"]
    assert record.recognized_id == "a" and record.registered is False


def test_a_near_miss_of_the_features_is_verified_by_registration(tmp_path):
    pipe, tried = _pipeline(tmp_path, {"a"})
    record, est = _run(pipe, [("a", 0.10), ("b", 0.2)])
    assert est == "estimator of a" and tried == ["a"]
    assert record.recognized_id == "a" and record.registered is True


def test_a_rejected_near_miss_leaves_the_object_novel(tmp_path):
    pipe, tried = _pipeline(tmp_path, {"b"})
    record, est = _run(pipe, [("a", 0.10), ("b", 0.115)])
    assert est is None and tried == ["a"]
    assert record.recognized_id is None and record.registered is None
    assert len(record.candidates) == 1 and record.candidates[0]["accepted"] is False


def test_a_rejected_recognition_stays_the_answer_when_nothing_is_accepted(tmp_path):
    pipe, _ = _pipeline(tmp_path, set())
    record, est = _run(pipe, [("a", 0.05), ("b", 0.06)])
    assert est is None
    assert record.recognized_id == "a" and record.registered is False
    assert record.rejection == "a explains too little"


def test_objects_beyond_both_thresholds_are_not_registered(tmp_path):
    pipe, tried = _pipeline(tmp_path, {"a"})
    record, est = _run(pipe, [("a", 0.12), ("b", 0.16)])  # verify_delta 0.12 is exclusive
    assert est is None and tried == [] and record.candidates == []
    assert record.recognized_id is None and record.registered is None


def test_verification_off_registers_only_recognised_objects(tmp_path):
    pipe, tried = _pipeline(tmp_path, {"a"}, verify_delta=0.0)
    record, est = _run(pipe, [("a", 0.09)])
    assert est is None and tried == []
    assert record.recognized_id is None and record.registered is None


def test_candidate_settings_are_checked():
    with pytest.raises(ValueError, match="verify_delta >= 0 and max_candidates >= 1"):
        PipelineConfig(max_candidates=0)
    with pytest.raises(ValueError, match="verify_delta >= 0"):
        PipelineConfig(verify_delta=-0.1)
    with pytest.raises(ValueError, match="cell_margin must be None or >= 0"):
        PipelineConfig(cell_margin=-0.001)
    assert PipelineConfig(cell_margin=None).cell_margin is None
