"""The four built-in objects, sized like the paper's YCB objects, generated procedurally.

Geometry is rebuilt in memory on every first use per process (milliseconds); textures
and the OBJ/MTL files are drawn once and cached on disk under a hash of the geometry.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lifelong_manip.cache import (
    atomic_write_bytes,
    cache_dir,
    cached_entry,
    content_hash,
)
from lifelong_manip.sim.objects.asset import ObjectAsset, rotation_x, rotation_y, rotation_z
from lifelong_manip.sim.objects.collision import convex_pieces
from lifelong_manip.sim.objects.obj_io import write_mtl, write_obj
from lifelong_manip.sim.objects.shapes import (
    Section,
    TexturedSurface,
    box_surface,
    lofted_convex_pieces,
    lofted_surface,
    superellipse_ring,
)
from lifelong_manip.sim.objects.textures import (
    bottle_atlas,
    bottle_texture,
    box_atlas,
    box_texture,
)

logger = logging.getLogger(__name__)

BUILTIN_OBJECTS = ("cracker_box", "sugar_box", "mustard_bottle", "bleach_cleanser")
"""Names accepted by :func:`builtin_object`."""

_GENERATOR_VERSION = "builtin-v1"  # bump to invalidate cached files after changing a generator


@dataclass(frozen=True)
class _BoxSpec:
    extents: tuple[float, float, float]  # x, y, z edge lengths, m
    mass: float  # kg


@dataclass(frozen=True)
class _BottleSpec:
    sections: tuple[Section, ...]  # bottom (z = 0) to top, m
    mass: float  # kg
    label_z: tuple[float, float]  # label bottom and top, m from the bottom
    cap_z: float  # height where the cap starts, m


_MUSTARD_SECTIONS = (
    # Flat bottom with a small bevel, straight body of rounded-ellipse section ...
    Section(0.000, 0.0440, 0.0270, 3.0),
    Section(0.004, 0.0475, 0.0300, 3.0),
    Section(0.115, 0.0475, 0.0300, 3.0),
    # ... shoulders tapering to a round neck ...
    Section(0.128, 0.0440, 0.0288, 2.8),
    Section(0.140, 0.0360, 0.0260, 2.5),
    Section(0.150, 0.0260, 0.0215, 2.2),
    Section(0.156, 0.0190, 0.0180, 2.0),
    # ... a cap (a step out, a cylinder, a chamfer) and a conical nozzle.
    Section(0.156, 0.0170, 0.0170, 2.0),
    Section(0.174, 0.0170, 0.0170, 2.0),
    Section(0.177, 0.0150, 0.0150, 2.0),
    Section(0.177, 0.0075, 0.0075, 2.0),
    Section(0.186, 0.0055, 0.0055, 2.0),
    Section(0.190, 0.0025, 0.0025, 2.0),
)

_BLEACH_SECTIONS = (
    # Rounded-rectangle body, flat bottom with a bevel ...
    Section(0.000, 0.0460, 0.0310, 4.0),
    Section(0.005, 0.0500, 0.0350, 4.0),
    Section(0.165, 0.0500, 0.0350, 4.0),
    # ... shoulder ...
    Section(0.180, 0.0470, 0.0330, 3.5),
    Section(0.194, 0.0390, 0.0285, 3.0),
    Section(0.204, 0.0280, 0.0225, 2.5),
    Section(0.211, 0.0190, 0.0190, 2.0),
    # ... neck, and a screw cap with a rounded top edge.
    Section(0.222, 0.0170, 0.0170, 2.0),
    Section(0.222, 0.0210, 0.0210, 2.0),
    Section(0.246, 0.0210, 0.0210, 2.0),
    Section(0.250, 0.0185, 0.0185, 2.0),
)

_SPECS: dict[str, _BoxSpec | _BottleSpec] = {
    "cracker_box": _BoxSpec((0.16, 0.06, 0.21), mass=0.411),
    "sugar_box": _BoxSpec((0.09, 0.045, 0.175), mass=0.514),
    "mustard_bottle": _BottleSpec(
        _MUSTARD_SECTIONS, mass=0.603, label_z=(0.015, 0.112), cap_z=0.156
    ),
    "bleach_cleanser": _BottleSpec(_BLEACH_SECTIONS, mass=1.131, label_z=(0.02, 0.16), cap_z=0.222),
}

# Stable rotations R_world_obj. Boxes rest on any of their six faces; the bottles stand
# or lie on one of their two broad (+-y) sides, never on a narrow one.
_BOX_RESTING = np.stack(
    [
        np.eye(3),
        rotation_x(np.pi),
        rotation_x(np.pi / 2),
        rotation_x(-np.pi / 2),
        rotation_y(np.pi / 2),
        rotation_y(-np.pi / 2),
    ]
)
_BOTTLE_RESTING = np.stack([np.eye(3), rotation_x(np.pi / 2), rotation_x(-np.pi / 2)])

# Proper symmetries of the shapes (the object frame is the box centre). A box maps
# onto itself under the half-turns about its three axes; the bottles, whose sections
# are centred rounded rectangles, under the half-turn about their axis (z). Their
# prints differ between the two sides, which a depth-based estimate cannot see.
_BOX_SYMMETRIES = np.stack([np.eye(3), rotation_x(np.pi), rotation_y(np.pi), rotation_z(np.pi)])
_BOTTLE_SYMMETRIES = np.stack([np.eye(3), rotation_z(np.pi)])


def builtin_object(name: str) -> ObjectAsset:
    """One of the built-in objects, built on first use and cached per process.

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_OBJECTS`.

    Returns
    -------
    ObjectAsset
        The shared (read-only) asset.

    Raises
    ------
    ValueError
        If ``name`` is not a built-in object.
    """
    if name not in _SPECS:
        raise ValueError(
            f"unknown built-in object {name!r}; known objects: {', '.join(BUILTIN_OBJECTS)}"
        )
    return _build(name, str(cache_dir()))


@functools.cache
def _build(name: str, cache_root: str) -> ObjectAsset:
    """Build a built-in object (``cache_root`` is part of the key only)."""
    spec = _SPECS[name]
    if isinstance(spec, _BoxSpec):
        extents = np.asarray(spec.extents, dtype=np.float64)
        atlas = box_atlas()
        surface = box_surface(extents, atlas)

        def draw() -> np.ndarray:
            return box_texture(name, extents, atlas)

        corners = np.array(np.meshgrid(*[[-e / 2, e / 2] for e in extents])).reshape(3, -1).T
        pieces = [corners]
        rotations = _BOX_RESTING
        symmetries = _BOX_SYMMETRIES
    else:
        atlas = bottle_atlas()
        sections = list(spec.sections)
        surface = lofted_surface(sections, atlas["side"], atlas["bottom"], atlas["top"])
        centre = surface.vertices.min(axis=0) / 2 + surface.vertices.max(axis=0) / 2
        surface = surface.translated(-centre)
        widest = max(sections, key=lambda s: s.a * s.b)
        ring = superellipse_ring(widest.a, widest.b, widest.exponent, 256)
        perimeter = float(np.linalg.norm(ring - np.roll(ring, 1, axis=0), axis=1).sum())
        height = sections[-1].z - sections[0].z

        def draw() -> np.ndarray:
            return bottle_texture(name, height, perimeter, spec.label_z, spec.cap_z, atlas)

        pieces = [p - centre for p in lofted_convex_pieces(sections)]
        rotations = _BOTTLE_RESTING
        symmetries = _BOTTLE_SYMMETRIES

    key = content_hash(
        _GENERATOR_VERSION, name, surface.vertices, surface.faces, surface.uvs, surface.face_uvs
    )
    entry = cached_entry(
        "builtin", f"{name}-{key}", lambda d: _write_visual(d, name, surface, draw())
    )
    mesh = surface.to_trimesh()
    if not (mesh.is_watertight and mesh.is_volume):
        raise RuntimeError(f"generated mesh of {name} is not a closed volume")  # a bug
    logger.debug("built-in %s: %d vertices, files in %s", name, len(mesh.vertices), entry)
    return ObjectAsset(
        name=name,
        mesh=mesh,
        visual_path=entry / f"{name}.obj",
        texture_path=entry / f"{name}.png",
        collision_paths=convex_pieces(pieces),
        mass=spec.mass,
        resting_rotations=rotations,
        symmetric=True,
        source="builtin",
        symmetries=symmetries,
    )


def _write_visual(
    directory: Path, name: str, surface: TexturedSurface, texture: np.ndarray
) -> None:
    """Write ``name``.png/.mtl/.obj (texture first, OBJ last) into ``directory``."""
    logger.info("drawing texture and writing visual mesh of %s", name)
    ok, png = cv2.imencode(".png", cv2.cvtColor(texture, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError(f"could not encode the texture of {name}")
    atomic_write_bytes(directory / f"{name}.png", png.tobytes())
    write_mtl(directory / f"{name}.mtl", name, texture_file=f"{name}.png")
    write_obj(
        directory / f"{name}.obj",
        surface.vertices,
        surface.faces,
        uvs=surface.uvs,
        face_uvs=surface.face_uvs,
        normals=surface.normals,
        face_normals=surface.face_normals,
        mtl_file=f"{name}.mtl",
        material=name,
        object_name=name,
    )
