"""Procedural, deterministic textures for the built-in objects (numpy + OpenCV).

Each object gets its own palette and each side its own content (colour areas, stripes,
printed words, a big logo letter, shapes, a barcode), so that an object looks different
from different sides and objects differ from one another. Images are RGB ``uint8``
arrays, row 0 at the top; atlas rectangles are in OBJ UV coordinates (v = 0 at the
bottom row).
"""

from __future__ import annotations

import zlib

import cv2
import numpy as np

from lifelong_manip.sim.objects.shapes import BOX_FACES, UVRect, box_face_size

RGB = tuple[int, int, int]

PALETTES: dict[str, dict[str, RGB]] = {
    "cracker_box": {
        "primary": (200, 28, 36),
        "secondary": (250, 204, 40),
        "accent": (30, 60, 140),
        "light": (252, 240, 215),
        "dark": (90, 20, 20),
    },
    "sugar_box": {
        "primary": (245, 245, 238),
        "secondary": (30, 70, 160),
        "accent": (235, 185, 30),
        "light": (200, 225, 245),
        "dark": (20, 30, 80),
    },
    "mustard_bottle": {
        "primary": (250, 205, 10),
        "secondary": (215, 35, 30),
        "accent": (255, 255, 255),
        "light": (255, 235, 130),
        "dark": (120, 60, 10),
    },
    "bleach_cleanser": {
        "primary": (240, 242, 246),
        "secondary": (20, 85, 175),
        "accent": (230, 60, 40),
        "light": (170, 210, 240),
        "dark": (15, 35, 90),
    },
}
"""Named RGB colours per built-in object."""

_FONTS = (cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_TRIPLEX, cv2.FONT_HERSHEY_SIMPLEX)


def seed_for(name: str) -> int:
    """Fixed random seed of an object (CRC32 of its name)."""
    return zlib.crc32(name.encode("utf-8"))


def palette_for(name: str) -> dict[str, RGB]:
    """Palette of a built-in object, or a random but fixed one for any other name."""
    if name in PALETTES:
        return PALETTES[name]
    rng = np.random.default_rng(seed_for(name))
    keys = ("primary", "secondary", "accent", "light", "dark")
    colours = rng.integers(0, 256, size=(5, 3))
    colours[3] = 200 + colours[3] // 5
    colours[4] = colours[4] // 3
    return {k: tuple(int(x) for x in c) for k, c in zip(keys, colours, strict=True)}


def _mix(a: RGB, b: RGB, t: float = 0.5) -> RGB:
    return tuple(int(round((1 - t) * x + t * y)) for x, y in zip(a, b, strict=True))


def _contrast(colour: RGB) -> RGB:
    """Black or white, whichever reads better on ``colour``."""
    luma = 0.299 * colour[0] + 0.587 * colour[1] + 0.114 * colour[2]
    return (20, 20, 20) if luma > 140 else (250, 250, 250)


