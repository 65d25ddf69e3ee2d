"""Human outputs of a lifelong run: ``summary.md``, PNG plots and ``report.html``.

The runner writes ``results.json`` (per system counts) and ``tasks.jsonl`` (one
record per task and system); :func:`write_report` turns them into Table I next
to the paper's real-robot figures, the recognition counts, the shape
uncertainty and Chamfer figures, the failed tasks with their reasons, and a
section "Where simulation differs from the paper" built from the data by
:func:`check_goals`. The only numbers written into this module are the paper's
published figures (:data:`PAPER_TABLE_I` and the goals derived from them).

The summary is built once as a list of blocks (headings, paragraphs, tables,
lists, images) and rendered both to markdown and to HTML, so the page needs no
markdown library. Plots use matplotlib's object API on an Agg canvas
(``matplotlib.figure.Figure`` + ``FigureCanvasAgg``): pyplot, its global figure
list and the caller's backend are never touched.
"""

from __future__ import annotations

import base64
import html
import io
import logging
import re
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..fileio import atomic_write_bytes, atomic_write_text

__all__ = [
    "CHAMFER_GOAL_MM",
    "PAPER_TABLE_I",
    "PAPER_UNCERTAINTY_RATIO_MEAN",
    "SYSTEMS",
    "Goal",
    "check_goals",
    "write_report",
]

logger = logging.getLogger(__name__)

SYSTEMS: tuple[str, ...] = ("proposed", "no_reuse", "baseline")
"""The runner's systems, in the order of the report's rows."""

PAPER_TABLE_I: dict[str, dict[str, int]] = {
    "proposed": {"tasks": 55, "success": 54, "handoff": 20, "active_perception": 8},
    "baseline": {"tasks": 55, "success": 47, "handoff": 37, "active_perception": 35},
}
"""Table I of the paper (real robot, 55 tasks)."""

PAPER_UNCERTAINTY_RATIO_MEAN = 0.68
"""The paper's mean ratio of the shape uncertainty after manipulation to the first view's."""

CHAMFER_GOAL_MM = 5.0
"""The paper's bound on the one-sided Chamfer distance D of a reconstructed model (mm)."""

_COUNTS = ("success", "handoff", "active_perception")
_COUNT_LABELS = {
    "success": "success",
    "handoff": "handoff",
    "active_perception": "active perception",
}
_COUNT_PLURALS = {
    "success": "successes",
    "handoff": "handoffs",
    "active_perception": "active perceptions",
}
_OUTCOMES = ("tp", "fn", "fp", "tn")
_OUTCOME_COLORS = {"tp": "tab:green", "fn": "tab:orange", "fp": "tab:red", "tn": "tab:gray"}
_SYSTEM_COLORS = {"proposed": "tab:blue", "no_reuse": "tab:orange", "baseline": "tab:green"}
_STAGES = ("perception", "registration", "planning", "execution", "tracking")
_PAPER_LABEL = "paper (real robot)"
_MAX_SCATTER = 3000
# Fixed margins instead of tight_layout, which costs a third of the plotting time.
_MARGINS = {"left": 0.09, "right": 0.97, "bottom": 0.13, "top": 0.9, "wspace": 0.22, "hspace": 0.4}


# --------------------------------------------------------------------------- blocks


@dataclass(frozen=True)
class _Table:
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class _Block:
    kind: str  # "h1", "h2", "h3", "p", "table", "ul", "img" (text = caption, items = (file,))
    text: str = ""
    table: _Table | None = None
    items: tuple[str, ...] = ()


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _to_markdown(blocks: Sequence[_Block]) -> str:
    out: list[str] = []
    for b in blocks:
        if b.kind == "h1":
            out += [f"# {b.text}", ""]
        elif b.kind == "h2":
            out += [f"## {b.text}", ""]
        elif b.kind == "h3":
            out += [f"### {b.text}", ""]
        elif b.kind == "p":
            out += [b.text, ""]
        elif b.kind == "ul":
            out += [f"- {item}" for item in b.items] + [""]
        elif b.kind == "img":
            out += [f"![{b.text}]({b.items[0]})", ""]
        elif b.kind == "table" and b.table is not None:
            t = b.table
            out.append("| " + " | ".join(_md_cell(h) for h in t.header) + " |")
            out.append("|" + "|".join("---" for _ in t.header) + "|")
            out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in t.rows]
            out.append("")
    return "\n".join(out).rstrip() + "\n"


_HTML_STYLE = """
body { font-family: sans-serif; max-width: 70em; margin: 2em auto; padding: 0 1em; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; }
th { background: #eee; }
figure { margin: 1em 0; }
img { max-width: 100%; }
"""


