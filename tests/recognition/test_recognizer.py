import numpy as np
import pytest

from lifelong_manip.recognition import (
    COLOR_TEXTURE_DELTA,
    DEFAULT_DELTA,
    LAB_HISTOGRAM_DELTA,
    RESNET_DELTA,
    SHAPE_SIZE_DELTA,
    ColorShapeSizeExtractor,
    ColorTextureExtractor,
    LabHistogramExtractor,
    ObjectFeatures,
    Recognizer,
    crop_object,
    default_delta,
    rotations,
)


@pytest.fixture(scope="module", params=["lab", "color_texture"])
def extractor(request):
    return LabHistogramExtractor() if request.param == "lab" else ColorTextureExtractor()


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
        assert res.distance < 1e-5
        # the reported rotation reproduces the stored feature (for a rotation-invariant
        # descriptor every right-angle turn does; for the others only 270 degrees)
        back = extractor.extract(rotations(turned)[[res.rotation_index]])[0]
        assert 1 - back @ extractor.extract(crop[None])[0] < 1e-5
        if isinstance(extractor, ColorTextureExtractor):
            assert res.rotation_index == 6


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


def _naive(features, ids, centers, owner, delta):
    """Brute force over every object, written independently of the Recognizer."""
    f = features / np.linalg.norm(features, axis=1, keepdims=True)
    c = centers / np.linalg.norm(centers, axis=1, keepdims=True)
    per_obj = []
    for o in range(len(ids)):
        sim = f @ c[owner == o].T  # (R, k_o)
        per_obj.append((1 - sim.max(), int(np.unravel_index(sim.argmax(), sim.shape)[0])))
    d = np.array([p[0] for p in per_obj])
    best = int(np.argmin(d))
    second = np.min(np.delete(d, best)) if len(ids) > 1 else np.inf
    return (ids[best] if d[best] < delta else None), d[best], per_obj[best][1], second, ids[best]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_blocked_query_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n_obj, dim = 37, 12
    owner = rng.integers(0, n_obj, size=300)
    owner[:n_obj] = np.arange(n_obj)  # every object owns a centre
    rng.shuffle(owner)  # rows not grouped by object
    centers = rng.normal(size=(300, dim)).astype(np.float32)
    ids = [f"obj{i}" for i in range(n_obj)]
    rec = Recognizer.from_arrays(ids, centers, owner, delta=0.4)
    rec.block = 7  # many blocks, the last one partial
    for _ in range(5):
        q = rng.normal(size=(8, dim)).astype(np.float32)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        res = rec.query_features(q)
        found, dist, rot, second, nearest = _naive(q, ids, centers, owner, 0.4)
        assert (res.object_id, res.rotation_index, res.nearest_id) == (found, rot, nearest)
        assert res.distance == pytest.approx(dist, abs=1e-5)
        assert res.second_best_distance == pytest.approx(second, abs=1e-5)
    # a query equal to one stored centre finds it at distance 0
    res = rec.query_features(centers[[5]] / np.linalg.norm(centers[5]))
    assert res.object_id == ids[owner[5]] and res.distance < 1e-5


def test_centers_of_and_remove_keep_others():
    rng = np.random.default_rng(3)
    rec = Recognizer(delta=0.1)
    stored = {i: rng.random((i + 2, 6)) for i in range(4)}
    for i, c in stored.items():
        rec.set_object(i, c)
    rec.remove(1)
    for i in (0, 2, 3):
        got = rec.centers_of(i)
        np.testing.assert_allclose(
            got, stored[i] / np.linalg.norm(stored[i], axis=1, keepdims=True), atol=1e-6
        )
        assert rec.query_features(got[:1]).object_id == i
    with pytest.raises(KeyError):
        rec.centers_of(1)


def test_non_finite_inputs_rejected():
    rec = Recognizer(delta=0.1)
    with pytest.raises(ValueError, match="finite"):
        rec.set_object("a", np.full((2, 4), np.nan))
    rec.set_object("a", np.ones((2, 4)))
    with pytest.raises(ValueError, match="finite"):
        rec.query_features(np.full((8, 4), np.inf, np.float32))
    with pytest.raises(ValueError, match="finite"):
        Recognizer.from_arrays(["a"], np.full((1, 4), np.nan), np.zeros(1, int))


def test_default_deltas():
    assert default_delta(LabHistogramExtractor()) == LAB_HISTOGRAM_DELTA
    assert default_delta(ColorTextureExtractor()) == COLOR_TEXTURE_DELTA
    assert default_delta(ColorShapeSizeExtractor()) == SHAPE_SIZE_DELTA == DEFAULT_DELTA
    assert default_delta(object()) == RESNET_DELTA
    assert Recognizer().delta == DEFAULT_DELTA
    assert isinstance(Recognizer().extractor, ColorShapeSizeExtractor)


def test_nearest_objects_ranks_by_distance_whatever_the_threshold():
    rng = np.random.default_rng(3)
    centers = rng.normal(size=(6, 16)).astype(np.float32)
    centers /= np.linalg.norm(centers, axis=1, keepdims=True)
    rec = Recognizer(LabHistogramExtractor(), delta=1e-6)  # nothing is "recognised"
    for i, name in enumerate(["a", "b", "c"]):
        rec.set_object(name, centers[2 * i : 2 * i + 2])
    query = (centers[3] + 0.3 * centers[0])[None]
    query /= np.linalg.norm(query)
    ranked = rec.nearest_objects(query, k=3)
    pairs = {n: centers[2 * i : 2 * i + 2] for i, n in enumerate("abc")}
    brute = {n: float(1 - (query @ c.T).max()) for n, c in pairs.items()}
    assert [n for n, _ in ranked] == sorted(brute, key=brute.get)
    assert ranked[0][0] == "b"
    np.testing.assert_allclose([d for _, d in ranked], sorted(brute.values()), atol=1e-6)
    res = rec.query_features(query)
    assert res.is_novel and res.nearest_id == "b"
    assert ranked[0][1] == pytest.approx(res.distance, abs=1e-6)
    assert len(rec.nearest_objects(query, k=2)) == 2
    assert len(rec.nearest_objects(query, k=10)) == 3
    assert Recognizer(LabHistogramExtractor()).nearest_objects(query) == []
    with pytest.raises(ValueError, match="k must be >= 1"):
        rec.nearest_objects(query, k=0)
    with pytest.raises(ValueError, match="features have D=3"):
        rec.nearest_objects(np.ones((1, 3)))
