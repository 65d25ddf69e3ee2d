import numpy as np
import pytest

from lifelong_manip.recognition import (
    ColorTextureExtractor,
    ObjectFeatures,
    Recognizer,
    crop_object,
    default_delta,
    rotations,
)


@pytest.fixture(scope="module")
def extractor():
    return ColorTextureExtractor()


def _store(rec, extractor, make_object, names):
    for name in names:
        crops = [crop_object(*make_object(name, seed)) for seed in range(2)]
        feats = extractor.extract(np.concatenate([rotations(c)[[0, 2, 4]] for c in crops]))
        of = ObjectFeatures(k=64, seed=0)
        of.add(feats)
        rec.set_object(name, of.centers())


@pytest.mark.parametrize("angle_steps", [2, 3])  # 90 and 135 degrees
def test_rotated_copy_is_found(extractor, make_object, angle_steps):
    rec = Recognizer(extractor, delta=0.1)  # a 135-degree turn clips corners, interpolates
    crop = crop_object(*make_object("green_bar"))
    rec.set_object("bar", extractor.extract(crop[None]))
    _store(rec, extractor, make_object, ["red_box", "blue_disc"])
    turned = rotations(crop)[angle_steps]
    res = rec.query_crop(turned)
    assert res.object_id == "bar"
    assert res.second_best_distance > 5 * res.distance
    if angle_steps == 2:  # exact: rotating back by 270 degrees gives the stored crop
        assert res.distance < 1e-5 and res.rotation_index == 6


def test_novel_object(extractor, make_object):
    rec = Recognizer(extractor, delta=0.03)
    _store(rec, extractor, make_object, ["red_box", "blue_disc", "green_bar"])
    rgb, mask = make_object("yellow_box", seed=5)
    res = rec.query(rgb, mask)
    assert res.is_novel and res.object_id is None
    assert res.distance >= rec.delta
    assert res.nearest_id in {"red_box", "blue_disc", "green_bar"}
    # and a known one (another noise seed) is recognised
    rgb, mask = make_object("blue_disc", seed=9)
    assert rec.query(rgb, mask).object_id == "blue_disc"


def test_query_features_agrees_with_query(extractor, make_object):
    rec = Recognizer(extractor)
    _store(rec, extractor, make_object, ["red_box", "blue_disc", "green_bar"])
    rgb, mask = make_object("red_box", seed=3)
    a = rec.query(rgb, mask)
    b = rec.query_features(extractor.extract(rotations(crop_object(rgb, mask))))
    assert a == b


def test_empty_recognizer_and_remove(extractor):
    rec = Recognizer(extractor)
    res = rec.query_features(np.eye(8, extractor.dim, dtype=np.float32))
    assert res.is_novel and res.distance == np.inf and res.rotation_index == -1
    rng = np.random.default_rng(0)
    for i in range(3):
        rec.set_object(i, rng.random((4, extractor.dim)))
    rec.remove(1)
    assert rec.object_ids == [0, 2] and rec.n_centers == 8
    with pytest.raises(KeyError):
        rec.remove(1)
    rec.set_object(0, rng.random((2, extractor.dim)))  # replace
    assert rec.n_centers == 6 and set(rec.object_ids) == {0, 2}


def test_from_arrays_matches_set_object():
    rng = np.random.default_rng(1)
    c = rng.normal(size=(30, 16)).astype(np.float32)
    owner = np.repeat(np.arange(3), 10)
    a = Recognizer.from_arrays(["a", "b", "c"], c, owner, delta=0.5)
    b = Recognizer(delta=0.5)
    for i, name in enumerate("abc"):
        b.set_object(name, c[owner == i])
    q = rng.normal(size=(8, 16)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    assert a.query_features(q) == b.query_features(q)
    with pytest.raises(ValueError, match="owner"):
        Recognizer.from_arrays(["a"], c, owner)


def test_query_errors(extractor, make_object):
    rec = Recognizer(extractor)
    rgb, mask = make_object("red_box")
    with pytest.raises(ValueError, match="no pixel"):
        rec.query(rgb, np.zeros_like(mask))
    with pytest.raises(ValueError, match="all black"):
        rec.query(np.zeros_like(rgb), mask)
    with pytest.raises(ValueError, match="shape"):
        rec.query(rgb[:, :-1], mask)
    rec.set_object("x", np.ones((1, extractor.dim)))
    with pytest.raises(ValueError, match="D="):
        rec.query_features(np.ones((8, 5), np.float32))


def test_default_delta(extractor):
    assert Recognizer(extractor).delta == default_delta(extractor)
    assert default_delta(object()) == 0.15
