import copy
import re

import numpy as np
import pytest

from lifelong_manip.experiments.report import (
    PAPER_TABLE_I,
    check_goals,
    write_report,
)

PNG = b"\x89PNG\r\n\x1a\n"
OBJECTS = ("cracker_box", "mustard bottle", "soup_can")
N_TASKS = 12


def make_records(rng, systems=("proposed", "no_reuse", "baseline"), n=N_TASKS):
    """Synthetic tasks.jsonl lines; returns the records and the counts per system."""
    records, counts = [], {}
    reasons = (
        "no grasp or suction point can be reached",
        "left arm panda_link6 touched bin wall at t = 3.21 s (2.0 mm)",
        "the object is not inside the target region; released 4.2 cm above its support",
    )
    for s in systems:
        c = {"tasks": n, "success": 0, "handoff": 0, "active_perception": 0}
        for t in range(n):
            success = bool(rng.random() < 0.75)
            handoff = bool(rng.random() < 0.3)
            ap = bool(rng.random() < 0.3)
            actions = ["pick"] + (["active_perception"] if ap else [])
            actions += (["handoff"] if handoff else []) + ["place"]
            recognition = None
            ratio = None
            if s == "proposed":
                recognition = (
                    ("tn", "tn", "tn")[t] if t < 3 else str(rng.choice(["tp", "fn", "tp"]))
                )
                ratio = None if t % 5 == 4 else float(rng.uniform(0.3, 0.9))
            records.append(
                {
                    "system": s,
                    "task": t,
                    "object": OBJECTS[t % 3],
                    "success": success,
                    "reason": "" if success else reasons[int(rng.integers(len(reasons)))],
                    "actions": actions,
                    "handoff": handoff,
                    "active_perception": ap,
                    "recognition": recognition,
                    "recognized_id": None,
                    "registered": None if s == "baseline" else True,
                    "uncertainty_ratio": ratio,
                    "volume_first_m3": 1e-3,
                    "volume_used_m3": None if ratio is None else 1e-3 * ratio,
                    "times": {
                        "perception": 0.5,
                        "registration": 0.2,
                        "planning": 1.0,
                        "execution": 3.0,
                        "tracking": 0.7,
                    },
                    "worker": t % 2,
                }
            )
            c["success"] += success
            c["handoff"] += handoff
            c["active_perception"] += ap
        counts[s] = c
    # The runner writes the lines as workers finish, not in task order.
    order = rng.permutation(len(records))
    return [records[i] for i in order], counts


def make_results(records, counts):
    results = {s: dict(c) for s, c in counts.items()}
    if "proposed" in results:
        prop = [r for r in records if r["system"] == "proposed"]
        ratios = [r["uncertainty_ratio"] for r in prop if r["uncertainty_ratio"] is not None]
        outcomes = [r["recognition"] for r in prop]
        results["proposed"].update(
            {
                "uncertainty_ratio_mean": float(np.mean(ratios)),
                "uncertainty_ratio_min": float(np.min(ratios)),
                "recognition": {k: outcomes.count(k) for k in ("tp", "fn", "fp", "tn")},
                "rejected": {"total": 1, "false_recognitions": 0},
                "fp_executed": 0,
                "chamfer_mm": {"cracker_box": {"one_sided": 2.1, "symmetric": 3.0}},
                "cross_worker_recognitions": 2,
            }
        )
    results.update(
        {"wall_s": 512.3, "cpu": "test cpu, 2 cores", "seed": 0, "protocol": "short", "workers": 2}
    )
    return results


def make_models(rng):
    gt = rng.uniform(-0.05, 0.05, (500, 3))
    rec = gt + rng.normal(0.0, 0.002, gt.shape)
    return {"cracker_box": {"rec": rec, "gt": gt, "one_sided": 2.1, "symmetric": 3.0}}


def table_one(summary):
    return summary.split("## Table I", 1)[1].split("\n## ", 1)[0]