def _to_html(blocks: Sequence[_Block], images: Mapping[str, bytes], title: str) -> str:
    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{_HTML_STYLE}</style>",
        "</head>",
        "<body>",
    ]
    for b in blocks:
        if b.kind in ("h1", "h2", "h3"):
            out.append(f"<{b.kind}>{html.escape(b.text)}</{b.kind}>")
        elif b.kind == "p":
            out.append(f"<p>{html.escape(b.text)}</p>")
        elif b.kind == "ul":
            out.append("<ul>")
            out += [f"<li>{html.escape(item)}</li>" for item in b.items]
            out.append("</ul>")
        elif b.kind == "img":
            data = base64.b64encode(images[b.items[0]]).decode("ascii")
            out.append(
                f'<figure><img alt="{html.escape(b.text)}" src="data:image/png;base64,{data}">'
                f"<figcaption>{html.escape(b.text)}</figcaption></figure>"
            )
        elif b.kind == "table" and b.table is not None:
            t = b.table
            out.append("<table>")
            out.append(
                "<thead><tr>"
                + "".join(f"<th>{html.escape(h)}</th>" for h in t.header)
                + "</tr></thead>"
            )
            out.append("<tbody>")
            for row in t.rows:
                out.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>")
            out.append("</tbody>")
            out.append("</table>")
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


# --------------------------------------------------------------------------- data


def _validate(results: object, records: object) -> None:
    if not isinstance(results, Mapping):
        raise ValueError(f"results must be a mapping (results.json), got {type(results).__name__}")
    if not isinstance(records, Sequence) or isinstance(records, str | bytes):
        raise ValueError(f"records must be a list of dicts (tasks.jsonl), got {type(records)}")
    if len(records) == 0:
        raise ValueError(
            "records is empty: tasks.jsonl holds no task, so there is nothing to report"
        )
    for i, r in enumerate(records):
        if not isinstance(r, Mapping):
            raise ValueError(f"record {i} is not a dict: {r!r}")
        missing = [k for k in ("system", "task", "success") if k not in r]
        if missing:
            raise ValueError(f"record {i} lacks the keys {missing}: {dict(r)!r}")


def _is_system_entry(value: object) -> bool:
    return isinstance(value, Mapping) and "tasks" in value and "success" in value


def _systems(results: Mapping, records: Sequence[Mapping]) -> list[str]:
    seen = [k for k, v in results.items() if _is_system_entry(v)]
    seen += [str(r["system"]) for r in records]
    present = [s for s in SYSTEMS if s in seen]
    extras = [s for s in dict.fromkeys(seen) if s not in SYSTEMS]
    return present + extras


def _by_system(records: Sequence[Mapping]) -> dict[str, list[Mapping]]:
    out: dict[str, list[Mapping]] = {}
    for r in records:
        out.setdefault(str(r["system"]), []).append(r)
    for recs in out.values():
        recs.sort(key=lambda r: int(r["task"]))
    return out


def _record_counts(recs: Sequence[Mapping]) -> dict[str, int]:
    return {
        "tasks": len(recs),
        "success": sum(bool(r.get("success")) for r in recs),
        "handoff": sum(bool(r.get("handoff")) for r in recs),
        "active_perception": sum(bool(r.get("active_perception")) for r in recs),
    }


def _counts(results: Mapping, recs: Sequence[Mapping], system: str) -> dict[str, int]:
    entry = results.get(system)
    if _is_system_entry(entry):
        return {k: int(entry.get(k) or 0) for k in ("tasks", *_COUNTS)}
    return _record_counts(recs)


def _frac(k: int, n: int) -> str:
    return f"{k}/{n} ({100.0 * k / n:.0f} %)" if n else f"{k}/{n}"


def _fmt(x: float | None, digits: int = 2) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def _ratios(recs: Sequence[Mapping]) -> list[tuple[int, float]]:
    return [
        (int(r["task"]), float(r["uncertainty_ratio"]))
        for r in recs
        if r.get("uncertainty_ratio") is not None
    ]


def _ratio_stats(results: Mapping, recs: Sequence[Mapping]) -> tuple[float | None, float | None]:
    entry = results.get("proposed") or {}
    mean, low = entry.get("uncertainty_ratio_mean"), entry.get("uncertainty_ratio_min")
    values = [v for _, v in _ratios(recs)]
    if mean is None and values:
        mean = float(np.mean(values))
    if low is None and values:
        low = float(np.min(values))
    return (None if mean is None else float(mean)), (None if low is None else float(low))


def _recognition(results: Mapping, recs: Sequence[Mapping]) -> dict[str, int] | None:
    entry = (results.get("proposed") or {}).get("recognition")
    if isinstance(entry, Mapping):
        return {k: int(entry.get(k) or 0) for k in _OUTCOMES}
    outcomes = [r.get("recognition") for r in recs if r.get("recognition") is not None]
    if not outcomes:
        return None
    c = Counter(outcomes)
    return {k: c.get(k, 0) for k in _OUTCOMES}


