"""Recognition of real scanned objects (YCB, ``../shared/ycb-dev``) rendered in the simulator.

Skipped where the folder is missing (a user's clone): the project does not need it.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pybullet")

YCB_DEV = Path(__file__).resolve().parents[2].parent / "shared" / "ycb-dev"
NEEDED = ("017_orange", "065-a_cups")

pytestmark = pytest.mark.skipif(
    not all((YCB_DEV / n).is_dir() for n in NEEDED),
    reason=f"the real YCB objects {NEEDED} are not in {YCB_DEV} (CI has them)",
)


@pytest.fixture(scope="module")
def recording():
    from lifelong_manip.experiments import render_recording
    from lifelong_manip.sim.objects import load_user_object
    from lifelong_manip.sim.tasks import generate_tasks

    assets = {a.name: a for a in (load_user_object(YCB_DEV / n) for n in NEEDED)}
    rng = np.random.default_rng(3)
    drawn = {t.object_name: t for t in generate_tasks({n: 1 for n in NEEDED}, rng, assets=assets)}
    orange = drawn["017_orange"]
    assert len(assets["017_orange"].resting_rotations) > 1
    tasks = [
        replace(orange, index=0, face=0),
        # the orange again, resting on another face and turned: another side in view
        replace(orange, index=1, face=1, yaw=orange.yaw + 2.0),
        replace(drawn["065-a_cups"], index=2),  # never remembered
    ]
    return render_recording(1, views=4, tasks=tasks, assets=assets, other_face_fraction=0.0)


def test_real_object_from_another_side_and_novel_real_object(recording):
    from lifelong_manip.recognition import ObjectFeatures, Recognizer

    rec = Recognizer()
    of = ObjectFeatures(k=64, seed=0)  # remember the orange from its first task's views
    of.add(rec.features_of(recording.view_crops[0], recording.view_scales[0]))
    rec.set_object("017_orange", of.centers())
    seen_again = rec.query_crop(recording.query_crops[1], float(recording.query_scales[1]))
    assert seen_again.object_id == "017_orange", seen_again
    # the cups are orange too (a colour histogram alone takes them for the orange),
    # but of another shape: novel
    novel = rec.query_crop(recording.query_crops[2], float(recording.query_scales[2]))
    assert novel.is_novel, novel
    assert novel.distance > seen_again.distance


def test_memory_of_another_descriptor_refused(recording, tmp_path):
    from lifelong_manip.memory import ObjectMemory, ObjectMemoryError
    from lifelong_manip.recognition import LabHistogramExtractor, Recognizer

    old = Recognizer(LabHistogramExtractor())
    ObjectMemory(tmp_path / "m", descriptor=old.descriptor, feature_dim=old.extractor.dim).close()
    new = Recognizer()
    with pytest.raises(ObjectMemoryError, match="written with descriptor 'lab_hist_v1"):
        ObjectMemory(tmp_path / "m", descriptor=new.descriptor, feature_dim=new.extractor.dim)
    # and features of another dimension are refused by the recognizer itself
    new.set_object("x", new.features_of(recording.view_crops[0], recording.view_scales[0]))
    with pytest.raises(ValueError, match=f"D={old.extractor.dim}, expected {new.extractor.dim}"):
        new.query_features(old.extractor.extract(recording.query_crops[:1]))
