"""Procedural object geometry: subdivided boxes and lofted superellipse bottles.

Both builders return a :class:`TexturedSurface`: a closed triangle mesh whose vertex
positions are shared between faces (so the geometry is watertight), plus texture
coordinates and normals indexed per face corner (so the texture may have seams).
Coordinates are metres in the frame the builder documents; the caller moves them to
the object frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh


@dataclass(frozen=True)
class UVRect:
    """Axis-aligned rectangle of a texture atlas in UV coordinates (v = 0 at the bottom).

    Attributes
    ----------
    u0, v0, u1, v1 : float
        Lower-left and upper-right corners, in [0, 1].
    """

    u0: float
    v0: float
    u1: float
    v1: float

    def map(self, s: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Map local coordinates ``(s, t)`` in [0, 1]^2 into the rectangle.

        Parameters
        ----------
        s, t : (n,) float ndarray
            Horizontal and vertical local coordinates.

        Returns
        -------
        (n, 2) float64 ndarray
            UV coordinates.
        """
        u = self.u0 + np.asarray(s, dtype=np.float64) * (self.u1 - self.u0)
        v = self.v0 + np.asarray(t, dtype=np.float64) * (self.v1 - self.v0)
        return np.column_stack([u, v])


@dataclass(frozen=True)
class TexturedSurface:
    """Closed triangle mesh with per-corner texture coordinates and normals.

    Attributes
    ----------
    vertices : (V, 3) float64 ndarray
        Positions, metres; shared by all faces touching them.
    faces : (F, 3) int64 ndarray
        Triangles (indices into ``vertices``), counter-clockwise seen from outside.
    uvs : (T, 2) float64 ndarray
        Texture coordinates in [0, 1], OBJ convention (v = 0 at the image bottom).
    face_uvs : (F, 3) int64 ndarray
        Per-corner indices into ``uvs``.
    normals : (N, 3) float64 ndarray
        Unit shading normals.
    face_normals : (F, 3) int64 ndarray
        Per-corner indices into ``normals``.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray
    face_uvs: np.ndarray
    normals: np.ndarray
    face_normals: np.ndarray

    def to_trimesh(self) -> trimesh.Trimesh:
        """Geometry only, as a trimesh (vertices shared, so watertight if closed)."""
        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)

    def translated(self, offset: np.ndarray) -> TexturedSurface:
        """Copy with every position moved by ``offset`` ((3,) float, metres)."""
        moved = self.vertices + np.asarray(offset, dtype=np.float64).reshape(1, 3)
        return TexturedSurface(
            moved, self.faces, self.uvs, self.face_uvs, self.normals, self.face_normals
        )


# --------------------------------------------------------------------------------------
# Boxes
# --------------------------------------------------------------------------------------

BOX_FACES = ("front", "back", "right", "left", "top", "bottom")
"""Names of the six faces of a box, in the order of :data:`BOX_FACE_AXES`."""

BOX_FACE_AXES = {
    # name: (outward normal, texture "up" direction); texture "right" = up x normal.
    "front": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "back": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "right": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "top": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "bottom": ((0.0, 0.0, -1.0), (0.0, -1.0, 0.0)),
}
"""Outward normal and texture-up axis of each box face, in the box frame."""


def box_face_size(extents: np.ndarray, face: str) -> tuple[float, float]:
    """Width (texture right) and height (texture up) of a box face, metres."""
    normal, up = (np.asarray(a) for a in BOX_FACE_AXES[face])
    right = np.cross(up, normal)
    return float(np.abs(right) @ extents), float(np.abs(up) @ extents)


def box_surface(
    extents: np.ndarray,
    atlas: dict[str, UVRect],
    cell_size: float = 0.02,
) -> TexturedSurface:
    """Box centred at the origin, each face a grid of cells and one atlas rectangle.

    Parameters
    ----------
    extents : (3,) float ndarray
        Edge lengths along x, y, z, metres.
    atlas : dict of str to UVRect
        Texture rectangle of each face in :data:`BOX_FACES`. The rectangle's right/up
        directions are the face's axes in :data:`BOX_FACE_AXES` (text reads upright on
        the side faces when the box stands on its bottom).
    cell_size : float
        Target edge length of the grid cells, metres (at least 2 cells per edge).

    Returns
    -------
    TexturedSurface
        The box in its own frame (centre at the origin, axes along the edges).
    """
    extents = np.asarray(extents, dtype=np.float64)
    cells = np.maximum(2, np.ceil(extents / cell_size).astype(int))
    positions, uvs, faces, normals = [], [], [], []
    offset = 0
    for face_index, face in enumerate(BOX_FACES):
        normal, up = (np.asarray(a, dtype=np.float64) for a in BOX_FACE_AXES[face])
        right = np.cross(up, normal)
        n_u, n_v = int(np.abs(right) @ cells), int(np.abs(up) @ cells)
        half_u, half_v = np.abs(right) @ extents / 2, np.abs(up) @ extents / 2
        s, t = np.meshgrid(np.linspace(0.0, 1.0, n_u + 1), np.linspace(0.0, 1.0, n_v + 1))
        s, t = s.ravel(), t.ravel()  # row-major: index = row * (n_u + 1) + column
        centre = normal * (np.abs(normal) @ extents / 2)
        points = centre + np.outer((2 * s - 1) * half_u, right) + np.outer((2 * t - 1) * half_v, up)
        positions.append(points)
        uvs.append(atlas[face].map(s, t))
        row, col = np.meshgrid(np.arange(n_v), np.arange(n_u), indexing="ij")
        p00 = (row * (n_u + 1) + col).ravel() + offset
        p10, p01 = p00 + 1, p00 + n_u + 1
        p11 = p01 + 1
        # right x up = normal, so (p00, p10, p11) is counter-clockwise seen from outside.
        faces.append(
            np.concatenate([np.column_stack([p00, p10, p11]), np.column_stack([p00, p11, p01])])
        )
        normals.append(np.full(2 * len(p00), face_index))
        offset += len(points)
    corners = np.concatenate(faces)
    all_points = np.concatenate(positions)
    # Points on shared edges are computed once per face: merge them into one vertex.
    _, first, inverse = np.unique(
        np.round(all_points, 9), axis=0, return_index=True, return_inverse=True
    )
    return TexturedSurface(
        vertices=all_points[first],
        faces=inverse.reshape(-1)[corners],
        uvs=np.concatenate(uvs),
        face_uvs=corners,
        normals=np.array([BOX_FACE_AXES[f][0] for f in BOX_FACES], dtype=np.float64),
        face_normals=np.repeat(np.concatenate(normals)[:, None], 3, axis=1),
    )


# --------------------------------------------------------------------------------------
# Lofted bottles
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Section:
    """Horizontal superellipse cross-section ``|x/a|^n + |y/b|^n = 1`` at height ``z``.

    Attributes
    ----------
    z : float
        Height, metres.
    a, b : float
        Semi-axes along x and y, metres.
    exponent : float
        Superellipse exponent n (2: ellipse; larger: rounded rectangle).
    """

    z: float
    a: float
    b: float
    exponent: float = 2.0


def superellipse_ring(a: float, b: float, exponent: float, count: int) -> np.ndarray:
    """Points of a superellipse, evenly spaced by arc length, counter-clockwise.

    The first point lies half a spacing after the +x axis. For ``count`` divisible by 4
    the ring is exactly mirror-symmetric about both axes and has an edge (not a vertex)
    across each axis: a flat facet to lie on.

    Parameters
    ----------
    a, b : float
        Semi-axes along x and y.
    exponent : float
        Superellipse exponent (>= 2 keeps the ring convex).
    count : int
        Number of points, a multiple of 4.

    Returns
    -------
    (count, 2) float64 ndarray
        x, y of the points.
    """
    if count % 4:
        raise ValueError(f"count must be a multiple of 4, got {count}")
    # First quadrant, sampled by arc length on a dense polyline, then mirrored.
    theta = np.linspace(0.0, np.pi / 2, 2049)
    power = 2.0 / exponent
    dense = np.column_stack([a * np.cos(theta) ** power, b * np.sin(theta) ** power])
    length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    quarter = count // 4
    targets = (np.arange(quarter) + 0.5) * length[-1] / quarter
    t = np.interp(targets, length, theta)
    q1 = np.column_stack([a * np.cos(t) ** power, b * np.sin(t) ** power])
    q2 = q1[::-1] * [-1.0, 1.0]
    return np.vstack([q1, q2, -q1, -q2])


def lofted_surface(
    sections: list[Section],
    side: UVRect,
    bottom: UVRect,
    top: UVRect,
    segments: int = 64,
) -> TexturedSurface:
    """Closed surface through stacked superellipse rings, capped flat at both ends.

    Parameters
    ----------
    sections : list of Section
        Cross-sections from bottom to top (``z`` non-decreasing; two sections at the same
        height make a horizontal step such as the rim of a cap).
    side : UVRect
        Atlas rectangle of the side: u = arc-length fraction counter-clockwise from the
        +x axis (u = 0.25 faces +y, u = 0.75 faces -y), v = height fraction.
    bottom, top : UVRect
        Atlas rectangles of the two flat caps (planar projection, x right, y up, seen
        from above).
    segments : int
        Points per ring, a multiple of 4.

    Returns
    -------
    TexturedSurface
        The surface in the sections' frame.
    """
    z = np.array([s.z for s in sections], dtype=np.float64)
    if len(sections) < 2 or np.any(np.diff(z) < 0):
        raise ValueError("need at least two sections with non-decreasing z")
    m = segments
    rings = [superellipse_ring(s.a, s.b, s.exponent, m) for s in sections]
    ring_points = np.concatenate(
        [np.column_stack([r, np.full(m, s.z)]) for r, s in zip(rings, sections, strict=True)]
    )
    k = len(sections)
    bottom_centre, top_centre = k * m, k * m + 1
    vertices = np.vstack([ring_points, [0.0, 0.0, z[0]], [0.0, 0.0, z[-1]]])

    # Side quads between rings i and i + 1, split into two triangles.
    i, j = np.meshgrid(np.arange(k - 1), np.arange(m), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a, b = i * m + j, i * m + (j + 1) % m
    c, d = b + m, a + m
    side_faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    # Texture: an (m + 1)-column grid per ring so that the seam at u = 0 / u = 1 is split.
    height = z[-1] - z[0]
    cols, rows = np.meshgrid(np.arange(m + 1) / m, (z - z[0]) / height)
    side_uv = side.map(cols.ravel(), rows.ravel())
    ua, ub = i * (m + 1) + j, i * (m + 1) + j + 1
    uc, ud = ub + m + 1, ua + m + 1
    side_face_uvs = np.concatenate([np.column_stack([ua, ub, uc]), np.column_stack([ua, uc, ud])])

    # Flat caps as triangle fans around the centre points.
    jj = np.arange(m)
    bottom_faces = np.column_stack([np.full(m, bottom_centre), (jj + 1) % m, jj])
    top_ring = (k - 1) * m
    top_faces = np.column_stack([np.full(m, top_centre), top_ring + jj, top_ring + (jj + 1) % m])

    def cap_uvs(rect: UVRect, ring: np.ndarray, section: Section) -> np.ndarray:
        local = ring / np.array([section.a, section.b]) * 0.5 + 0.5
        return rect.map(np.append(local[:, 0], 0.5), np.append(local[:, 1], 0.5))

    n_side = len(side_uv)
    bottom_uv = cap_uvs(bottom, rings[0], sections[0])
    top_uv = cap_uvs(top, rings[-1], sections[-1])
    bottom_face_uvs = np.column_stack([np.full(m, n_side + m), n_side + (jj + 1) % m, n_side + jj])
    t0 = n_side + m + 1
    top_face_uvs = np.column_stack([np.full(m, t0 + m), t0 + jj, t0 + (jj + 1) % m])

    # Smooth normals on the side, flat ones on the caps.
    side_mesh = trimesh.Trimesh(vertices, side_faces, process=False)
    side_normals = side_mesh.vertex_normals
    n_normals = len(side_normals)
    normals = np.vstack([side_normals, [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])

    return TexturedSurface(
        vertices=vertices,
        faces=np.concatenate([side_faces, bottom_faces, top_faces]).astype(np.int64),
        uvs=np.vstack([side_uv, bottom_uv, top_uv]),
        face_uvs=np.concatenate([side_face_uvs, bottom_face_uvs, top_face_uvs]).astype(np.int64),
        normals=normals,
        face_normals=np.concatenate(
            [side_faces, np.full((m, 3), n_normals), np.full((m, 3), n_normals + 1)]
        ).astype(np.int64),
    )


def lofted_convex_pieces(sections: list[Section], segments: int = 32) -> list[np.ndarray]:
    """Convex decomposition of a lofted surface: one hull per pair of adjacent rings.

    Each slab between two adjacent convex rings (superellipse exponent >= 2) is close to
    convex, so its hull deviates from the surface by far less than a millimetre for the
    built-in bottles; a horizontal step (two sections at one height) needs no piece of
    its own.

    Parameters
    ----------
    sections : list of Section
        As for :func:`lofted_surface`.
    segments : int
        Points per ring of the pieces (fewer than the visual mesh keeps the hulls cheap).

    Returns
    -------
    list of (2 * segments, 3) float64 ndarray
        Points of each convex piece; pairs of sections at the same height are skipped.
    """
    pieces = []
    for lower, upper in zip(sections[:-1], sections[1:], strict=True):
        if upper.z - lower.z < 1e-9:
            continue
        rings = [
            np.column_stack(
                [superellipse_ring(s.a, s.b, s.exponent, segments), np.full(segments, s.z)]
            )
            for s in (lower, upper)
        ]
        pieces.append(np.vstack(rings))
    return pieces