def _chamfer(results: Mapping, models: Mapping[str, Mapping] | None) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for name, v in ((results.get("proposed") or {}).get("chamfer_mm") or {}).items():
        out[str(name)] = {"one_sided": float(v["one_sided"]), "symmetric": float(v["symmetric"])}
    for name, m in (models or {}).items():
        if str(name) not in out and "one_sided" in m and "symmetric" in m:
            out[str(name)] = {
                "one_sided": float(m["one_sided"]),
                "symmetric": float(m["symmetric"]),
            }
    return out


_PARENS = re.compile(r"\s*\([^()]*\)")
_NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w])")


def _reason_kinds(reason: str) -> list[str]:
    """The kinds of failure in a reason, for counting.

    A reason is parts joined by ``"; "``; a part's details in parentheses (the
    rejected candidates, which may hold ``"; "`` themselves) are dropped and its
    numbers replaced by ``#``.
    """
    parts, depth, start, text = [], 0, 0, str(reason or "")
    for i, ch in enumerate(text):
        depth += (ch == "(") - (ch == ")")
        if ch == ";" and depth <= 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    kinds = []
    for part in parts:
        while _PARENS.search(part):
            part = _PARENS.sub("", part)
        kind = " ".join(_NUMBER.sub("#", part).split())
        if kind and kind not in kinds:
            kinds.append(kind)
    return kinds


def _top(counter: Counter, k: int = 3) -> str:
    return ", ".join(f"{name} ({n})" for name, n in counter.most_common(k))


def _explain(subset: Sequence[Mapping], what: str) -> str:
    """Most common failure reasons and objects among ``subset`` (the records behind a goal)."""
    if not subset:
        return f"no task {what}"
    failed = [r for r in subset if not r.get("success")]
    reasons = Counter(k for r in failed for k in _reason_kinds(r.get("reason", "")))
    objects = Counter(str(r.get("object")) for r in subset)
    text = f"{len(subset)} tasks {what}"
    if reasons:
        text += f"; most common failure reasons: {_top(reasons)}"
    elif failed:
        text += f"; {len(failed)} of them failed without a reason"
    else:
        text += "; none of them failed"
    return text + f"; objects: {_top(objects)}"


# --------------------------------------------------------------------------- goals


@dataclass(frozen=True)
class Goal:
    """One of the paper's figures, checked on the data.

    Attributes
    ----------
    name : str
        Short name, e.g. ``"success"``, ``"handoffs"``, ``"Chamfer cracker_box"``.
    target : str
        The goal in words, e.g. ``">= 54/55 of the tasks (47.1 of 48)"``.
    value : str
        What the run achieved, e.g. ``"45/48 (94 %)"``.
    met : bool or None
        Whether the goal is met; ``None`` when the run has no data for it.
    why : str
        For an unmet goal: the most common failure reasons and objects of the
        records behind it; ``""`` otherwise.
    """

    name: str
    target: str
    value: str
    met: bool | None
    why: str = ""

    @property
    def status(self) -> str:
        """``"met"``, ``"not met"`` or ``"no data"``."""
        return {True: "met", False: "not met", None: "no data"}[self.met]

    def line(self) -> str:
        """One line for people."""
        text = f"{self.name}: {self.status} (goal {self.target}; this run {self.value})"
        return f"{text}. {self.why}" if self.why else text


def _rate_goal(
    name: str, key: str, counts: Mapping[str, int], recs: Sequence[Mapping], at_least: bool
) -> Goal:
    paper = PAPER_TABLE_I["proposed"]
    k, n = counts[key], counts["tasks"]
    scaled = paper[key] * n / paper["tasks"]
    sign = ">=" if at_least else "<="
    target = f"{sign} {paper[key]}/{paper['tasks']} of the tasks, i.e. {sign} {scaled:.1f} of {n}"
    if n == 0:
        return Goal(name, target, "no tasks", None)
    met = k * paper["tasks"] >= paper[key] * n if at_least else k * paper["tasks"] <= paper[key] * n
    why = ""
    if not met:
        subset = (
            [r for r in recs if not r.get("success")]
            if at_least
            else [r for r in recs if r.get(key)]
        )
        why = _explain(subset, "failed" if at_least else f"with {_COUNT_LABELS[key]}")
    return Goal(name, target, _frac(k, n), met, why)


