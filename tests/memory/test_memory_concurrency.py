"""Two processes writing one memory at once both succeed and lose nothing."""

import subprocess
import sys

from memory_helpers import make_arrays, make_volume

from lifelong_manip.memory import ObjectMemory

WRITER = """
import sys, time
from pathlib import Path
import numpy as np
from lifelong_manip.memory import ObjectMemory
from lifelong_manip.tsdf import TSDFVolume

root, scratch, tag, shared = sys.argv[1:5]
root, scratch = Path(root), Path(scratch)
memory = ObjectMemory(root, create=False)
model = TSDFVolume.load(scratch / "model.tsdf")
rng = np.random.default_rng(int(tag))
(scratch / f"ready-{tag}").touch()
deadline = time.monotonic() + 30
while len(list(scratch.glob("ready-*"))) < 2 and time.monotonic() < deadline:
    time.sleep(0.005)
for i in range(20):
    features = rng.random((20 + i, 8), dtype=np.float32)
    memory.add(model, features, features[:4], name=f"writer{tag}-{i}")
    if i % 2 == 0:
        memory.update(shared, model=model, features=features, centers=features[:3])
"""


def test_two_concurrent_writers(tmp_path):
    root = tmp_path / "mem"
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    make_volume(3).save(scratch / "model.tsdf")
    with ObjectMemory(root) as memory:
        shared = memory.add(make_volume(1), *make_arrays(1), name="shared")
    children = [
        subprocess.Popen(
            [sys.executable, "-c", WRITER, str(root), str(scratch), tag, shared],
            stderr=subprocess.PIPE,
            text=True,
        )
        for tag in ("1", "2")
    ]
    for child in children:
        _, err = child.communicate(timeout=120)
        assert child.returncode == 0, err
    with ObjectMemory(root, create=False) as memory:
        ids = memory.ids()
        assert len(ids) == 41 and len(set(ids)) == 41
        names = {memory.info(i)["name"] for i in ids}
        assert names == {"shared"} | {f"writer{t}-{i}" for t in "12" for i in range(20)}
        info = memory.info(shared)
        assert info["task_count"] == 20 and info["model_version"] == 21
        assert memory.verify() == []
        assert sorted(p.name for p in (memory.objects_dir / shared).iterdir()) == [
            ".lock",
            "centers-v21.npy",
            "features-v21.npy",
            "model-v21.tsdf",
        ]
        _, centers, owner = memory.all_centers()
        assert centers.shape == (3 + 40 * 4, 8) and owner.max() == 40  # shared: last update
