import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from memory_helpers import make_arrays, make_volume  # noqa: E402

from lifelong_manip.memory import ObjectMemory  # noqa: E402


@pytest.fixture
def memory(tmp_path):
    with ObjectMemory(tmp_path / "mem") as m:
        yield m


@pytest.fixture
def filled(memory):
    """A memory with two objects; returns (memory, ids, data) with data[id] = (model, f, c)."""
    data = {}
    for seed in (1, 2):
        model = make_volume(seed, observed_slices=4 + seed)
        features, centers = make_arrays(seed, n=30 + seed, k=3 + seed)
        object_id = memory.add(model, features, centers, name=f"thing-{seed}")
        data[object_id] = (model, features, centers)
    return memory, list(data), data
