import numpy as np
import pytest

from lifelong_manip.recognition import crop_object, object_pixels, rotations


def test_crop_shape_and_background(make_object):
    rgb, mask = make_object("red_box")
    crop = crop_object(rgb, mask, size=64)
    assert crop.shape == (64, 64, 3) and crop.dtype == np.uint8
    fg = object_pixels(crop)
    assert 0.2 < fg.mean() < 0.9  # padded box: background around the object
    assert not crop[0, 0].any()  # corner is background


def test_crop_keeps_black_object_pixels():
    rgb = np.zeros((50, 50, 3), np.uint8)
    rgb[10:20, 10:20] = 200
    mask = np.zeros((50, 50), bool)
    mask[10:30, 10:30] = True  # half of the object is pure black
    crop = crop_object(rgb, mask, size=32, pad=0.0)
    assert object_pixels(crop).all()


def test_crop_at_image_border():
    rgb = np.full((40, 40, 3), 100, np.uint8)
    mask = np.zeros((40, 40), bool)
    mask[:10, :25] = True
    crop = crop_object(rgb, mask, size=32)
    assert crop.shape == (32, 32, 3) and object_pixels(crop).any()


def test_crop_errors(make_object):
    rgb, mask = make_object("red_box")
    with pytest.raises(ValueError, match="no pixel"):
        crop_object(rgb, np.zeros_like(mask))
    with pytest.raises(ValueError, match="all black"):
        crop_object(np.zeros_like(rgb), mask)
    with pytest.raises(ValueError, match="shape"):
        crop_object(rgb, mask[:-1])
    with pytest.raises(ValueError, match="shape"):
        crop_object(rgb[..., 0], mask)
    with pytest.raises(ValueError, match="uint8"):
        crop_object(rgb.astype(np.float32), mask)


def test_rotations(make_object):
    rgb, mask = make_object("green_bar")
    crop = crop_object(rgb, mask, size=64)
    rots = rotations(crop)
    assert rots.shape == (8, 64, 64, 3) and rots.dtype == np.uint8
    np.testing.assert_array_equal(rots[0], crop)
    np.testing.assert_array_equal(rots[2], np.rot90(crop))
    np.testing.assert_array_equal(rots[4], np.rot90(crop, 2))
    assert not np.array_equal(rots[1], crop)


def test_rotation_errors():
    with pytest.raises(ValueError, match="all black"):
        rotations(np.zeros((32, 32, 3), np.uint8))
    with pytest.raises(ValueError, match="square"):
        rotations(np.ones((32, 16, 3), np.uint8))
    with pytest.raises(ValueError, match="shape"):
        rotations(np.ones((32, 32), np.uint8))
