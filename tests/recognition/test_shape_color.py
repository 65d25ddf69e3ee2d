"""The colour, silhouette and size descriptor: invariances, size, bad input."""

import numpy as np
import pytest

from lifelong_manip.recognition import (
    MIN_MASK_PIXELS,
    MIN_OBJECT_PIXELS,
    SHAPE_SIZE_DELTA,
    ColorShapeSizeExtractor,
    Recognizer,
    crop_object,
    crop_scale,
    default_delta,
    rotations,
)


@pytest.fixture(scope="module")
def ex():
    return ColorShapeSizeExtractor()


def _disc_image(radius, colour=(200, 120, 40), seed=0, size=(240, 320)):
    rng = np.random.default_rng(seed)
    h, w = size
    yy, xx = np.mgrid[:h, :w]
    mask = (yy - h // 2) ** 2 + (xx - w // 2) ** 2 < radius**2
    rgb = np.full((h, w, 3), (180, 170, 160), np.uint8)
    obj = np.clip(np.array(colour) + rng.integers(-5, 6, size=(h, w, 3)), 1, 255)
    rgb[mask] = obj[mask].astype(np.uint8)
    return rgb, mask


def _bar_image(colour=(200, 120, 40), seed=0):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:240, :320]
    mask = (np.abs(yy - 120) < 15) & (np.abs(xx - 160) < 70)
    rgb = np.full((240, 320, 3), (180, 170, 160), np.uint8)
    obj = np.clip(np.array(colour) + rng.integers(-5, 6, size=(240, 320, 3)), 1, 255)
    rgb[mask] = obj[mask].astype(np.uint8)
    return rgb, mask


def test_shape_dtype_norm_deterministic(ex, make_object):
    rgb, mask = make_object("red_box")
    crop = crop_object(rgb, mask)
    f = ex.extract(rotations(crop), np.full(8, 0.002))
    assert f.shape == (8, ex.dim) and f.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(f, ex.extract(rotations(crop), np.full(8, 0.002)))
    # in-plane rotations barely change it (every block is rotation invariant)
    assert np.max(1 - f @ f[0]) < 0.02


def test_size_tells_apart_same_colour_and_shape(ex):
    depth = np.full((240, 320), 0.8, np.float32)
    small, m_small = _disc_image(30, seed=1)
    again, m_again = _disc_image(31, seed=2)
    large, m_large = _disc_image(60, seed=3)

    def feat(rgb, mask):
        scale = crop_scale(mask, depth, fx=600.0)
        return ex.extract(crop_object(rgb, mask)[None], [scale])[0]

    a, b, c = feat(small, m_small), feat(again, m_again), feat(large, m_large)
    assert 1 - a @ b < SHAPE_SIZE_DELTA / 3  # the same disc
    assert 1 - a @ c > 3 * SHAPE_SIZE_DELTA  # twice as large: another object
    # without the size block the two discs are much nearer
    colour_shape = ColorShapeSizeExtractor(weights=(1.0, 1.0, 0.0, 0.0))
    assert not colour_shape.needs_scale
    crops = np.stack([crop_object(small, m_small), crop_object(large, m_large)])
    fa, fc = colour_shape.extract(crops)
    assert 1 - fa @ fc < (1 - a @ c) / 3


def test_silhouette_tells_apart_disc_and_bar(ex):
    disc, m_disc = _disc_image(40)
    bar, m_bar = _bar_image()
    colour = ColorShapeSizeExtractor(weights=(1.0, 0.0, 0.0, 0.0))
    shape = ColorShapeSizeExtractor(weights=(1.0, 1.0, 0.0, 0.0))
    crops = np.stack([crop_object(disc, m_disc), crop_object(bar, m_bar)])
    c, s = colour.extract(crops), shape.extract(crops)
    assert 1 - s[0] @ s[1] > 0.1
    assert 1 - s[0] @ s[1] > 3 * (1 - c[0] @ c[1])