def _text(
    img: np.ndarray,
    text: str,
    box: tuple[int, int, int, int],
    colour: RGB,
    font: int = cv2.FONT_HERSHEY_DUPLEX,
    weight: float = 0.08,
) -> None:
    """Print ``text`` as large as fits into ``box`` = (x0, y0, x1, y1) pixels, centred."""
    x0, y0, x1, y1 = box
    (w, h), base = cv2.getTextSize(text, font, 1.0, 1)
    scale = max(0.1, min((x1 - x0) / w, (y1 - y0) / (h + base)))
    thickness = max(1, int(round(scale * h * weight)))
    (w, h), base = cv2.getTextSize(text, font, scale, thickness)
    origin = (x0 + ((x1 - x0) - w) // 2, y0 + ((y1 - y0) + h - base) // 2)
    cv2.putText(img, text, origin, font, scale, colour, thickness, cv2.LINE_AA)


def _barcode(img: np.ndarray, box: tuple[int, int, int, int], rng: np.random.Generator) -> None:
    """White quiet zone with random black bars and digits below, inside ``box``."""
    x0, y0, x1, y1 = box
    cv2.rectangle(img, (x0, y0), (x1, y1), (255, 255, 255), -1)
    pad = max(2, (x1 - x0) // 20)
    bars_bottom = y1 - (y1 - y0) // 4
    x = x0 + pad
    unit = max(1, (x1 - x0 - 2 * pad) // 95)
    while x < x1 - pad - 4 * unit:
        width = int(rng.integers(1, 4)) * unit
        cv2.rectangle(img, (x, y0 + pad), (x + width - 1, bars_bottom), (0, 0, 0), -1)
        x += width + int(rng.integers(1, 4)) * unit
    digits = "".join(str(d) for d in rng.integers(0, 10, size=12))
    _text(
        img,
        digits,
        (x0 + pad, bars_bottom + 1, x1 - pad, y1 - 1),
        (0, 0, 0),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.05,
    )


def _stripes(
    img: np.ndarray,
    box: tuple[int, int, int, int],
    colours: list[RGB],
    count: int,
    slant: float = 0.0,
) -> None:
    """Parallel bands across ``box``, cycling through ``colours``; ``slant`` in px/px."""
    x0, y0, x1, y1 = box
    region = img[y0:y1, x0:x1]
    rows, cols = np.mgrid[0 : y1 - y0, 0 : x1 - x0]
    band = ((rows + slant * cols) / max(1, (y1 - y0)) * count).astype(int) % len(colours)
    region[...] = np.asarray(colours, dtype=np.uint8)[band]


def _logo(
    img: np.ndarray,
    centre: tuple[int, int],
    radius: int,
    letter: str,
    ring: RGB,
    fill: RGB,
    ink: RGB,
) -> None:
    """Big filled circle with a ring and one letter in it."""
    cv2.circle(img, centre, radius, ring, -1, cv2.LINE_AA)
    cv2.circle(img, centre, int(radius * 0.86), fill, -1, cv2.LINE_AA)
    r = int(radius * 0.62)
    _text(
        img,
        letter,
        (centre[0] - r, centre[1] - r, centre[0] + r, centre[1] + r),
        ink,
        cv2.FONT_HERSHEY_TRIPLEX,
        0.12,
    )


def _title(name: str) -> str:
    return name.replace("_", " ").upper()


def draw_panel(
    kind: str, width: int, height: int, name: str, pal: dict[str, RGB], rng: np.random.Generator
) -> np.ndarray:
    """One printed side of a package.

    Parameters
    ----------
    kind : {"front", "back", "right", "left", "top", "bottom"}
        Which side; each has its own layout and base colour.
    width, height : int
        Size in pixels, with the side's physical aspect ratio.
    name : str
        Object name, printed on it.
    pal : dict of str to RGB
        Palette (see :data:`PALETTES`).
    rng : numpy.random.Generator
        Source of the small random variations (fixed seed per object).

    Returns
    -------
    (height, width, 3) uint8 ndarray
        RGB image.
    """
    base = {
        "front": pal["primary"],
        "back": pal["light"],
        "right": pal["secondary"],
        "left": pal["dark"],
        "top": pal["accent"],
        "bottom": _mix(pal["light"], pal["secondary"]),
    }[kind]
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[...] = base
    ink = _contrast(base)
    w, h = width, height
    title = _title(name)
    words = title.split()
    if kind == "front":
        cv2.rectangle(img, (0, 0), (w, int(0.2 * h)), pal["dark"], -1)
        _text(
            img,
            words[0],
            (int(0.06 * w), int(0.03 * h), int(0.94 * w), int(0.17 * h)),
            _contrast(pal["dark"]),
        )
        radius = int(0.3 * min(w, h))
        _logo(
            img,
            (w // 2, int(0.5 * h)),
            radius,
            title[0],
            pal["dark"],
            pal["secondary"],
            _contrast(pal["secondary"]),
        )
        _stripes(img, (0, int(0.8 * h), w, int(0.88 * h)), [pal["accent"], pal["secondary"]], 3)
        label = " ".join(words[1:]) or "ORIGINAL"
        _text(img, label, (int(0.1 * w), int(0.89 * h), int(0.9 * w), int(0.98 * h)), ink)
        for _ in range(int(rng.integers(3, 7))):
            centre = (int(rng.uniform(0.08, 0.92) * w), int(rng.uniform(0.25, 0.75) * h))
            if abs(centre[0] - w // 2) > radius * 1.1:
                cv2.circle(img, centre, int(0.03 * min(w, h)) + 2, pal["accent"], -1, cv2.LINE_AA)
    elif kind == "back":
        _text(img, title, (int(0.05 * w), int(0.03 * h), int(0.95 * w), int(0.13 * h)), pal["dark"])
        table = (int(0.08 * w), int(0.17 * h), int(0.62 * w), int(0.68 * h))
        cv2.rectangle(img, table[:2], table[2:], (255, 255, 255), -1)
        cv2.rectangle(img, table[:2], table[2:], (0, 0, 0), max(1, w // 150))
        rows = int(rng.integers(6, 10))
        for k in range(1, rows):
            y = table[1] + k * (table[3] - table[1]) // rows
            x_end = table[0] + int(rng.uniform(0.5, 0.95) * (table[2] - table[0]))
            cv2.line(img, (table[0] + 4, y), (x_end, y), (40, 40, 40), max(1, h // 200))
        cv2.rectangle(
            img, (int(0.68 * w), int(0.2 * h)), (int(0.92 * w), int(0.45 * h)), pal["secondary"], -1
        )
        _text(
            img, "NET WT", (int(0.08 * w), int(0.71 * h), int(0.6 * w), int(0.8 * h)), pal["dark"]
        )
        grams = int(rng.integers(100, 1200))
        _text(
            img,
            f"{grams} g",
            (int(0.62 * w), int(0.71 * h), int(0.94 * w), int(0.8 * h)),
            pal["dark"],
        )
        _barcode(img, (int(0.25 * w), int(0.83 * h), int(0.75 * w), int(0.97 * h)), rng)
    elif kind in ("right", "left"):
        colours = [base, pal["primary"] if kind == "left" else pal["accent"]]
        _stripes(img, (0, 0, w, int(0.25 * h)), colours, int(rng.integers(3, 6)), slant=0.6)
        # Vertical lettering: draw sideways on a transposed canvas, then rotate.
        side = np.empty((w, int(0.6 * h), 3), dtype=np.uint8)
        side[...] = base
        _text(side, title, (2, 2, side.shape[1] - 2, side.shape[0] - 2), ink)
        img[int(0.3 * h) : int(0.3 * h) + side.shape[1]] = np.rot90(
            side, 1 if kind == "left" else -1
        )
        if kind == "right":
            _barcode(img, (int(0.15 * w), int(0.9 * h), int(0.85 * w), int(0.985 * h)), rng)
        else:
            for k in range(3):
                cv2.rectangle(
                    img,
                    (int((0.1 + 0.3 * k) * w), int(0.91 * h)),
                    (int((0.3 + 0.3 * k) * w), int(0.98 * h)),
                    [pal["secondary"], pal["accent"], pal["light"]][k],
                    -1,
                )
    else:  # top / bottom
        colours = [base, pal["dark"] if kind == "top" else pal["primary"]]
        _stripes(img, (0, 0, w, int(0.2 * h)), colours, 2)
        _text(img, words[0], (int(0.1 * w), int(0.3 * h), int(0.9 * w), int(0.7 * h)), ink)
        for k in range(int(rng.integers(4, 9))):
            x = int((k + 0.5) / 9 * w)
            cv2.circle(img, (x, int(0.85 * h)), max(2, int(0.03 * min(w, h))), ink, -1)
    return img


def rect_pixels(rect: UVRect, width: int, height: int) -> tuple[int, int, int, int]:
    """Pixel box (x0, y0, x1, y1), exclusive end, of an atlas rectangle."""
    return (
        int(round(rect.u0 * width)),
        int(round((1 - rect.v1) * height)),
        int(round(rect.u1 * width)),
        int(round((1 - rect.v0) * height)),
    )


def _paste(atlas: np.ndarray, rect: UVRect, panel: np.ndarray, gutter: int) -> None:
    """Resize ``panel`` into ``rect`` and repeat its border ``gutter`` pixels outward."""
    height, width = atlas.shape[:2]
    x0, y0, x1, y1 = rect_pixels(rect, width, height)
    resized = cv2.resize(panel, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    padded = cv2.copyMakeBorder(resized, gutter, gutter, gutter, gutter, cv2.BORDER_REPLICATE)
    gx0, gy0 = max(0, x0 - gutter), max(0, y0 - gutter)
    gx1, gy1 = min(width, x1 + gutter), min(height, y1 + gutter)
    atlas[gy0:gy1, gx0:gx1] = padded[
        gy0 - y0 + gutter : gy1 - y0 + gutter, gx0 - x0 + gutter : gx1 - x0 + gutter
    ]


def box_atlas(size: int = 1024, gutter: int = 6) -> dict[str, UVRect]:
    """Atlas layout of a box texture: a 3 x 2 grid of face rectangles with gutters.

    Parameters
    ----------
    size : int
        Texture width and height, pixels.
    gutter : int
        Margin kept around each rectangle, pixels (filled with the face's border colour
        so that texture filtering does not bleed neighbouring faces in).

    Returns
    -------
    dict of str to UVRect
        Rectangle of each face in :data:`~lifelong_manip.sim.objects.shapes.BOX_FACES`.
    """
    atlas = {}
    g = gutter / size
    for index, face in enumerate(BOX_FACES):
        col, row = index % 3, index // 3
        atlas[face] = UVRect(col / 3 + g, 1 - (row + 1) / 2 + g, (col + 1) / 3 - g, 1 - row / 2 - g)
    return atlas


def box_texture(
    name: str, extents: np.ndarray, atlas: dict[str, UVRect], size: int = 1024, gutter: int = 6
) -> np.ndarray:
    """Texture atlas of a printed box.

    Parameters
    ----------
    name : str
        Object name (palette, seed and printed words).
    extents : (3,) float ndarray
        Box edge lengths along x, y, z, metres.
    atlas : dict of str to UVRect
        Face rectangles, e.g. from :func:`box_atlas`.
    size : int
        Texture width and height, pixels.
    gutter : int
        Gutter width used by ``atlas``, pixels.

    Returns
    -------
    (size, size, 3) uint8 ndarray
        RGB image.
    """
    rng = np.random.default_rng(seed_for(name))
    pal = palette_for(name)
    image = np.zeros((size, size, 3), dtype=np.uint8)
    for face in BOX_FACES:
        width_m, height_m = box_face_size(np.asarray(extents, dtype=np.float64), face)
        ppm = 640 / max(width_m, height_m)  # draw at the face's true aspect ratio
        panel = draw_panel(
            face, max(8, int(width_m * ppm)), max(8, int(height_m * ppm)), name, pal, rng
        )
        _paste(image, atlas[face], panel, gutter)
    return image


def bottle_atlas(gutter_px: int = 6, height_px: int = 1024) -> dict[str, UVRect]:
    """Atlas layout of a bottle texture (2:1 image).

    Returns
    -------
    dict of str to UVRect
        ``"side"``: the full width, top three quarters (wraps around horizontally);
        ``"bottom"``, ``"top"``: two squares in the lower-left quarter.
    """
    g = gutter_px / height_px
    return {
        "side": UVRect(0.0, 0.25 + g, 1.0, 1.0),
        "bottom": UVRect(g / 2, g, 0.125 - g / 2, 0.25 - g),
        "top": UVRect(0.125 + g / 2, g, 0.25 - g / 2, 0.25 - g),
    }


def bottle_texture(
    name: str,
    height: float,
    perimeter: float,
    label_z: tuple[float, float],
    cap_z: float,
    atlas: dict[str, UVRect],
    size: tuple[int, int] = (2048, 1024),
    gutter: int = 6,
) -> np.ndarray:
    """Texture atlas of a labelled bottle, cylindrical mapping (u = around, v = up).

    Parameters
    ----------
    name : str
        Object name (palette, seed and printed words).
    height : float
        Bottle height, metres (v = 0 at the bottom, 1 at the top).
    perimeter : float
        Perimeter of the body, metres (sets the label's aspect ratio).
    label_z : tuple of float
        Bottom and top height of the label, metres from the bottom.
    cap_z : float
        Height where the cap starts, metres from the bottom; above it the cap colour.
    atlas : dict of str to UVRect
        Layout from :func:`bottle_atlas`.
    size : tuple of int
        Texture (width, height), pixels.
    gutter : int
        Gutter width used by ``atlas``, pixels.

    Returns
    -------
    (size[1], size[0], 3) uint8 ndarray
        RGB image.
    """
    rng = np.random.default_rng(seed_for(name))
    pal = palette_for(name)
    width_px, height_px = size
    # Unwrapped side at its true aspect ratio: x = arc length (u), y = height from the top.
    sw = width_px
    sh = max(8, int(round(height / perimeter * sw)))
    side = np.empty((sh, sw, 3), dtype=np.uint8)
    side[...] = pal["primary"]

    def row(z: float) -> int:
        return int(round((1 - z / height) * sh))

    side[: row(cap_z)] = pal["secondary"]
    _stripes(side, (0, row(cap_z) - max(2, sh // 60), sw, row(cap_z)), [pal["dark"]], 1)
    top, bottom = row(label_z[1]), row(label_z[0])
    # u = 0.25 faces +y (back), u = 0.75 faces -y (front); u = 0, 0.5 the narrow sides.
    panels = {"back": 0.25, "front": 0.75}
    half = int(0.14 * sw)
    for kind, u in panels.items():
        x0 = int(u * sw) - half
        side[top:bottom, x0 : x0 + 2 * half] = draw_panel(
            kind, 2 * half, bottom - top, name, pal, rng
        )
    for kind, u in (("right", 0.0), ("left", 0.5)):
        w = int(0.1 * sw)
        strip = draw_panel(kind, 2 * w, bottom - top, name, pal, rng)
        x0 = int(u * sw) - w
        columns = np.arange(x0, x0 + 2 * w) % sw  # the u = 0 strip wraps around the seam
        side[top:bottom, columns] = strip
    image = np.zeros((height_px, width_px, 3), dtype=np.uint8)
    _paste(image, atlas["side"], side, gutter)
    for cap in ("bottom", "top"):
        disc = np.empty((256, 256, 3), dtype=np.uint8)
        disc[...] = pal["secondary"] if cap == "top" else pal["light"]
        cv2.circle(disc, (128, 128), 90, pal["dark"], 6, cv2.LINE_AA)
        _text(disc, _title(name)[0], (80, 80, 176, 176), pal["dark"])
        _paste(image, atlas[cap], disc, gutter)
    return image
