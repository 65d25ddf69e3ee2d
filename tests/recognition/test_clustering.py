import numpy as np
import pytest

from lifelong_manip.recognition import ObjectFeatures


def _unit(rng, n, d=24):
    x = rng.normal(size=(n, d)).astype(np.float32)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_k_capped_by_samples():
    rng = np.random.default_rng(0)
    of = ObjectFeatures(k=16, seed=0)
    of.add(_unit(rng, 5))
    assert of.centers().shape == (5, 24)
    of.add(_unit(rng, 5))
    assert of.centers().shape == (10, 24)
    of.add(_unit(rng, 10))
    c = of.centers()
    assert c.shape == (16, 24) and c.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1.0, atol=1e-5)
    of.add(_unit(rng, 4))  # incremental update keeps k
    assert of.centers().shape == (16, 24) and of.n_samples == 24


def test_deterministic_for_seed():
    batches = [_unit(np.random.default_rng(i), 12) for i in range(4)]

    def run(seed):
        of = ObjectFeatures(k=8, seed=seed)
        for b in batches:
            of.add(b)
        return of.centers()

    np.testing.assert_array_equal(run(3), run(3))


def test_errors():
    with pytest.raises(ValueError):
        ObjectFeatures(k=0)
    of = ObjectFeatures()
    with pytest.raises(ValueError, match="no feature"):
        of.centers()
    with pytest.raises(ValueError, match="shape"):
        of.add(np.ones(5))
    of.add(np.ones((2, 5)))
    with pytest.raises(ValueError, match="D="):
        of.add(np.ones((2, 6)))
    with pytest.raises(ValueError, match="finite"):
        of.add(np.full((1, 5), np.nan))
