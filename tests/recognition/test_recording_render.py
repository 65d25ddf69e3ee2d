"""The simulated recording: each crop shows its own task's object (pybullet texture mix-up)."""

import numpy as np
import pytest

pytest.importorskip("pybullet")

from lifelong_manip.experiments import render_recording  # noqa: E402
from lifelong_manip.recognition import LabHistogramExtractor  # noqa: E402
from lifelong_manip.sim.tasks import paper_protocol  # noqa: E402


def test_object_change_keeps_each_objects_texture():
    tasks = paper_protocol(0)
    names = [t.object_name for t in tasks]
    i = next(
        j for j in range(1, len(tasks)) if {names[j - 1], names[j]} == {"sugar_box", "cracker_box"}
    )
    pair = tasks[i - 1 : i + 1]
    seq = render_recording(0, views=1, size=64, tasks=pair)
    alone = render_recording(0, views=1, size=64, tasks=pair[1:])  # a fresh world: no mix-up
    first, second, ref = LabHistogramExtractor().extract(
        np.stack([seq.query_crops[0], seq.query_crops[1], alone.query_crops[0]])
    )
    # the second object (same pose, other noise) looks like itself rendered alone
    # (about 0.0003; when each shot had a new body it wore the first object's print
    # and was far from itself rendered alone)
    assert 1 - second @ ref < 0.03
    assert 1 - first @ ref > 0.1  # (about 0.2)
    assert seq.labels.tolist() == [seq.object_names.index(t.object_name) for t in pair]
    with pytest.raises(ValueError, match="no task"):
        render_recording(0, tasks=[])
