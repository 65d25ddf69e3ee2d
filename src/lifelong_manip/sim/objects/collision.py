"""Convex decompositions for collision, cached on disk by a hash of the geometry.

A decomposition is a list of OBJ files, each holding one convex hull in the object
frame; pybullet turns each into a convex collision shape of a compound.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet
import trimesh
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from lifelong_manip.cache import cached_entry, content_hash
from lifelong_manip.sim.objects.obj_io import read_obj_parts, write_obj

logger = logging.getLogger(__name__)

_PIECES_VERSION = "pieces-v2"
_VHACD_VERSION = "vhacd-v2"

COLLISION_MARGIN = 0.001
"""pybullet's collision margin of convex mesh shapes, m: the contact surface lies this far
outside the hull, so the written hulls are shrunk by it to keep objects on the table."""


def _shrunk_hull(points: np.ndarray, margin: float) -> trimesh.Trimesh | None:
    """Convex hull of ``points`` with every face moved inward by ``margin``.

    Returns ``None`` for a degenerate (flat) point set. A piece thinner than about
    ``2 * margin`` is returned unshrunk.
    """
    try:
        hull = ConvexHull(points)
    except QhullError:
        return None
    if hull.volume <= 1e-12:
        return None
    interior = points[hull.vertices].mean(axis=0)
    equations = hull.equations.copy()  # rows (n, d) with n . x + d <= 0 inside
    equations[:, 3] += margin
    if margin > 0 and np.all(equations[:, :3] @ interior + equations[:, 3] < -1e-6):
        corners = HalfspaceIntersection(equations, interior).intersections
        try:
            shrunk = trimesh.convex.convex_hull(corners)
            if shrunk.volume > 1e-12:
                return shrunk
        except Exception:  # pragma: no cover - qhull corner cases of tiny pieces
            pass
    return trimesh.convex.convex_hull(points[hull.vertices])


def _piece_paths(directory: Path) -> list[Path]:
    return sorted(directory.glob("piece_*.obj"))


def _write_hulls(directory: Path, point_sets: list[np.ndarray]) -> None:
    """Write the margin-shrunk convex hull of each point set as ``piece_NNN.obj``."""
    written = 0
    for points in point_sets:
        if len(points) < 4:
            continue
        hull = _shrunk_hull(np.asarray(points, dtype=np.float64), COLLISION_MARGIN)
        if hull is None:
            logger.debug("skipping a degenerate convex piece of %d points", len(points))
            continue
        write_obj(directory / f"piece_{written:03d}.obj", hull.vertices, hull.faces)
        written += 1
    if written == 0:
        raise ValueError("convex decomposition produced no valid piece")


def convex_pieces(point_sets: list[np.ndarray]) -> list[Path]:
    """Cache the convex hulls of given point sets (a known decomposition).

    Parameters
    ----------
    point_sets : list of (n_i, 3) float ndarray
        Points of each piece, object frame, metres.

    Returns
    -------
    list of pathlib.Path
        One OBJ per piece.
    """
    arrays = [np.asarray(p, dtype=np.float64) for p in point_sets]
    key = content_hash(_PIECES_VERSION, *arrays)
    entry = cached_entry("collision", key, lambda d: _write_hulls(d, arrays))
    return _piece_paths(entry)


@contextlib.contextmanager
def _silenced_stdout() -> Iterator[None]:
    """Redirect the process-level stdout (fd 1) to /dev/null; V-HACD prints to it."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no usable fd 1
        yield
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def vhacd_pieces(
    mesh: trimesh.Trimesh,
    resolution: int = 100_000,
    max_vertices_per_hull: int = 64,
) -> list[Path]:
    """Convex decomposition of a mesh with pybullet's built-in V-HACD, cached.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Geometry, object frame, metres.
    resolution : int
        V-HACD voxel resolution (higher: finer and slower; 100k takes seconds).
    max_vertices_per_hull : int
        Maximum number of vertices per convex piece.

    Returns
    -------
    list of pathlib.Path
        One OBJ per convex piece. Falls back to the mesh's convex hull (with a warning)
        if V-HACD fails.
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    key = content_hash(_VHACD_VERSION, vertices, faces, resolution, max_vertices_per_hull)

    def build(directory: Path) -> None:
        logger.info("convex decomposition (V-HACD) of a %d-vertex mesh", len(vertices))
        source = write_obj(directory / "input.obj", vertices, faces)
        output, log = directory / "vhacd.obj", directory / "vhacd.log"
        parts: list[np.ndarray] = []
        try:
            with _silenced_stdout():
                pybullet.vhacd(
                    str(source),
                    str(output),
                    str(log),
                    resolution=resolution,
                    maxNumVerticesPerCH=max_vertices_per_hull,
                )
            if output.exists():
                parts = read_obj_parts(output)
        except Exception as error:
            logger.warning("V-HACD failed on %d-vertex mesh: %s", len(vertices), error)
        if not parts:
            logger.warning("V-HACD gave no pieces; using the convex hull for collision")
            parts = [vertices]
        _write_hulls(directory, parts)
        for path in (source, output, log):
            path.unlink(missing_ok=True)

    return _piece_paths(cached_entry("collision", key, build))
