"""The lifelong pipeline and ``lifelong-manip run``: figures, records, resume, bad input."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lifelong_manip.experiments.lifelong import (
    ExperimentOptions,
    OutputExistsError,
    _recognition_outcome,
    load_objects,
    read_records,
    run_experiment,
    sequence_tasks,
    summarize,
)
from lifelong_manip.memory import ObjectMemory
from lifelong_manip.pipeline import LifelongPipeline, PipelineConfig


# ----------------------------------------------------------------- fast units
def test_sequence_in_a_given_order_and_unknown_names():
    assets = load_objects(None)
    order = ["sugar_box", "cracker_box", "sugar_box"]
    tasks = sequence_tasks("short", 3, assets, order=order)
    assert [t.object_name for t in tasks] == order
    assert [t.index for t in tasks] == [0, 1, 2]
    again = sequence_tasks("short", 3, assets, order=order)
    assert [t.to_dict() for t in tasks] == [t.to_dict() for t in again]
    short = sequence_tasks("short", 0, assets)
    assert len(short) == 12 and {t.object_name for t in short} == set(assets)
    assert len(sequence_tasks("paper", 0, assets)) == 55
    with pytest.raises(ValueError, match="unknown object.*teapot"):
        sequence_tasks("short", 0, assets, order=["teapot"])


def test_recognition_outcomes():
    labels = {"obj-1": {"object": "sugar_box"}, "obj-2": {"object": "cracker_box"}}
    assert _recognition_outcome("obj-1", "sugar_box", {"sugar_box"}, labels) == "tp"
    assert _recognition_outcome("obj-2", "sugar_box", {"sugar_box"}, labels) == "fp"
    assert _recognition_outcome(None, "sugar_box", {"sugar_box"}, labels) == "fn"
    assert _recognition_outcome(None, "mustard_bottle", {"sugar_box"}, labels) == "tn"


def _row(system, task, **kw):
    row = {
        "system": system,
        "task": task,
        "object": "sugar_box",
        "success": True,
        "reason": "",
        "actions": ["pick", "place"],
        "handoff": False,
        "active_perception": False,
        "recognition": None,
        "registered": None,
        "reused": False,
        "uncertainty_ratio": None,
    }
    row.update(kw)
    return row


def test_summarize_counts_what_the_records_say():
    rows = [
        _row("proposed", 0, recognition="tn"),
        _row("proposed", 1, recognition="tp", registered=True, reused=True, uncertainty_ratio=0.5),
        _row("proposed", 2, recognition="fp", registered=False, success=False, handoff=True),
        _row("proposed", 3, recognition="fp", registered=True, reused=True, uncertainty_ratio=0.9),
        _row("baseline", 0, active_perception=True),
        _row("baseline", 1, success=False),
    ]
    settled = {"contacts": [{"a": "bin wall", "b": "object", "settling": True}]}
    rows[0]["judge"] = settled
    rows[2]["judge"] = settled  # a failed task is not counted
    out = summarize(rows, ("proposed", "baseline"))
    p, b = out["proposed"], out["baseline"]
    assert (p["tasks"], p["success"], p["handoff"], p["active_perception"]) == (4, 3, 1, 0)
    assert p["recognition"] == {"tp": 1, "fn": 0, "fp": 2, "tn": 1}
    assert p["rejected"] == {"total": 1, "false_recognitions": 1}
    assert p["fp_executed"] == 1
    assert p["uncertainty_ratio_mean"] == pytest.approx(0.7)
    assert p["uncertainty_ratio_min"] == pytest.approx(0.5)
    assert (b["tasks"], b["success"], b["active_perception"]) == (2, 1, 1)
    assert "recognition" not in b
    assert (p["settled_against_wall"], b["settled_against_wall"]) == (1, 0)


def test_records_with_a_line_cut_by_a_crash(tmp_path):
    path = tmp_path / "tasks.jsonl"
    path.write_text('{"task": 0}\n{"task": 1}\n{"task": 2, "sys')
    assert [r["task"] for r in read_records(path)] == [0, 1]
    path.write_text('{"task": 0}\nnot json\n{"task": 2}\n')
    with pytest.raises(ValueError, match="line 2"):
        read_records(path)
    assert read_records(tmp_path / "missing.jsonl") == []


def test_jobs_cut_the_memoryless_systems_and_keep_the_proposed_whole(tmp_path):
    from lifelong_manip.experiments.lifelong import _jobs

    tasks = [{"i": i} for i in range(55)]
    systems = ("proposed", "no_reuse", "baseline")
    options = ExperimentOptions(out=tmp_path, memory=tmp_path / "m", systems=systems, workers=2)
    jobs = _jobs(tasks, options, n_proc=2)
    # The proposed robots come first, whole (their tasks share one memory, in order).
    assert [(j.system, j.part) for j in jobs[:2]] == [("proposed", None)] * 2
    assert [j.indices for j in jobs[:2]] == [list(range(0, 55, 2)), list(range(1, 55, 2))]
    for system in ("no_reuse", "baseline"):
        parts = [j for j in jobs if j.system == system]
        assert len(parts) == 8 and all(len(j.indices) >= 3 for j in parts)
        assert sorted(i for j in parts for i in j.indices) == list(range(55))
        assert len({j.key for j in parts}) == 8 and {j.row for j in parts} == {system}
    # The parts alternate between the systems, so both progress together.
    assert [j.system for j in jobs[2:6]] == ["no_reuse", "baseline"] * 2
    # One process: one job per system, in order.
    single = _jobs(tasks, replace(options, workers=1), n_proc=1)
    assert [(j.system, j.part, len(j.indices)) for j in single] == [(s, None, 55) for s in systems]


def test_a_task_sees_the_same_noise_in_any_job():
    from lifelong_manip.experiments.lifelong import _task_seeds

    a = [g.random(3) for g in _task_seeds(0, "baseline", 7)]
    b = [g.random(3) for g in _task_seeds(0, "baseline", 7)]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[0], a[1])  # the robot's and the pipeline's streams differ
    other = [g.random(3) for g in _task_seeds(0, "baseline", 8)]
    assert not np.allclose(a[0], other[0])
    assert not np.allclose(a[0], _task_seeds(0, "no_reuse", 7)[0].random(3))


def test_a_job_log_takes_info_and_the_console_keeps_its_level(tmp_path, caplog):
    from lifelong_manip.experiments.lifelong import _job_log

    package = logging.getLogger("lifelong_manip")
    level, propagate = package.level, package.propagate
    with caplog.at_level(logging.WARNING):
        with _job_log(tmp_path, "proposed/1") as path:
            logging.getLogger("lifelong_manip.pipeline").info("an info line")
            logging.getLogger("lifelong_manip.pipeline").warning("a warning line")
    text = path.read_text()
    assert path.name == "proposed-1.log"
    assert "an info line" in text and "a warning line" in text
    assert [r.getMessage() for r in caplog.records] == ["a warning line"]
    assert (package.level, package.propagate) == (level, propagate)


def test_bad_input_gets_clear_errors(tmp_path):
    empty = tmp_path / "objects"
    (empty / "thing").mkdir(parents=True)
    (empty / "thing" / "notes.txt").write_text("no mesh here")
    with pytest.raises(ValueError, match="no usable object mesh"):
        load_objects(empty)
    out = tmp_path / "out"
    out.mkdir()
    (out / "something.txt").write_text("keep me")
    options = ExperimentOptions(out=out, memory=tmp_path / "mem")
    with pytest.raises(OutputExistsError, match="--resume.*--overwrite"):
        run_experiment(options)
    assert (out / "something.txt").read_text() == "keep me"
    with pytest.raises(OutputExistsError, match="not an output folder"):
        run_experiment(ExperimentOptions(out=out, memory=tmp_path / "mem", overwrite=True))
    assert (out / "something.txt").exists()
    not_memory = tmp_path / "not-memory"
    not_memory.mkdir()
    (not_memory / "photo.jpg").write_bytes(b"\xff\xd8")
    with pytest.raises(ValueError, match="not an object memory"):
        run_experiment(ExperimentOptions(out=tmp_path / "out2", memory=not_memory, max_tasks=1))
    assert (not_memory / "photo.jpg").exists()
    with pytest.raises(ValueError, match="resume and overwrite"):
        ExperimentOptions(out=out, memory=tmp_path / "m", resume=True, overwrite=True)
    with pytest.raises(ValueError, match="systems"):
        ExperimentOptions(out=out, memory=tmp_path / "m", systems=("oracle",))


def test_only_the_proposed_system_takes_a_memory(tmp_path):
    with pytest.raises(ValueError, match="needs an object memory"):
        LifelongPipeline(None, PipelineConfig(system="proposed"))
    memory = ObjectMemory(tmp_path / "mem")
    for system in ("no_reuse", "baseline"):
        with pytest.raises(ValueError, match="takes no memory"):
            LifelongPipeline(None, PipelineConfig(system=system), memory=memory)
    memory.close()
    with pytest.raises(ValueError, match="system must be one of"):
        PipelineConfig(system="oracle")


# ---------------------------------------------------------------- end to end
def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "lifelong_manip.cli", "run", *args]


def _quick_run(tmp_path: Path, memory: Path, *args: str) -> subprocess.CompletedProcess:
    """``lifelong-manip run --fast --fps 5 --quiet`` into ``tmp_path / "out"``."""
    return subprocess.run(
        _cli(
            *args,
            "--fast",
            "--fps",
            "5",
            "--memory",
            str(memory),
            "--out",
            str(tmp_path / "out"),
            "--quiet",
        ),
        capture_output=True,
        text=True,
        timeout=900,
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """One short run, killed with Ctrl-C after its first task and resumed."""
    root = tmp_path_factory.mktemp("lifelong")
    common = [
        "--sequence",
        "mustard_bottle,mustard_bottle",
        "--fast",
        "--fps",
        "5",
        "--jobs",
        "1",
        "--seed",
        "7",
        "--systems",
        "proposed,baseline",
        "--memory",
        str(root / "mem"),
        "--out",
        str(root / "out"),
        "--quiet",
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        _cli(*common), stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env
    )
    records = root / "out" / "tasks.jsonl"
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and proc.poll() is None:
        if records.exists() and read_records(records):
            break
        time.sleep(0.2)
    killed = proc.poll() is None
    if killed:
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    first = read_records(records)
    resumed = subprocess.run(
        _cli(*common, "--resume"), capture_output=True, text=True, env=env, timeout=900
    )
    return {
        "root": root,
        "killed": killed,
        "kill_rc": proc.returncode,
        "kill_err": err,
        "first": first,
        "resumed": resumed,
    }


@pytest.mark.slow
def test_ctrl_c_keeps_finished_tasks_and_resume_completes_them(run_dir):
    assert run_dir["killed"], "the run finished before it could be interrupted"
    assert run_dir["kill_rc"] == 130
    assert "--resume" in run_dir["kill_err"]
    assert len(run_dir["first"]) >= 1
    resumed = run_dir["resumed"]
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    records = read_records(run_dir["root"] / "out" / "tasks.jsonl")
    keys = [(r["system"], r["task"]) for r in records]
    assert sorted(keys) == sorted(
        {("proposed", 0), ("proposed", 1), ("baseline", 0), ("baseline", 1)}
    ), keys
    assert len(keys) == len(set(keys)), "a finished task was run again"
    assert records[0] == run_dir["first"][0]
    assert "Table I" in resumed.stdout
    results = json.loads((run_dir["root"] / "out" / "results.json").read_text())
    assert results["resumed"] is True  # its wall_s is the resumed part's only


@pytest.mark.slow
def test_the_repeated_object_is_recognised_and_registered(run_dir):
    out = run_dir["root"] / "out"
    rows = {(r["system"], r["task"]): r for r in read_records(out / "tasks.jsonl")}
    first, second = rows[("proposed", 0)], rows[("proposed", 1)]
    assert first["recognition"] == "tn" and first["memory_id"]
    assert second["recognition"] == "tp"
    assert second["recognized_id"] == first["memory_id"]
    assert second["registered"] is True and second["reused"] is True
    assert 0 < second["uncertainty_ratio"] <= 1.0
    assert len(second["planned"]) <= len(first["planned"])
    for row in rows.values():
        assert {"system", "task", "object", "success", "actions", "reason"} <= set(row)
        assert row["object"] == "mustard_bottle"
        if "place" in row["actions"]:
            # Tracked and fused in hand from the pick to the release.
            assert row["tracked_frames"] > 0 and row["tracked_frames"] == row["frames"]
    assert rows[("baseline", 1)]["recognition"] is None


@pytest.mark.slow
def test_the_output_folder_holds_parsable_results(run_dir):
    out = run_dir["root"] / "out"
    results = json.loads((out / "results.json").read_text())
    for system in ("proposed", "baseline"):
        assert results[system]["tasks"] == 2
        for key in ("success", "handoff", "active_perception"):
            assert 0 <= results[system][key] <= 2
    assert "no_reuse" not in results
    p = results["proposed"]
    assert p["recognition"]["tp"] == 1 and p["recognition"]["tn"] == 1
    assert p["fp_executed"] == 0
    assert set(p["rejected"]) == {"total", "false_recognitions"}
    assert results["wall_s"] > 0
    for name in ("summary.md", "report.html", "cumulative_success.png", "sequence.json"):
        assert (out / name).stat().st_size > 0
    assert "Table I" in (out / "summary.md").read_text()
    # One INFO log per job, appended across the killed run and its resumption.
    logs = {p.name: p.read_text() for p in (out / "logs").iterdir()}
    assert set(logs) == {"proposed-0.log", "baseline.log"}
    for text in logs.values():
        assert "task 1: mustard_bottle" in text and "the judge's verdict" in text
    assert "INFO" not in run_dir["resumed"].stderr  # the console stays at WARNING
    memory = ObjectMemory(run_dir["root"] / "mem", create=False)
    assert len(memory) == 1 and memory.verify() == []
    info = memory.info(first_id(out))
    assert info["model_version"] == 2 and info["task_count"] >= 1  # added, then updated
    memory.close()


def first_id(out: Path) -> str:
    return next(r["memory_id"] for r in read_records(out / "tasks.jsonl") if r["task"] == 0)


@pytest.mark.slow
def test_the_baseline_never_touches_the_memory(tmp_path):
    memory = tmp_path / "never"
    rc = _quick_run(tmp_path, memory, "--sequence", "sugar_box", "--systems", "baseline")
    assert rc.returncode == 0, rc.stderr[-2000:]
    assert not memory.exists()
    rows = read_records(tmp_path / "out" / "tasks.jsonl")
    assert [r["system"] for r in rows] == ["baseline"]
    assert rows[0]["memory_id"] is None and rows[0]["recognized_id"] is None
    assert np.isfinite(rows[0]["volume_first_m3"])


@pytest.mark.slow
def test_two_robots_share_one_memory(tmp_path):
    memory = tmp_path / "mem"
    rc = _quick_run(
        tmp_path,
        memory,
        "--sequence",
        "mustard_bottle,mustard_bottle,mustard_bottle,mustard_bottle",
        "--seed",
        "5",
        "--systems",
        "proposed",
        "--workers",
        "2",
        "--jobs",
        "2",
    )
    assert rc.returncode == 0, rc.stderr[-2000:]
    rows = read_records(tmp_path / "out" / "tasks.jsonl")
    assert sorted((r["worker"], r["task"]) for r in rows) == [(0, 0), (0, 2), (1, 1), (1, 3)]
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    p = results["proposed"]
    assert p["memory_problems"] == 0 and results["workers"] == 2
    # A recognition counts as another robot's when the record it matched was
    # stored by the other worker.
    authors = {r["memory_id"]: r["robot"] for r in rows if r["memory_id"] and not r["reused"]}
    cross = sum(
        r["recognition"] == "tp" and authors.get(r["recognized_id"], r["robot"]) != r["robot"]
        for r in rows
    )
    assert p["cross_worker_recognitions"] == cross
    mem = ObjectMemory(memory, create=False)
    assert mem.verify() == []
    assert len(mem) == len(authors)  # one record per object stored as new, none lost
    mem.close()


def test_an_interrupt_is_remembered_even_if_a_library_swallows_it(monkeypatch):
    import lifelong_manip.experiments.lifelong as lifelong

    monkeypatch.setattr(lifelong, "_interrupted", False)
    with pytest.raises(KeyboardInterrupt):
        lifelong.note_interrupt(signal.SIGINT, None)
    # Caught by someone inside a task: the sequence still stops before the next one.
    assert lifelong._interrupted


def test_chamfer_takes_the_recorded_alignment_that_fits_best(tmp_path, monkeypatch):
    """A last task that ended with the pose off must not misplace a good model."""
    from lifelong_manip.experiments import lifelong
    from lifelong_manip.perception import find_table, segment_object
    from lifelong_manip.sim.tasks import Task
    from lifelong_manip.sim.world import SimWorld
    from lifelong_manip.tsdf import TSDFConfig, TSDFVolume

    with SimWorld(with_robot=False) as world:
        body = world.setup_task(Task(0, "cracker_box", 0, 0.5, (0.45, 0.02)))
        T_true = world.judge.object_pose(body)
        frame = world.capture(np.random.default_rng(0))
    table = find_table(frame, np.random.default_rng(0))
    mask = segment_object(frame, table, workspace=world.layout.workspace())
    model = TSDFVolume.from_first_view(frame, mask, table, TSDFConfig(voxel_size=0.003))

    class _Memory:
        def __contains__(self, object_id):
            return object_id == "obj-000001"

        def info(self, object_id):
            return {"task_count": 1}

        def load_model(self, object_id):
            return model

        def close(self):
            pass

    monkeypatch.setattr(LifelongPipeline, "open_memory", staticmethod(lambda root: _Memory()))
    good = np.linalg.inv(T_true) @ model.T_world_obj
    off = good.copy()
    off[:3, 3] += [0.10, -0.05, 0.08]  # the last task's estimate was 14 cm off
    assets = {"cracker_box": load_objects(None)["cracker_box"]}

    def figure(*poses):
        root = tmp_path / f"mem{len(list(tmp_path.iterdir()))}"
        root.mkdir()
        for T in poses:
            row = {"id": "obj-000001", "object": "cracker_box", "T_asset_model": T.tolist()}
            lifelong._append_json(root / lifelong.LABELS_NAME, row)
        return lifelong._chamfer(root, assets)[0]["cracker_box"]["one_sided"]

    right, wrong = figure(good), figure(off)
    assert wrong > right + 20.0  # mm: the misplaced model is far from the mesh
    assert figure(good, off) == pytest.approx(right)