def table_one_row(summary, label):
    lines = table_one(summary).splitlines()
    rows = [line for line in lines if line.startswith(f"| {label} |")]
    assert len(rows) == 1, (label, rows)
    return [c.strip() for c in rows[0].strip("|").split("|")]


def differs_section(summary):
    return summary.split("## Where simulation differs from the paper", 1)[1].split("\n## ", 1)[0]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    rng = np.random.default_rng(0)
    records, counts = make_records(rng)
    results = make_results(records, counts)
    models = make_models(rng)
    paths = write_report(tmp_path_factory.mktemp("report"), results, records, models)
    return paths, results, records, counts


def test_every_file_is_written(run):
    paths, *_ = run
    expected = {
        "summary",
        "report",
        "uncertainty_ratio",
        "cumulative_success",
        "actions",
        "recognition",
        "model_cracker_box",
    }
    assert set(paths) == expected
    for key, path in paths.items():
        assert path.is_file() and path.stat().st_size > 0, key
        if path.suffix == ".png":
            assert path.read_bytes().startswith(PNG), key
    assert paths["summary"].name == "summary.md"
    assert paths["report"].name == "report.html"
    assert all(p.parent == paths["summary"].parent for p in paths.values())


def test_table_one_rows_match_the_input(run):
    paths, _, _, counts = run
    summary = paths["summary"].read_text()
    for s, c in counts.items():
        cells = table_one_row(summary, s)
        n = c["tasks"]
        assert cells[1] == str(n)
        assert cells[2].startswith(f"{c['success']}/{n}")
        assert cells[3].startswith(f"{c['handoff']}/{n}")
        assert cells[4].startswith(f"{c['active_perception']}/{n}")
    paper = table_one_row(summary, "proposed, paper (real robot)")
    assert paper[2].startswith("54/55") and paper[3].startswith("20/55")
    assert paper[4].startswith("8/55")
    paper = table_one_row(summary, "baseline, paper (real robot)")
    assert paper[2].startswith("47/55") and paper[3].startswith("37/55")
    assert paper[4].startswith("35/55")


def test_summary_sections(run):
    paths, results, records, _ = run
    summary = paths["summary"].read_text()
    rec = results["proposed"]["recognition"]
    tp, fn, fp, tn = rec["tp"], rec["fn"], rec["fp"], rec["tn"]
    assert f"| {tp} | {fn} | {fp} | {tn} | 1.00 | {tp / (tp + fn):.2f} |" in summary
    assert "cross-worker recognitions" in summary
    assert f"mean {results['proposed']['uncertainty_ratio_mean']:.2f}" in summary
    assert "| cracker_box | 2.1 | 3.0 | met |" in summary
    assert "512.3 s (0:08:32)" in summary
    # Every failed task is listed with its reason, counted by kind (numbers as #,
    # details in parentheses dropped).
    failed = [r for r in records if not r["success"]]
    assert failed
    for r in failed:
        assert r["reason"].replace("|", "\\|") in summary
    if any("touched bin wall" in r["reason"] for r in failed):
        assert "touched bin wall at t = # s |" in summary
    assert "## Failure reasons per system" in summary


def test_failure_kinds_drop_the_details_in_parentheses():
    from lifelong_manip.experiments.report import _reason_kinds

    reason = (
        "planning after active perception: no placement can be reached (6 x the tool "
        "would not point down; 4 x no clear descent); put down: no grasp (66 x pre-grasp "
        "in collision (left arm); 10 x out of reach)"
    )
    assert _reason_kinds(reason) == [
        "planning after active perception: no placement can be reached",
        "put down: no grasp",
    ]
    assert _reason_kinds("released 3.8 cm above its support") == ["released # cm above its support"]
    assert _reason_kinds("") == []