def check_goals(
    results: Mapping, records: Sequence[Mapping], models: Mapping[str, Mapping] | None = None
) -> list[Goal]:
    """Check the proposed system against the paper's figures.

    Goals: success >= 54/55, handoffs <= 20/55 and active perceptions <= 8/55
    of the tasks (scaled to the run's number of tasks), mean uncertainty ratio
    <= 0.68, no false recognition executed, one-sided Chamfer D <= 5 mm per
    object, and, where the baseline ran, the paper's comparison (success rate
    no lower, handoff and active perception rates no higher than the
    baseline's).

    Parameters
    ----------
    results : mapping
        The content of ``results.json`` (see :func:`write_report`).
    records : sequence of mapping
        The lines of ``tasks.jsonl``.
    models : mapping, optional
        Reconstructed models per object (for their Chamfer figures).

    Returns
    -------
    list of Goal
        Empty when the proposed system did not run.
    """
    by_system = _by_system(records)
    recs = by_system.get("proposed", [])
    if not _is_system_entry(results.get("proposed")) and not recs:
        return []
    counts = _counts(results, recs, "proposed")
    goals = [
        _rate_goal("success", "success", counts, recs, at_least=True),
        _rate_goal("handoffs", "handoff", counts, recs, at_least=False),
        _rate_goal("active perception", "active_perception", counts, recs, at_least=False),
    ]

    mean, _ = _ratio_stats(results, recs)
    target = f"mean <= {PAPER_UNCERTAINTY_RATIO_MEAN:.2f}"
    if mean is None:
        goals.append(Goal("uncertainty ratio", target, "not measured", None))
    else:
        met = mean <= PAPER_UNCERTAINTY_RATIO_MEAN
        above = [
            r
            for r in recs
            if r.get("uncertainty_ratio") is not None
            and float(r["uncertainty_ratio"]) > PAPER_UNCERTAINTY_RATIO_MEAN
        ]
        why = "" if met else _explain(above, f"with a ratio above {PAPER_UNCERTAINTY_RATIO_MEAN}")
        goals.append(Goal("uncertainty ratio", target, f"mean {mean:.2f}", met, why))

    fp_exec = (results.get("proposed") or {}).get("fp_executed")
    if fp_exec is None:
        goals.append(Goal("false recognitions executed", "0", "not recorded", None))
    else:
        met = int(fp_exec) == 0
        fps = [r for r in recs if r.get("recognition") == "fp"]
        why = "" if met else _explain(fps, "with a false recognition")
        goals.append(Goal("false recognitions executed", "0", str(int(fp_exec)), met, why))

    chamfer = _chamfer(results, models)
    if not chamfer:
        goals.append(
            Goal("Chamfer", f"one-sided D <= {CHAMFER_GOAL_MM:g} mm", "not measured", None)
        )
    for name, v in chamfer.items():
        met = v["one_sided"] <= CHAMFER_GOAL_MM
        why = "" if met else _explain([r for r in recs if r.get("object") == name], f"with {name}")
        goals.append(
            Goal(
                f"Chamfer {name}",
                f"one-sided D <= {CHAMFER_GOAL_MM:g} mm",
                f"D = {v['one_sided']:.1f} mm (symmetric {v['symmetric']:.1f} mm)",
                met,
                why,
            )
        )

    base_recs = by_system.get("baseline", [])
    if _is_system_entry(results.get("baseline")) or base_recs:
        base = _counts(results, base_recs, "baseline")
        for key, higher in (("success", True), ("handoff", False), ("active_perception", False)):
            p, b = counts[key], base[key]
            pn, bn = counts["tasks"], base["tasks"]
            word = "no lower" if higher else "no higher"
            target = f"rate {word} than the baseline's ({_frac(b, bn)}), as in the paper"
            if pn == 0 or bn == 0:
                goals.append(Goal(f"{_COUNT_LABELS[key]} vs baseline", target, "no tasks", None))
                continue
            met = p * bn >= b * pn if higher else p * bn <= b * pn
            why = ""
            if not met:
                subset = (
                    [r for r in recs if not r.get("success")]
                    if higher
                    else [r for r in recs if r.get(key)]
                )
                why = _explain(subset, "failed" if higher else f"with {_COUNT_LABELS[key]}")
            goals.append(Goal(f"{_COUNT_LABELS[key]} vs baseline", target, _frac(p, pn), met, why))
    return goals


