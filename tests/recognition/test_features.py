import numpy as np
import pytest

from lifelong_manip.recognition import ColorTextureExtractor, FeatureExtractor, crop_object


def test_extractor_shape_dtype_norm(make_object):
    ex = ColorTextureExtractor()
    assert isinstance(ex, FeatureExtractor)
    crops = np.stack([crop_object(*make_object(n)) for n in ("red_box", "blue_disc")])
    f = ex.extract(crops)
    assert f.shape == (2, ex.dim) and f.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, atol=1e-5)
    assert np.all(f >= 0)
    np.testing.assert_array_equal(f, ex.extract(crops))  # deterministic


def test_extractor_resizes_other_sizes(make_object):
    ex = ColorTextureExtractor()
    crop = crop_object(*make_object("red_box"), size=96)
    assert ex.extract(crop[None]).shape == (1, ex.dim)


def test_same_object_nearer_than_other(make_object):
    ex = ColorTextureExtractor()
    a0 = ex.extract(crop_object(*make_object("red_box", 0))[None])[0]
    a1 = ex.extract(crop_object(*make_object("red_box", 1))[None])[0]
    b = ex.extract(crop_object(*make_object("yellow_box", 0))[None])[0]
    assert 1 - a0 @ a1 < 1 - a0 @ b


def _check_bad_images(ex):
    with pytest.raises(ValueError, match="all black"):
        ex.extract(np.zeros((1, 128, 128, 3), np.uint8))
    with pytest.raises(ValueError, match="shape"):
        ex.extract(np.ones((2, 128, 128), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        ex.extract(np.ones((1, 128, 128, 3), np.float32))
    with pytest.raises(ValueError, match="empty"):
        ex.extract(np.ones((0, 128, 128, 3), np.uint8))


def test_extractor_errors():
    _check_bad_images(ColorTextureExtractor())


def test_resnet_random_weights():
    pytest.importorskip("torchvision")
    from lifelong_manip.recognition import ResNet50Extractor

    ex = ResNet50Extractor(weights="random")
    f = ex.extract(np.full((2, 64, 64, 3), 120, np.uint8))
    assert f.shape == (2, 2048) and f.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, atol=1e-4)


def test_resnet_missing_weights(tmp_path, monkeypatch):
    pytest.importorskip("torchvision")
    from lifelong_manip.recognition import ResNet50Extractor

    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="pip install"):
        ResNet50Extractor()


def test_resnet_without_torch():
    try:
        import torchvision  # noqa: F401
    except ImportError:
        from lifelong_manip.recognition import ResNet50Extractor

        with pytest.raises(ImportError, match="pip install"):
            ResNet50Extractor()
    else:
        pytest.skip("torchvision is installed")


# ---------------------------------------------------------------- Lab histogram (default)
def test_lab_shape_dtype_norm_deterministic(make_object):
    from lifelong_manip.recognition import LabHistogramExtractor

    ex = LabHistogramExtractor()
    assert isinstance(ex, FeatureExtractor)
    assert ex.dim < ex.l_bins * ex.ab_bins**2  # out-of-gamut cells dropped
    crops = np.stack([crop_object(*make_object(n)) for n in ("red_box", "blue_disc")])
    f = ex.extract(crops)
    assert f.shape == (2, ex.dim) and f.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, atol=1e-5)
    assert np.all(f >= 0)
    np.testing.assert_array_equal(f, ex.extract(crops))


def test_lab_invariant_to_right_angle_turns(make_object):
    from lifelong_manip.recognition import LabHistogramExtractor

    ex = LabHistogramExtractor()
    crop = crop_object(*make_object("green_bar"))
    f = ex.extract(np.stack([crop, np.rot90(crop), np.rot90(crop, 2)]))
    np.testing.assert_array_equal(f[0], f[1])  # same pixels, same histogram
    np.testing.assert_array_equal(f[0], f[2])
    assert ex.extract(crop_object(*make_object("green_bar"), size=64)[None]).shape == (1, ex.dim)


def test_lab_same_object_nearer_than_others(make_object):
    from lifelong_manip.recognition import LabHistogramExtractor

    ex = LabHistogramExtractor()
    feats = {
        (n, s): ex.extract(crop_object(*make_object(n, s))[None])[0]
        for n in ("red_box", "blue_disc", "green_bar", "yellow_box")
        for s in (0, 1)
    }
    for n in ("red_box", "blue_disc", "green_bar", "yellow_box"):
        own = 1 - feats[(n, 0)] @ feats[(n, 1)]
        others = [1 - feats[(n, 0)] @ f for (m, _), f in feats.items() if m != n]
        assert own < 0.5 * min(others)