def test_put_downs_are_counted_per_system(run, tmp_path):
    paths, results, records, _ = run
    assert "put back on the table" not in paths["summary"].read_text()
    records = copy.deepcopy(records)
    downs = [r for r in records if r["system"] == "proposed"][:2]
    for r in downs:
        r["actions"] = ["pick", "active_perception", "put_down", *r["actions"][1:]]
    summary = write_report(tmp_path, results, records, {})["summary"].read_text()
    assert "proposed 2, no_reuse 0, baseline 0." in summary


def test_html_is_self_contained(run):
    paths, _, _, counts = run
    page = paths["report"].read_text()
    assert page.startswith("<!DOCTYPE html>")
    images = re.findall(r'<img [^>]*src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(images) == 5
    assert "<table>" in page and "<td>proposed, paper (real robot)</td>" in page
    for s, c in counts.items():
        n = c["tasks"]
        row = re.search(rf"<tr><td>{s}</td>(.*?)</tr>", page).group(1)
        for key in ("success", "handoff", "active_perception"):
            assert f"<td>{c[key]}/{n}" in row
    assert "Where simulation differs from the paper" in page


def test_missing_system_is_omitted(tmp_path):
    rng = np.random.default_rng(1)
    records, counts = make_records(rng, systems=("proposed", "no_reuse"))
    results = make_results(records, counts)
    paths = write_report(tmp_path, results, records)
    summary = paths["summary"].read_text()
    assert "baseline" not in table_one(summary)
    assert "model_cracker_box" not in paths  # no models given
    table_one_row(summary, "proposed")
    table_one_row(summary, "no_reuse")


def test_only_baseline_ran(tmp_path):
    rng = np.random.default_rng(2)
    records, counts = make_records(rng, systems=("baseline",))
    results = {"baseline": counts["baseline"], "wall_s": 10.0}
    paths = write_report(tmp_path, results, records)
    summary = paths["summary"].read_text()
    table_one_row(summary, "baseline")
    assert "proposed system did not run" in differs_section(summary)
    assert paths["recognition"].read_bytes().startswith(PNG)


def perfect_run(n=55):
    records = [
        {
            "system": "proposed",
            "task": t,
            "object": OBJECTS[t % 3],
            "success": True,
            "reason": "",
            "actions": ["pick", "place"],
            "handoff": False,
            "active_perception": False,
            "recognition": "tn" if t < 3 else "tp",
            "recognized_id": None,
            "registered": True,
            "uncertainty_ratio": 0.5,
            "volume_first_m3": 1e-3,
            "volume_used_m3": 5e-4,
            "times": {"perception": 0.1},
            "worker": 0,
        }
        for t in range(n)
    ]
    results = {
        "proposed": {
            "tasks": n,
            "success": n,
            "handoff": 0,
            "active_perception": 0,
            "uncertainty_ratio_mean": 0.5,
            "uncertainty_ratio_min": 0.5,
            "recognition": {"tp": n - 3, "fn": 0, "fp": 0, "tn": 3},
            "rejected": {"total": 0, "false_recognitions": 0},
            "fp_executed": 0,
            "chamfer_mm": {"cracker_box": {"one_sided": 2.0, "symmetric": 2.5}},
        },
        "wall_s": 1.0,
    }
    return results, records


def test_differs_section_says_met_when_met(tmp_path):
    results, records = perfect_run()
    goals = check_goals(results, records)
    assert goals and all(g.met for g in goals)
    summary = write_report(tmp_path, results, records)["summary"].read_text()
    section = differs_section(summary)
    assert f"{len(goals)} of {len(goals)} goals met." in section
    assert "not met" not in section
    assert "- success: met" in section


def test_differs_section_names_unmet_goals_and_reasons(tmp_path):
    results, records = perfect_run()
    results = copy.deepcopy(results)
    for r in records[10:14]:
        r["success"] = False
        r["reason"] = "no grasp or suction point can be reached"
    records[20]["success"] = False
    records[20]["reason"] = "the object is still held"
    results["proposed"]["success"] = 55 - 5
    results["proposed"]["uncertainty_ratio_mean"] = 0.8
    results["proposed"]["chamfer_mm"]["soup_can"] = {"one_sided": 7.5, "symmetric": 8.0}
    section = differs_section(write_report(tmp_path, results, records)["summary"].read_text())
    assert "not met: success, uncertainty ratio, Chamfer soup_can" in section
    success = next(line for line in section.splitlines() if line.startswith("- success:"))
    assert "not met" in success
    assert "most common failure reasons: no grasp or suction point can be reached (4)" in success
    assert next(line for line in section.splitlines() if "- handoffs:" in line).startswith(
        "- handoffs: met"
    )
    assert "- Chamfer cracker_box: met" in section


def test_goals_scale_with_the_number_of_tasks():
    results, records = perfect_run(n=11)
    # 54/55 of 11 tasks is 10.8: 10 successes miss the goal, 11 meet it.
    results["proposed"]["success"] = 10
    assert check_goals(results, records)[0].met is False
    results["proposed"]["success"] = 11
    assert check_goals(results, records)[0].met is True
    # 20/55 of 11 tasks is 4: 4 handoffs meet the goal, 5 miss it.
    results["proposed"]["handoff"] = 4
    assert check_goals(results, records)[1].met is True
    results["proposed"]["handoff"] = 5
    assert check_goals(results, records)[1].met is False


def test_null_ratio_and_empty_chamfer_are_no_data(tmp_path):
    results, records = perfect_run(n=5)
    results["proposed"]["uncertainty_ratio_mean"] = None
    results["proposed"]["uncertainty_ratio_min"] = None
    results["proposed"]["chamfer_mm"] = {}
    for r in records:
        r["uncertainty_ratio"] = None
    status = {g.name: g.status for g in check_goals(results, records)}
    assert status["uncertainty ratio"] == "no data"
    assert status["Chamfer"] == "no data"
    paths = write_report(tmp_path, results, records)
    assert paths["uncertainty_ratio"].read_bytes().startswith(PNG)
    assert "No model was compared with its true mesh." in paths["summary"].read_text()


def test_empty_records_raise(tmp_path):
    with pytest.raises(ValueError, match="records is empty"):
        write_report(tmp_path, {"proposed": dict(PAPER_TABLE_I["proposed"])}, [])
    with pytest.raises(ValueError, match="lacks the keys"):
        write_report(tmp_path, {}, [{"system": "proposed"}])


def test_models_edge_cases_and_no_global_matplotlib_state(tmp_path):
    import matplotlib

    backend = matplotlib.get_backend()
    rc = dict(matplotlib.rcParams)
    results, records = perfect_run(n=4)
    gt = np.random.default_rng(3).uniform(-0.02, 0.02, (50, 3))
    models = {
        "a/b": {"rec": np.zeros((0, 3)), "gt": gt, "one_sided": 1.0, "symmetric": 1.5},
        "a b": {"rec": gt, "gt": gt},  # same file name after sanitising; no figures
    }
    paths = write_report(tmp_path, results, records, models)
    assert {"model_a_b", "model_a_b_2"} <= set(paths)
    assert all(paths[k].read_bytes().startswith(PNG) for k in ("model_a_b", "model_a_b_2"))
    assert "| a/b | 1.0 | 1.5 | met |" in paths["summary"].read_text()
    assert matplotlib.get_backend() == backend
    assert dict(matplotlib.rcParams) == rc


def test_objects_settled_against_a_wall_are_listed_not_failed(tmp_path):
    rng = np.random.default_rng(3)
    records, counts = make_records(rng)
    ok = next(r for r in records if r["system"] == "proposed" and r["success"])
    ok["judge"] = {
        "contacts": [{"time": 9.5, "a": "bin wall", "b": "object", "depth": 1e-4, "settling": True}]
    }
    paths = write_report(tmp_path, make_results(records, counts), records, make_models(rng))
    summary = paths["summary"].read_text()
    line = next(x for x in summary.splitlines() if "came to rest touching a bin wall" in x)
    assert f"proposed: {ok['task']}" in line and "baseline: none" in line