# --------------------------------------------------------------------------- plots


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def _no_data(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def _plot_uncertainty(recs: Sequence[Mapping]) -> bytes:
    fig = _figure(7, 3.5)
    ax = fig.add_subplot(1, 1, 1)
    pts = _ratios(recs)
    if pts:
        x, y = np.array(pts, dtype=float).T
        ax.plot(x, y, "o-", color=_SYSTEM_COLORS["proposed"], label="proposed, per task")
        ax.axhline(y.mean(), color="tab:blue", ls=":", label=f"mean {y.mean():.2f}")
        ax.axhline(PAPER_UNCERTAINTY_RATIO_MEAN, color="k", ls="--", label="paper mean 0.68")
        ax.set_xlabel("task index")
        ax.set_ylabel("uncertainty ratio")
        ax.set_ylim(bottom=0.0)
        ax.legend(loc="best", fontsize="small")
    else:
        _no_data(ax, "no uncertainty ratio recorded")
    ax.set_title("Shape uncertainty after manipulation / first view (proposed)")
    fig.subplots_adjust(**_MARGINS)
    return _png(fig)


def _paper_line(ax, system: str, key: str, x_max: int, color: str) -> None:
    paper = PAPER_TABLE_I.get(system)
    if paper is None or x_max <= 0:
        return
    rate = paper[key] / paper["tasks"]
    xs = np.array([0.0, float(x_max)])
    ax.plot(xs, rate * xs, ls=":", color=color, lw=1, label=f"{system}, paper rate")


def _cumulative(ax, by_system: Mapping[str, Sequence[Mapping]], systems, key: str) -> bool:
    drawn = False
    for s in systems:
        recs = by_system.get(s, [])
        if not recs:
            continue
        color = _SYSTEM_COLORS.get(s)
        x = np.array([int(r["task"]) for r in recs])
        y = np.cumsum([bool(r.get(key)) for r in recs])
        ax.step(x, y, where="post", color=color, label=s)
        _paper_line(ax, s, key, len(recs), color or "k")
        drawn = True
    if drawn:
        ax.set_xlabel("task index")
        ax.set_ylabel(f"cumulative {_COUNT_PLURALS[key]}")
        ax.legend(loc="upper left", fontsize="small")
    else:
        _no_data(ax, "no tasks")
    return drawn


def _plot_success(by_system, systems) -> bytes:
    fig = _figure(7, 4)
    ax = fig.add_subplot(1, 1, 1)
    _cumulative(ax, by_system, systems, "success")
    ax.set_title("Cumulative successes")
    fig.subplots_adjust(**_MARGINS)
    return _png(fig)


def _plot_actions(by_system, systems) -> bytes:
    fig = _figure(11, 4)
    for i, key in enumerate(("handoff", "active_perception")):
        ax = fig.add_subplot(1, 2, i + 1)
        _cumulative(ax, by_system, systems, key)
        ax.set_title(f"Cumulative {_COUNT_PLURALS[key]}")
    fig.subplots_adjust(**_MARGINS)
    return _png(fig)


def _plot_recognition(recs: Sequence[Mapping]) -> bytes:
    fig = _figure(8, 5)
    top = fig.add_subplot(2, 1, 1)
    bottom = fig.add_subplot(2, 1, 2, sharex=top)
    pts = [(int(r["task"]), r["recognition"]) for r in recs if r.get("recognition") in _OUTCOMES]
    if pts:
        x = np.array([t for t, _ in pts])
        for row, outcome in enumerate(_OUTCOMES):
            sel = np.array([o == outcome for _, o in pts])
            color = _OUTCOME_COLORS[outcome]
            if sel.any():
                top.scatter(x[sel], np.full(sel.sum(), row), color=color, s=30, label=outcome)
            bottom.step(x, np.cumsum(sel), where="post", color=color, label=outcome)
        top.set_yticks(range(len(_OUTCOMES)), list(_OUTCOMES))
        top.set_ylim(-0.5, len(_OUTCOMES) - 0.5)
        top.invert_yaxis()
        bottom.set_xlabel("task index")
        bottom.set_ylabel("cumulative count")
        bottom.legend(loc="upper left", fontsize="small")
    else:
        _no_data(top, "no recognition outcome recorded")
        bottom.set_axis_off()
    top.set_title("Recognition outcome per task (proposed)")
    fig.subplots_adjust(**_MARGINS)
    return _png(fig)


def _subsample(points: np.ndarray) -> np.ndarray:
    if len(points) <= _MAX_SCATTER:
        return points
    return points[np.linspace(0, len(points) - 1, _MAX_SCATTER).astype(int)]


def _plot_model(name: str, model: Mapping, chamfer: Mapping[str, float] | None) -> bytes:
    clouds = {}
    for key in ("rec", "gt"):
        pts = np.asarray(model.get(key, np.zeros((0, 3))), dtype=float).reshape(-1, 3)
        clouds[key] = 1000.0 * _subsample(pts)  # mm
    both = np.concatenate([clouds["rec"], clouds["gt"]])
    fig = _figure(10, 5)
    for i, (key, label) in enumerate((("rec", "reconstructed model"), ("gt", "true mesh"))):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        pts = clouds[key]
        if len(pts):
            ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=1, c=pts[:, 2], cmap="viridis")
        if len(both):
            centre = 0.5 * (both.min(axis=0) + both.max(axis=0))
            half = max(0.5 * float(np.ptp(both, axis=0).max()), 1.0)
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] - half, centre[1] + half)
            ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        ax.set_title(f"{label} ({len(model.get(key, ()))} points)", fontsize="small")
    if chamfer:
        title = (
            f"{name}: one-sided D = {chamfer['one_sided']:.1f} mm, "
            f"symmetric = {chamfer['symmetric']:.1f} mm"
        )
    else:
        title = name
    fig.suptitle(title)
    return _png(fig)


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).strip("._") or "object"


