import numpy as np
import pytest


def _object_image(rng: np.random.Generator, palette: list[tuple[int, int, int]], shape: str):
    """A synthetic (240, 320) image with one textured object and its mask."""
    h, w = 240, 320
    rgb = np.full((h, w, 3), (180, 170, 160), np.uint8)
    yy, xx = np.mgrid[:h, :w]
    if shape == "box":
        mask = (np.abs(yy - 120) < 50) & (np.abs(xx - 150) < 30)
    elif shape == "disc":
        mask = (yy - 110) ** 2 + (xx - 170) ** 2 < 45**2
    else:
        mask = (np.abs(yy - 120) < 25) & (np.abs(xx - 160) < 70)
    stripes = ((yy // 12 + xx // 20) % len(palette)).astype(int)
    colours = np.array(palette, np.uint8)[stripes]
    noise = rng.integers(-6, 7, size=(h, w, 3))
    obj = np.clip(colours.astype(int) + noise, 0, 255).astype(np.uint8)
    rgb[mask] = obj[mask]
    return rgb, mask


OBJECTS = {
    "red_box": ([(200, 30, 30), (240, 240, 240), (30, 30, 30)], "box"),
    "blue_disc": ([(30, 60, 200), (250, 220, 40)], "disc"),
    "green_bar": ([(30, 170, 60), (120, 60, 20), (240, 240, 240)], "bar"),
    "yellow_box": ([(240, 210, 30), (200, 100, 20)], "box"),
}


@pytest.fixture
def make_object():
    def make(name: str, seed: int = 0):
        palette, shape = OBJECTS[name]
        return _object_image(np.random.default_rng(seed), palette, shape)

    return make
