"""A memory records its descriptor and refuses to be read with another one."""

import pytest
from memory_helpers import D, make_arrays, make_volume, snapshot

from lifelong_manip.memory import ObjectMemory, ObjectMemoryError


def test_descriptor_recorded_and_accepted(tmp_path):
    with ObjectMemory(tmp_path / "m", descriptor="desc_a", feature_dim=D) as m:
        f, c = make_arrays(1)
        m.add(make_volume(1), f, c)
        assert m.descriptor == "desc_a"
    with ObjectMemory(tmp_path / "m", descriptor="desc_a", feature_dim=D) as m:
        assert len(m) == 1 and m.descriptor == "desc_a"
    with ObjectMemory(tmp_path / "m") as m:  # no check asked
        assert len(m) == 1


def test_other_descriptor_refused_nothing_stored(tmp_path):
    with ObjectMemory(tmp_path / "m", descriptor="desc_a") as m:
        f, c = make_arrays(1)
        m.add(make_volume(1), f, c)
    before = snapshot(tmp_path / "m")
    with pytest.raises(ObjectMemoryError, match="written with descriptor 'desc_a', expected 'b'"):
        ObjectMemory(tmp_path / "m", descriptor="b")
    assert snapshot(tmp_path / "m") == before


def test_other_dimension_refused(tmp_path):
    with ObjectMemory(tmp_path / "m", descriptor="desc_a") as m:
        f, c = make_arrays(1)
        m.add(make_volume(1), f, c)
    before = snapshot(tmp_path / "m")
    with pytest.raises(ObjectMemoryError, match=f"dimension {D} .*expected dimension {D + 3}"):
        ObjectMemory(tmp_path / "m", descriptor="desc_a", feature_dim=D + 3)
    assert snapshot(tmp_path / "m") == before


def test_memory_without_descriptor_record_refused(tmp_path):
    with ObjectMemory(tmp_path / "m") as m:
        f, c = make_arrays(1)
        m.add(make_volume(1), f, c)
        assert m.descriptor is None
    before = snapshot(tmp_path / "m")
    with pytest.raises(ObjectMemoryError, match="no descriptor record"):
        ObjectMemory(tmp_path / "m", descriptor="desc_a")
    assert snapshot(tmp_path / "m") == before


def test_empty_memory_takes_the_first_descriptor(tmp_path):
    ObjectMemory(tmp_path / "m").close()
    with ObjectMemory(tmp_path / "m", descriptor="desc_a") as m:
        assert m.descriptor == "desc_a"
    with pytest.raises(ObjectMemoryError, match="expected 'desc_b'"):
        ObjectMemory(tmp_path / "m", descriptor="desc_b")
    with pytest.raises(ObjectMemoryError, match="non-empty str"):
        ObjectMemory(tmp_path / "m", descriptor="")