def test_lab_cap_counts_presence(make_object):
    """With a cap, a colour's weight stops growing with its area."""
    from lifelong_manip.recognition import LabHistogramExtractor

    img = np.zeros((64, 64, 3), np.uint8)
    img[8:56, 8:56] = (200, 30, 30)
    img[8:16, 8:56] = (30, 60, 200)  # blue: 1/6 of the object
    more_blue = img.copy()
    more_blue[8:32, 8:56] = (30, 60, 200)  # blue: 1/2
    capped = LabHistogramExtractor(cap=0.03).extract(np.stack([img, more_blue]))
    plain = LabHistogramExtractor(cap=1.0).extract(np.stack([img, more_blue]))
    assert 1 - capped[0] @ capped[1] < 1e-6 < 1 - plain[0] @ plain[1]


def test_lab_errors():
    from lifelong_manip.recognition import LabHistogramExtractor

    _check_bad_images(LabHistogramExtractor())
    for bad in (dict(cap=0.0), dict(power=0.0), dict(ab_range=(200, 100)), dict(l_bins=0)):
        with pytest.raises(ValueError):
            LabHistogramExtractor(**bad)


def _noisy_patch(rng, colour, shape=(48, 48)):
    return np.clip(np.array(colour) + rng.integers(-6, 7, (*shape, 3)), 1, 255).astype(np.uint8)


def test_lab_neutral_pixels_share_one_cell():
    """With an odd chroma count, noisy whites fall in one cell (an even count splits them)."""
    from lifelong_manip.recognition import LabHistogramExtractor

    img = np.zeros((64, 64, 3), np.uint8)
    img[8:56, 8:56] = _noisy_patch(np.random.default_rng(0), (235, 235, 235))
    assert LabHistogramExtractor().ab_bins % 2 == 1
    assert np.count_nonzero(LabHistogramExtractor().extract(img[None])) == 1
    assert np.count_nonzero(LabHistogramExtractor(ab_bins=8).extract(img[None])) == 4


def test_lab_default_ignores_lightness():
    """A white face and the same face in shadow (grey) give one feature by default."""
    from lifelong_manip.recognition import LabHistogramExtractor

    rng = np.random.default_rng(1)
    lit = np.zeros((64, 64, 3), np.uint8)
    lit[8:56, 8:56] = _noisy_patch(rng, (230, 230, 230))
    lit[8:20, 8:56] = _noisy_patch(rng, (40, 60, 200), (12, 48))
    shaded = lit.copy()
    shaded[20:56, 8:56] = _noisy_patch(rng, (110, 110, 110), (36, 48))
    a, b = LabHistogramExtractor().extract(np.stack([lit, shaded]))
    assert 1 - a @ b < 1e-6
    a2, b2 = LabHistogramExtractor(l_bins=2).extract(np.stack([lit, shaded]))
    assert 1 - a2 @ b2 > 0.1


def test_hue_histogram_shading_robust_and_bad_input():
    from lifelong_manip.recognition import HueHistogramExtractor, LabHistogramExtractor

    ex = HueHistogramExtractor()
    rng = np.random.default_rng(4)

    def patch(rgb):
        img = np.zeros((64, 64, 3), np.uint8)
        noise = rng.integers(-4, 5, size=(40, 40, 3))
        img[12:52, 12:52] = np.clip(np.array(rgb) + noise, 1, 255)
        return img

    lit, shaded, other = patch((200, 60, 40)), patch((110, 33, 22)), patch((200, 140, 40))
    f = ex.extract(np.stack([lit, shaded, other]))
    assert f.shape == (3, ex.dim) and f.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, rtol=1e-5)
    # the same red in shade keeps its hue; an orange does not
    assert 1 - f[0] @ f[1] < 0.2 * (1 - f[0] @ f[2])
    lab = LabHistogramExtractor().extract(np.stack([lit, shaded]))
    assert 1 - f[0] @ f[1] < 1 - lab[0] @ lab[1]
    with pytest.raises(ValueError, match="all black"):
        ex.extract(np.zeros((1, 8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match="hue_bins"):
        HueHistogramExtractor(hue_bins=1)


def test_concat_extractor_weights_and_errors(make_object):
    from lifelong_manip.recognition import (
        ConcatExtractor,
        HueHistogramExtractor,
        LabHistogramExtractor,
    )

    hue, lab = HueHistogramExtractor(), LabHistogramExtractor()
    both = ConcatExtractor([hue, lab], weights=(0.8, 0.6))
    crops = np.stack([crop_object(*make_object("red_box")), crop_object(*make_object("blue_disc"))])
    f, h, c = both.extract(crops), hue.extract(crops), lab.extract(crops)
    assert f.shape == (2, hue.dim + lab.dim) == (2, both.dim)
    # the cosine distance is the weighted mean of the parts' (weights squared, summing to 1)
    expected = 0.64 * (1 - h[0] @ h[1]) + 0.36 * (1 - c[0] @ c[1])
    assert 1 - f[0] @ f[1] == pytest.approx(expected, abs=1e-5)
    with pytest.raises(ValueError, match="one weight per part"):
        ConcatExtractor([hue, lab], weights=(1.0,))
    with pytest.raises(ValueError, match="non-negative"):
        ConcatExtractor([hue], weights=(0.0,))
