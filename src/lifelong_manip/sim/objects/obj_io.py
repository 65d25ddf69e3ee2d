"""Minimal Wavefront OBJ/MTL writing and rewriting.

The writer keeps positions, texture coordinates and normals as separate index spaces
(``f v/vt/vn``), so a mesh can share its vertex positions (watertight geometry) while
the texture has seams. trimesh's exporter would duplicate the vertices instead.
"""

from __future__ import annotations

import io
import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lifelong_manip.cache import atomic_write_text

logger = logging.getLogger(__name__)


def _block(prefix: str, array: np.ndarray, fmt: str) -> str:
    """Format the rows of ``array`` as OBJ statements ``prefix <fmt>``."""
    if len(array) == 0:
        return ""
    buffer = io.StringIO()
    np.savetxt(buffer, array, fmt=f"{prefix} {fmt}")
    return buffer.getvalue()


def obj_text(
    vertices: np.ndarray,
    faces: np.ndarray,
    uvs: np.ndarray | None = None,
    face_uvs: np.ndarray | None = None,
    normals: np.ndarray | None = None,
    face_normals: np.ndarray | None = None,
    mtl_file: str | None = None,
    material: str | None = None,
    object_name: str | None = None,
) -> str:
    """OBJ file contents of a triangle mesh.

    Parameters
    ----------
    vertices : (V, 3) float ndarray
        Vertex positions.
    faces : (F, 3) int ndarray
        Triangles as 0-based indices into ``vertices``, counter-clockwise seen from outside.
    uvs : (T, 2) float ndarray, optional
        Texture coordinates, OBJ convention (v = 0 at the bottom of the image).
    face_uvs : (F, 3) int ndarray, optional
        Per-corner 0-based indices into ``uvs``; required with ``uvs``.
    normals : (N, 3) float ndarray, optional
        Unit normals.
    face_normals : (F, 3) int ndarray, optional
        Per-corner 0-based indices into ``normals``; required with ``normals``.
    mtl_file : str, optional
        File name written in the ``mtllib`` statement.
    material : str, optional
        Material used by all faces (``usemtl``).
    object_name : str, optional
        Name written in an ``o`` statement.

    Returns
    -------
    str
        The OBJ text.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    columns = [faces + 1]
    corner = "%d"
    parts = ["# written by lifelong_manip.sim.objects.obj_io\n"]
    if mtl_file:
        parts.append(f"mtllib {mtl_file}\n")
    if object_name:
        parts.append(f"o {object_name}\n")
    parts.append(_block("v", vertices, "%.6f %.6f %.6f"))
    if uvs is not None:
        if face_uvs is None:
            raise ValueError("face_uvs are required with uvs")
        parts.append(_block("vt", np.asarray(uvs, dtype=np.float64), "%.6f %.6f"))
        columns.append(np.asarray(face_uvs, dtype=np.int64) + 1)
        corner += "/%d"
    if normals is not None:
        if face_normals is None:
            raise ValueError("face_normals are required with normals")
        parts.append(_block("vn", np.asarray(normals, dtype=np.float64), "%.5f %.5f %.5f"))
        columns.append(np.asarray(face_normals, dtype=np.int64) + 1)
        corner += "//%d" if uvs is None else "/%d"
    if material:
        parts.append(f"usemtl {material}\n")
    # Interleave the index spaces corner by corner: (F, 3, k) -> (F, 3k).
    corners = np.stack(columns, axis=-1).reshape(len(faces), -1)
    parts.append(_block("f", corners, " ".join([corner] * 3)))
    return "".join(parts)


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray, **kwargs) -> Path:
    """Write a mesh as an OBJ file atomically; see :func:`obj_text` for the arguments.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    atomic_write_text(Path(path), obj_text(vertices, faces, **kwargs))
    return Path(path)