def test_bad_input(ex):
    black = np.zeros((128, 128, 3), np.uint8)
    with pytest.raises(ValueError, match="all black"):
        ex.extract(black[None], [0.002])
    few = black.copy()
    few[60:63, 60:63] = 200  # 9 object pixels
    with pytest.raises(ValueError, match=f"9 object pixels, expected at least {MIN_OBJECT_PIXELS}"):
        ex.extract(few[None], [0.002])
    ok = black.copy()
    ok[30:90, 30:90] = 200
    with pytest.raises(ValueError, match="needs the crops' scales"):
        ex.extract(ok[None])
    with pytest.raises(ValueError, match=r"scales must have shape \(1,\)"):
        ex.extract(ok[None], [0.002, 0.003])
    with pytest.raises(ValueError, match="finite and > 0"):
        ex.extract(ok[None], [0.0])
    with pytest.raises(ValueError, match="uint8"):
        ex.extract(ok[None].astype(np.float32), [0.002])
    with pytest.raises(ValueError, match="weights"):
        ColorShapeSizeExtractor(weights=(0, 0, 0, 0))
    with pytest.raises(ValueError, match="silhouette must name"):
        ColorShapeSizeExtractor(silhouette=("roundness",))


def test_recognizer_query_needs_depth_and_enough_pixels(make_object):
    rec = Recognizer()
    assert isinstance(rec.extractor, ColorShapeSizeExtractor)
    assert rec.delta == default_delta(rec.extractor) == SHAPE_SIZE_DELTA
    rgb, mask = make_object("blue_disc")
    depth = np.full(mask.shape, 0.7, np.float32)
    with pytest.raises(ValueError, match="pass the depth image and the focal length"):
        rec.query(rgb, mask)
    tiny = np.zeros_like(mask)
    tiny[100:103, 100:104] = True  # 12 pixels
    with pytest.raises(ValueError, match=f"12 pixels, expected at least {MIN_MASK_PIXELS}"):
        rec.query(rgb, tiny, depth, 600.0)
    with pytest.raises(ValueError, match="valid depth"):
        rec.query(rgb, mask, np.zeros_like(depth), 600.0)
    res = rec.query(rgb, mask, depth, 600.0)  # empty memory: novel
    assert res.is_novel


def test_crop_scale():
    mask = np.zeros((100, 100), bool)
    mask[20:40, 30:80] = True  # 50 pixels wide
    depth = np.full((100, 100), 1.2, np.float32)
    depth[20:25] = 0.0  # invalid pixels are ignored
    side = np.ceil(50 * 1.2)
    assert crop_scale(mask, depth, 600.0, size=128) == pytest.approx(side * 1.2 / 600.0 / 128)
    with pytest.raises(ValueError, match="no pixel"):
        crop_scale(np.zeros_like(mask), depth, 600.0)
    with pytest.raises(ValueError, match="shape"):
        crop_scale(mask, depth[:-1], 600.0)
    with pytest.raises(ValueError, match="fx"):
        crop_scale(mask, depth, 0.0)


def test_recognizer_from_memory_checks_descriptor(tmp_path, make_object):
    from lifelong_manip.memory import ObjectMemory
    from lifelong_manip.tsdf import TSDFConfig, TSDFVolume

    rec = Recognizer()
    rgb, mask = make_object("blue_disc")
    depth = np.full(mask.shape, 0.7, np.float32)
    crop = crop_object(rgb, mask)
    feats = rec.features_of(rotations(crop), np.full(8, crop_scale(mask, depth, 600.0)))
    model = TSDFVolume.from_bounds(np.zeros(3), np.full(3, 0.02), TSDFConfig(voxel_size=0.002))
    with ObjectMemory(
        tmp_path / "m", descriptor=rec.descriptor, feature_dim=rec.extractor.dim
    ) as m:
        oid = m.add(model, feats, feats[:2])
        back = Recognizer.from_memory(m)
    assert back.object_ids == [oid]
    assert back.query(rgb, mask, depth, 600.0).object_id == oid
    other = ColorShapeSizeExtractor(weights=(1.0, 1.0, 0.0, 0.0))
    with ObjectMemory(tmp_path / "m") as m:
        with pytest.raises(ValueError, match="expected 'color_shape_size_v1_w1,1,0,0"):
            Recognizer.from_memory(m, extractor=other)