# --------------------------------------------------------------------------- summary


def _table_one(results, by_system, systems) -> tuple[list[_Block], list[str]]:
    header = ("system", "tasks", "success", "tasks with handoff", "tasks with active perception")
    rows, paper_rows, notes = [], [], []
    for s in systems:
        recs = by_system.get(s, [])
        c = _counts(results, recs, s)
        rows.append((s, str(c["tasks"]), *(_frac(c[k], c["tasks"]) for k in _COUNTS)))
        if recs and _is_system_entry(results.get(s)) and _record_counts(recs) != c:
            notes.append(
                f"{s}: results.json says {c}, the task records count {_record_counts(recs)}"
            )
        if s in PAPER_TABLE_I:
            p = PAPER_TABLE_I[s]
            paper_rows.append(
                (
                    f"{s}, {_PAPER_LABEL}",
                    str(p["tasks"]),
                    *(_frac(p[k], p["tasks"]) for k in _COUNTS),
                )
            )
    blocks = [
        _Block("h2", "Table I: task outcomes"),
        _Block("table", table=_Table(header, tuple(rows + paper_rows))),
    ]
    downs = {
        s: sum("put_down" in (r.get("actions") or []) for r in by_system.get(s, []))
        for s in systems
    }
    if any(downs.values()):
        blocks.append(
            _Block(
                "p",
                "Tasks in which the object was put back on the table after active "
                "perception, to be picked again (ours; not in the paper): "
                + ", ".join(f"{s} {n}" for s, n in downs.items())
                + ".",
            )
        )
    if notes:
        blocks.append(_Block("p", "Records and results disagree: " + "; ".join(notes) + "."))
        for n in notes:
            logger.warning("report: %s", n)
    return blocks, [r[0] for r in rows]


def _proposed_blocks(results, recs, models) -> list[_Block]:
    entry = results.get("proposed") or {}
    blocks = [_Block("h2", "Recognition (proposed, Table II-like)")]
    rec = _recognition(results, recs)
    if rec is None:
        blocks.append(_Block("p", "No recognition outcome recorded."))
    else:
        tp, fn, fp, tn = (rec[k] for k in _OUTCOMES)
        precision = tp / (tp + fp) if tp + fp else None
        recall = tp / (tp + fn) if tp + fn else None
        blocks.append(
            _Block(
                "table",
                table=_Table(
                    ("tp", "fn", "fp", "tn", "precision", "recall"),
                    ((str(tp), str(fn), str(fp), str(tn), _fmt(precision), _fmt(recall)),),
                ),
            )
        )
    rejected = entry.get("rejected") or {}
    header = ["rejected registrations", "after false recognitions", "false recognitions executed"]
    row = [
        str(rejected.get("total", "n/a")),
        str(rejected.get("false_recognitions", "n/a")),
        str(entry.get("fp_executed", "n/a")),
    ]
    if "cross_worker_recognitions" in entry:
        header.append("cross-worker recognitions")
        row.append(str(entry["cross_worker_recognitions"]))
    blocks.append(_Block("table", table=_Table(tuple(header), (tuple(row),))))

    mean, low = _ratio_stats(results, recs)
    n_ratio = len(_ratios(recs))
    blocks.append(_Block("h2", "Shape uncertainty (proposed)"))
    blocks.append(
        _Block(
            "p",
            "Uncertainty ratio (volume of the shape uncertainty U used for the placement over "
            f"the first view's): mean {_fmt(mean)}, "
            f"min {_fmt(low)}, over {n_ratio} task records with a ratio "
            f"(paper: mean {PAPER_UNCERTAINTY_RATIO_MEAN:.2f}).",
        )
    )

    chamfer = _chamfer(results, models)
    blocks.append(_Block("h2", "Reconstructed models: Chamfer distance (proposed)"))
    if chamfer:
        rows = tuple(
            (
                name,
                f"{v['one_sided']:.1f}",
                f"{v['symmetric']:.1f}",
                "met" if v["one_sided"] <= CHAMFER_GOAL_MM else "not met",
            )
            for name, v in sorted(chamfer.items())
        )
        header = ("object", "one-sided D (mm)", "symmetric (mm)", f"D <= {CHAMFER_GOAL_MM:g} mm")
        blocks.append(_Block("table", table=_Table(header, rows)))
    else:
        blocks.append(_Block("p", "No model was compared with its true mesh."))
    return blocks