def write_mtl(
    path: Path,
    material: str,
    texture_file: str | None = None,
    diffuse: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> Path:
    """Write a one-material MTL file atomically.

    Parameters
    ----------
    path : pathlib.Path
        Destination ``.mtl`` file.
    material : str
        Material name (``newmtl``).
    texture_file : str, optional
        Diffuse texture file name relative to the MTL file (``map_Kd``).
    diffuse : tuple of 3 float
        Diffuse RGB colour in [0, 1]; multiplies the texture.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    r, g, b = diffuse
    lines = [
        f"newmtl {material}",
        "Ka 1.000000 1.000000 1.000000",
        f"Kd {r:.6f} {g:.6f} {b:.6f}",
        "Ks 0.050000 0.050000 0.050000",
        "Ns 10.000000",
        "d 1.000000",
        "illum 2",
    ]
    if texture_file:
        lines.append(f"map_Kd {texture_file}")
    atomic_write_text(Path(path), "\n".join(lines) + "\n")
    return Path(path)


@dataclass(frozen=True)
class CopiedObj:
    """Result of :func:`copy_obj_transformed`.

    Attributes
    ----------
    obj_path : pathlib.Path
        The written OBJ.
    texture_paths : list of pathlib.Path
        Diffuse textures (``map_Kd``) copied beside it, in order of appearance.
    """

    obj_path: Path
    texture_paths: list[Path]


def copy_obj_transformed(src: Path, dst: Path, transform: np.ndarray) -> CopiedObj:
    """Copy an OBJ with its MTL files and textures, moving positions by an affine map.

    Everything except the ``v`` and ``vn`` statements is kept verbatim (texture
    coordinates, groups, materials), so a textured mesh keeps its look. MTL files and the
    images they reference are copied into ``dst``'s directory, the image references
    reduced to file names.

    Parameters
    ----------
    src : pathlib.Path
        Source OBJ file.
    dst : pathlib.Path
        Destination OBJ file; its directory must exist and should be private to this copy.
    transform : (4, 4) float ndarray
        Affine map ``p_dst = A p_src + t`` (``A`` = ``transform[:3, :3]``, e.g. a rotation
        times a scale); normals are mapped by the inverse transpose of ``A``.

    Returns
    -------
    CopiedObj
        Written OBJ path and copied texture paths.
    """
    src, dst = Path(src), Path(dst)
    transform = np.asarray(transform, dtype=np.float64).reshape(4, 4)
    linear, offset = transform[:3, :3], transform[:3, 3]
    normal_map = np.linalg.inv(linear).T
    out_lines: list[str] = []
    textures: list[Path] = []
    with open(src, encoding="utf-8", errors="replace") as stream:
        for line in stream:
            stripped = line.strip()
            keyword = stripped.split(maxsplit=1)[0] if stripped else ""
            if keyword in ("v", "vn"):
                values = stripped.split()[1:]
                xyz = np.array([float(x) for x in values[:3]])
                if keyword == "v":
                    xyz = linear @ xyz + offset
                    rest = " ".join(values[3:])  # optional per-vertex colour
                    out_lines.append(f"v {xyz[0]:.6f} {xyz[1]:.6f} {xyz[2]:.6f} {rest}".rstrip())
                else:
                    xyz = normal_map @ xyz
                    xyz /= max(np.linalg.norm(xyz), 1e-12)
                    out_lines.append(f"vn {xyz[0]:.5f} {xyz[1]:.5f} {xyz[2]:.5f}")
            elif keyword == "mtllib":
                mtl_src = src.parent / stripped.split(maxsplit=1)[1]
                if mtl_src.is_file():
                    textures += _copy_mtl(mtl_src, dst.parent / mtl_src.name)
                    out_lines.append(f"mtllib {mtl_src.name}")
                else:
                    logger.warning("%s names a missing material file %s", src, mtl_src)
            else:
                out_lines.append(line.rstrip("\n"))
    atomic_write_text(dst, "\n".join(out_lines) + "\n")
    return CopiedObj(dst, textures)


def _copy_mtl(src: Path, dst: Path) -> list[Path]:
    """Copy an MTL file and its texture maps into ``dst``'s directory."""
    out_lines = []
    diffuse: list[Path] = []
    with open(src, encoding="utf-8", errors="replace") as stream:
        for line in stream:
            tokens = line.split()
            if tokens and tokens[0].lower().startswith(("map_", "bump", "disp", "decal", "norm")):
                # The file name is the last token; options such as "-s 1 1 1" may precede.
                image_src = src.parent / tokens[-1].replace("\\", "/")
                if image_src.is_file():
                    image_dst = dst.parent / image_src.name
                    if not image_dst.exists():
                        shutil.copyfile(image_src, image_dst)
                    if tokens[0].lower() == "map_kd":
                        diffuse.append(image_dst)
                    line = " ".join(tokens[:-1] + [image_src.name]) + "\n"
                else:
                    logger.warning("%s names missing texture %s", src, image_src)
                    continue
            out_lines.append(line.rstrip("\n"))
    atomic_write_text(dst, "\n".join(out_lines) + "\n")
    return diffuse


def read_obj_parts(path: Path) -> list[np.ndarray]:
    """Vertex positions of each object (``o`` statement) of an OBJ, e.g. V-HACD output.

    Parameters
    ----------
    path : pathlib.Path
        OBJ file.

    Returns
    -------
    list of (n_i, 3) float64 ndarray
        Positions per object, in file order; vertices before the first ``o`` form a part.
    """
    parts: list[list[list[float]]] = [[]]
    with open(path, encoding="utf-8", errors="replace") as stream:
        for line in stream:
            if line.startswith("o "):
                if parts[-1]:
                    parts.append([])
            elif line.startswith("v "):
                parts[-1].append([float(x) for x in line.split()[1:4]])
    return [np.asarray(part, dtype=np.float64) for part in parts if part]