def _failure_blocks(by_system, systems) -> list[_Block]:
    blocks = [_Block("h2", "Failed tasks")]
    counters: dict[str, Counter] = {}
    for s in systems:
        recs = by_system.get(s, [])
        failed = [r for r in recs if not r.get("success")]
        counters[s] = Counter(
            k for r in failed for k in (_reason_kinds(r.get("reason", "")) or ["(no reason given)"])
        )
        blocks.append(_Block("h3", f"{s}: {len(failed)} of {len(recs)} task records failed"))
        if failed:
            rows = tuple(
                (
                    str(r["task"]),
                    str(r.get("object", "")),
                    str(r.get("reason") or "(no reason given)"),
                    ", ".join(r.get("actions") or []),
                    str(r.get("worker", "")),
                )
                for r in failed
            )
            header = ("task", "object", "reason", "actions", "worker")
            blocks.append(_Block("table", table=_Table(header, rows)))
    total = Counter()
    for c in counters.values():
        total.update(c)
    blocks.append(_Block("h2", "Failure reasons per system"))
    if total:
        rows = tuple(
            (kind, *(str(counters[s].get(kind, 0)) for s in systems))
            for kind, _ in total.most_common()
        )
        blocks.append(_Block("table", table=_Table(("reason", *systems), rows)))
        blocks.append(
            _Block("p", "Numbers in the reasons are replaced by #; a task can have several.")
        )
    else:
        blocks.append(_Block("p", "No task failed."))
    settled = {
        s: [
            str(r["task"])
            for r in by_system.get(s, [])
            if r.get("success")
            and any(c.get("settling") for c in (r.get("judge") or {}).get("contacts", []))
        ]
        for s in systems
    }
    if any(settled.values()):
        blocks.append(
            _Block(
                "p",
                "Successful tasks whose released object came to rest touching a bin wall, "
                "with no tool on it (the judge reports it and does not fail the task; the "
                "same contact while a tool holds or touches the object fails it): "
                + "; ".join(f"{s}: {', '.join(t) or 'none'}" for s, t in settled.items())
                + ".",
            )
        )
    return blocks


def _timing_blocks(results, by_system, systems) -> list[_Block]:
    blocks = [_Block("h2", "Run")]
    items = []
    wall = results.get("wall_s")
    if wall is not None:
        secs = int(round(float(wall)))
        hms = f"{secs // 3600}:{secs % 3600 // 60:02d}:{secs % 60:02d}"
        items.append(f"wall time: {float(wall):.1f} s ({hms})")
    for key in ("cpu", "seed", "protocol", "workers"):
        if results.get(key) is not None:
            items.append(f"{key}: {results[key]}")
    blocks.append(_Block("ul", items=tuple(items) or ("no run information",)))
    stages = [
        st
        for st in _STAGES
        if any(st in (r.get("times") or {}) for rs in by_system.values() for r in rs)
    ]
    extra = sorted(
        {k for rs in by_system.values() for r in rs for k in (r.get("times") or {})} - set(stages)
    )
    stages += extra
    if stages:
        rows = []
        for s in systems:
            recs = by_system.get(s, [])
            if not recs:
                continue
            means = [
                float(np.mean([(r.get("times") or {}).get(st, 0.0) for r in recs])) for st in stages
            ]
            rows.append((s, *(f"{m:.2f}" for m in means), f"{sum(means):.2f}"))
        header = ("system", *(f"{st} (s)" for st in stages), "total (s)")
        blocks.append(_Block("p", "Mean time per task and stage:"))
        blocks.append(_Block("table", table=_Table(header, tuple(rows))))
    return blocks


def _differs_blocks(results, records, by_system, systems, models) -> list[_Block]:
    blocks = [_Block("h2", "Where simulation differs from the paper")]
    goals = check_goals(results, records, models)
    if goals:
        unmet = [g for g in goals if g.met is False]
        met = [g for g in goals if g.met is True]
        summary = f"{len(met)} of {len(goals)} goals met"
        if unmet:
            summary += "; not met: " + ", ".join(g.name for g in unmet)
        blocks.append(_Block("p", summary + "."))
        blocks.append(_Block("ul", items=tuple(g.line() for g in goals)))
    else:
        blocks.append(
            _Block("p", "The proposed system did not run, so the paper's goals cannot be checked.")
        )
    items = []
    for s in systems:
        if s not in PAPER_TABLE_I:
            continue
        c = _counts(results, by_system.get(s, []), s)
        p = PAPER_TABLE_I[s]
        if not c["tasks"]:
            continue
        for key in _COUNTS:
            sim = 100.0 * c[key] / c["tasks"]
            real = 100.0 * p[key] / p["tasks"]
            items.append(
                f"{s} {_COUNT_LABELS[key]}: {sim:.0f} % in simulation vs {real:.0f} % on the real "
                f"robot ({sim - real:+.0f} points)"
            )
    if items:
        blocks.append(_Block("p", "Rates against the paper's Table I:"))
        blocks.append(_Block("ul", items=tuple(items)))
    return blocks


# --------------------------------------------------------------------------- entry


def write_report(
    out_dir: Path,
    results: dict,
    records: list[dict],
    models: dict[str, dict] | None = None,
) -> dict[str, Path]:
    """Write ``summary.md``, the plots and ``report.html`` of a run into ``out_dir``.

    Parameters
    ----------
    out_dir : pathlib.Path
        Output folder (created if missing).
    results : dict
        The content of ``results.json``: per system (``"proposed"``,
        ``"no_reuse"``, ``"baseline"``, any may be missing) ``tasks``,
        ``success``, ``handoff``, ``active_perception``; for ``"proposed"``
        also ``uncertainty_ratio_mean``/``_min`` (may be null),
        ``recognition`` (tp, fn, fp, tn), ``rejected`` (total,
        false_recognitions), ``fp_executed``, ``chamfer_mm`` (object ->
        one_sided, symmetric) and optionally ``cross_worker_recognitions``;
        run keys ``wall_s``, ``cpu``, ``seed``, ``protocol``, ``workers``.
        Counts missing for a system are taken from its records.
    records : list of dict
        The lines of ``tasks.jsonl``, one per task and system, with at least
        ``system``, ``task`` and ``success``; also read: ``object``, ``reason``,
        ``actions``, ``handoff``, ``active_perception``, ``recognition``,
        ``uncertainty_ratio``, ``times``, ``worker``.
    models : dict, optional
        Per object ``{"rec": (n, 3) array, "gt": (m, 3) array, "one_sided":
        float mm, "symmetric": float mm}``: the reconstructed model's points
        and the true mesh's points (metres, the mesh's frame); one
        ``model_<object>.png`` each.

    Returns
    -------
    dict of str to pathlib.Path
        The files written, keyed by their stem: ``"summary"``, ``"report"``,
        ``"uncertainty_ratio"``, ``"cumulative_success"``, ``"actions"``,
        ``"recognition"`` and ``"model_<object>"`` (object name with every
        character outside ``[A-Za-z0-9_.-]`` replaced by ``_``).

    Raises
    ------
    ValueError
        If ``records`` is empty or a record lacks ``system``, ``task`` or
        ``success``, or ``results`` is not a mapping.
    """
    _validate(results, records)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    by_system = _by_system(records)
    systems = _systems(results, records)
    proposed = by_system.get("proposed", [])

    images: dict[str, bytes] = {
        "uncertainty_ratio.png": _plot_uncertainty(proposed),
        "cumulative_success.png": _plot_success(by_system, systems),
        "actions.png": _plot_actions(by_system, systems),
        "recognition.png": _plot_recognition(proposed),
    }
    captions = {
        "uncertainty_ratio.png": "Shape uncertainty ratio per task (proposed)",
        "cumulative_success.png": "Cumulative successes per system",
        "actions.png": "Cumulative handoffs and active perceptions per system",
        "recognition.png": "Recognition outcomes over the sequence (proposed)",
    }
    chamfer = _chamfer(results, models)
    for name, model in (models or {}).items():
        stem, i = f"model_{_safe_name(name)}", 1
        while f"{stem}.png" in images:
            i += 1
            stem = f"model_{_safe_name(name)}_{i}"
        file = f"{stem}.png"
        images[file] = _plot_model(str(name), model, chamfer.get(str(name)))
        captions[file] = f"Reconstructed model of {name} beside its true mesh"

    table_one, _ = _table_one(results, by_system, systems)
    blocks = [_Block("h1", "Lifelong manipulation: simulation report"), *table_one]
    if "proposed" in systems:
        blocks += _proposed_blocks(results, proposed, models)
    blocks += _failure_blocks(by_system, systems)
    blocks += _timing_blocks(results, by_system, systems)
    blocks += _differs_blocks(results, records, by_system, systems, models)
    blocks.append(_Block("h2", "Plots"))
    blocks += [_Block("img", captions[f], items=(f,)) for f in images]

    paths: dict[str, Path] = {}
    for file, data in images.items():
        path = out_dir / file
        atomic_write_bytes(path, data)
        paths[path.stem] = path
    paths["summary"] = out_dir / "summary.md"
    atomic_write_text(paths["summary"], _to_markdown(blocks))
    paths["report"] = out_dir / "report.html"
    atomic_write_text(paths["report"], _to_html(blocks, images, "Lifelong manipulation report"))
    logger.info("report: %d files written to %s", len(paths), out_dir)
    return paths
