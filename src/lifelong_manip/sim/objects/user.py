"""Objects from user meshes: OBJ (with MTL and texture), PLY, STL, or a URDF.

A folder per object. The YCB ``google_16k`` layout (``textured.obj`` + ``textured.mtl`` +
``texture_map.png``) works whether the folder given is ``google_16k/`` or the object
folder above it. The ground-truth mesh is moved to the object frame (bounding-box centre,
axes as in the file, z up) and converted to metres; the visual mesh is copied, moved the
same way, into the cache together with its texture; the collision shape is a V-HACD
convex decomposition; resting rotations come from ``trimesh.poses.compute_stable_poses``.
"""

from __future__ import annotations

import json
import logging
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from lifelong_manip.cache import (
    atomic_write_bytes,
    atomic_write_text,
    cached_entry,
    content_hash,
    file_hash,
)
from lifelong_manip.sim.objects.asset import ObjectAsset, solid_mass_properties
from lifelong_manip.sim.objects.collision import vhacd_pieces
from lifelong_manip.sim.objects.obj_io import copy_obj_transformed, write_mtl, write_obj

logger = logging.getLogger(__name__)

DEFAULT_DENSITY = 500.0
"""kg/m^3 used for the mass when neither a mass nor a URDF inertial is given."""

MILLIMETRE_THRESHOLD = 5.0
"""A mesh whose largest extent exceeds this many units is taken to be in millimetres."""

_VERSION = "user-v2"
_MESH_SUFFIXES = (".obj", ".ply", ".stl")
_EXPECTED = "expected one of textured.obj, *.obj, *.ply, *.stl, *.urdf"


def load_user_object(
    folder: str | Path,
    name: str | None = None,
    mass: float | None = None,
    density: float = DEFAULT_DENSITY,
    symmetric: bool = False,
    symmetries: np.ndarray | None = None,
    max_resting_poses: int = 6,
    min_resting_probability: float = 0.02,
    decomposition_resolution: int = 100_000,
) -> ObjectAsset:
    """Load an object from a folder holding a mesh or a URDF.

    Looked for in this order: ``*.urdf``, ``textured.obj``, ``*.obj``, ``*.ply``,
    ``*.stl``; then the same inside ``google_16k/``. With a URDF, pybullet loads a
    re-centred copy of it and the ground truth is the union of the base link's visual
    geometries.

    Parameters
    ----------
    folder : str or pathlib.Path
        Object folder (a mesh or URDF file is accepted too).
    name : str, optional
        Object name; default: the folder name (the one above ``google_16k``).
    mass : float, optional
        Mass, kg; default: the URDF's inertial mass, else ``density`` times the volume
        (of the convex hull if the mesh is not closed).
    density : float
        kg/m^3, see ``mass``.
    symmetric : bool
        Symmetry hint stored in the asset.
    symmetries : (k, 3, 3) float, optional
        The object's proper symmetries, rotations about the object frame's origin
        (the bounding-box centre) that map it onto itself; see
        :attr:`ObjectAsset.symmetries`. Default: the identity only.
    max_resting_poses : int
        Keep at most this many resting rotations (the most probable ones).
    min_resting_probability : float
        Drop resting rotations less probable than this (the most probable is kept).
    decomposition_resolution : int
        V-HACD voxel resolution of the collision decomposition.

    Returns
    -------
    ObjectAsset
        The object; ``source`` is the absolute path of ``folder``.

    Raises
    ------
    FileNotFoundError
        If ``folder`` does not exist.
    ValueError
        If it holds no usable mesh, or the mesh is empty, unreadable or flat.
    """
    folder = Path(folder).expanduser()
    if not folder.exists():
        raise FileNotFoundError(f"object folder {folder} does not exist ({_EXPECTED})")
    source = _find_source(folder)
    if name is None:
        named = folder.parent if folder.name == "google_16k" else folder
        name = folder.stem if folder.is_file() else named.resolve().name
    if source.suffix.lower() == ".urdf":
        geometry = _urdf_geometry(source, folder)
    else:
        geometry = _mesh_geometry(source, folder)

    scale = 1.0
    if float(np.max(geometry.mesh.extents)) > MILLIMETRE_THRESHOLD:
        scale = 0.001
        logger.warning(
            "%s: largest extent %.1f > %.0f units, assuming millimetres (x 0.001)",
            source,
            float(np.max(geometry.mesh.extents)),
            MILLIMETRE_THRESHOLD,
        )
    centre = geometry.mesh.bounds.mean(axis=0) * scale
    T_obj_link = np.diag([scale, scale, scale, 1.0])  # noqa: N806
    T_obj_link[:3, 3] = -centre
    mesh = geometry.mesh.copy()
    mesh.apply_transform(T_obj_link)
    _require_volume(mesh, source)

    if mass is None:
        mass = geometry.urdf_mass
    if mass is None:
        solid = mesh if mesh.is_volume else mesh.convex_hull
        mass = float(density * solid.volume)
        logger.info("%s: mass %.3f kg from %.0f kg/m^3", name, mass, density)
    _, inertia = solid_mass_properties(mesh, mass)

    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", name)
    key = content_hash(
        _VERSION,
        str(source.resolve()),
        file_hash(geometry.files),
        scale,
        mass,
        max_resting_poses,
        min_resting_probability,
    )

    def build(directory: Path) -> None:
        logger.info("preparing user object %s from %s", name, source)
        manifest = _write_visual(directory, safe, geometry, T_obj_link, mesh)
        manifest["resting_rotations"] = _resting_rotations(
            mesh, max_resting_poses, min_resting_probability, source
        ).tolist()
        if geometry.urdf is not None:
            urdf = directory / f"{safe}.urdf"
            _write_centred_urdf(geometry, urdf, centre / scale, mass, np.diag(inertia), scale)
            manifest["urdf"] = urdf.name
        atomic_write_text(directory / "manifest.json", json.dumps(manifest, indent=1))

    entry = cached_entry("user", f"{safe}-{key}", build)
    manifest = json.loads((entry / "manifest.json").read_text())
    rotations = np.asarray(manifest["resting_rotations"], dtype=np.float64)
    texture = manifest.get("texture")
    urdf = manifest.get("urdf")
    return ObjectAsset(
        name=name,
        mesh=mesh,
        visual_path=entry / manifest["visual"],
        texture_path=entry / texture if texture else None,
        collision_paths=vhacd_pieces(mesh, resolution=decomposition_resolution),
        mass=mass,
        resting_rotations=rotations,
        symmetric=symmetric,
        symmetries=symmetries,
        source=str(folder.resolve()),
        urdf_path=entry / urdf if urdf else None,
        urdf_scaling=scale if urdf else 1.0,
    )


# --------------------------------------------------------------------------------------
# Finding and reading the source
# --------------------------------------------------------------------------------------


def _find_source(folder: Path) -> Path:
    """The file to load from an object folder (see :func:`load_user_object`)."""
    if folder.is_file():
        if folder.suffix.lower() in (*_MESH_SUFFIXES, ".urdf"):
            return folder
        raise ValueError(f"{folder} is not a mesh or URDF file ({_EXPECTED})")
    files = sorted(p for p in folder.iterdir() if p.is_file())
    groups = [
        [p for p in files if p.suffix.lower() == ".urdf"],
        [p for p in files if p.name == "textured.obj"],
        *([p for p in files if p.suffix.lower() == suffix] for suffix in _MESH_SUFFIXES),
    ]
    for group in groups:
        if group:
            if len(group) > 1:
                logger.warning(
                    "%s holds %d candidate files, using %s", folder, len(group), group[0].name
                )
            return group[0]
    if (folder / "google_16k").is_dir():
        return _find_source(folder / "google_16k")
    raise ValueError(f"no mesh found in object folder {folder}: {_EXPECTED}")


def _read_mesh(path: Path, folder: Path) -> trimesh.Trimesh:
    """Load a mesh file as one Trimesh, keeping its visuals (texture or colours)."""
    if not path.is_file():
        raise FileNotFoundError(f"mesh file {path} named for object folder {folder} is missing")
    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as error:
        raise ValueError(f"could not read mesh {path} in {folder}: {error}") from error
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"mesh {path} in {folder} is empty or unreadable (no triangles)")
    return loaded


def _geometry_only(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Positions and triangles only, duplicate positions (texture seams) merged."""
    merged = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=True)
    if not merged.is_watertight:
        logger.info(
            "mesh with %d faces is not watertight; mass properties use its hull", len(merged.faces)
        )
    return merged


@dataclass
class _Geometry:
    """A source's geometry in its own (file or URDF link) frame and units."""

    mesh: trimesh.Trimesh  # ground truth, positions and triangles only
    files: list[Path]  # every file the result depends on (for the cache key)
    T_link_visual: np.ndarray | None = None  # (4, 4) visual source -> the frame above
    visual_obj: Path | None = None  # OBJ copied (transformed) for the visual shape, or else
    visual_mesh: trimesh.Trimesh | None = None  # this mesh, written with its texture/colour
    urdf: Path | None = None
    urdf_tree: ET.ElementTree | None = None
    urdf_mass: float | None = None


def _mesh_geometry(path: Path, folder: Path) -> _Geometry:
    loaded = _read_mesh(path, folder)
    files = [path]
    if path.suffix.lower() == ".obj":
        files += _obj_dependencies(path)
        return _Geometry(_geometry_only(loaded), files, T_link_visual=np.eye(4), visual_obj=path)
    return _Geometry(_geometry_only(loaded), files, T_link_visual=np.eye(4), visual_mesh=loaded)


def _obj_dependencies(path: Path) -> list[Path]:
    """MTL files and images an OBJ refers to (that exist)."""
    deps = []
    for line in path.read_text(errors="replace").splitlines():
        if line.startswith("mtllib"):
            mtl = path.parent / line.split(maxsplit=1)[1].strip()
            if mtl.is_file():
                deps.append(mtl)
                for mline in mtl.read_text(errors="replace").splitlines():
                    tokens = mline.split()
                    if tokens and tokens[0].lower().startswith("map_"):
                        image = mtl.parent / tokens[-1]
                        if image.is_file():
                            deps.append(image)
    return deps


# --------------------------------------------------------------------------------------
# URDF
# --------------------------------------------------------------------------------------


def _origin(element: ET.Element | None) -> np.ndarray:
    """(4, 4) transform of a URDF ``<origin xyz rpy>`` (identity if absent)."""
    pose = np.eye(4)
    origin = element.find("origin") if element is not None else None
    if origin is not None:
        pose[:3, 3] = [float(x) for x in origin.get("xyz", "0 0 0").split()]
        rpy = [float(x) for x in origin.get("rpy", "0 0 0").split()]
        pose[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # fixed-axis roll, pitch, yaw
    return pose


def _resolve_uri(filename: str, urdf: Path) -> Path:
    """File named in a URDF: relative to it, ``file://`` or ``package://pkg/...``."""
    if filename.startswith("file://"):
        return Path(filename[len("file://") :])
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://") :].partition("/")
        for base in (urdf.parent, *urdf.parents):
            for candidate in (base / rest, base / package / rest):
                if candidate.is_file():
                    return candidate
        return urdf.parent / rest
    path = Path(filename)
    return path if path.is_absolute() else urdf.parent / path


def _base_link(root: ET.Element, urdf: Path) -> ET.Element:
    links = root.findall("link")
    children = {
        j.find("child").get("link") for j in root.findall("joint") if j.find("child") is not None
    }
    roots = [link for link in links if link.get("name") not in children]
    if not roots:
        raise ValueError(f"URDF {urdf} has no root link")
    if len(links) > 1:
        logger.warning(
            "URDF %s has %d links; the ground truth is the base link %r only",
            urdf,
            len(links),
            roots[0].get("name"),
        )
    return roots[0]


def _primitive(geometry: ET.Element) -> trimesh.Trimesh | None:
    if (box := geometry.find("box")) is not None:
        return trimesh.creation.box([float(x) for x in box.get("size").split()])
    if (cylinder := geometry.find("cylinder")) is not None:
        return trimesh.creation.cylinder(
            float(cylinder.get("radius")), float(cylinder.get("length")), sections=48
        )
    if (sphere := geometry.find("sphere")) is not None:
        return trimesh.creation.icosphere(3, float(sphere.get("radius")))
    return None


def _urdf_geometry(urdf: Path, folder: Path) -> _Geometry:
    try:
        tree = ET.parse(urdf)
    except ET.ParseError as error:
        raise ValueError(f"could not parse URDF {urdf} in {folder}: {error}") from error
    base = _base_link(tree.getroot(), urdf)
    elements = base.findall("visual") or base.findall("collision")
    parts, files, obj_visuals = [], [urdf], []
    for element in elements:
        geometry = element.find("geometry")
        if geometry is None:
            continue
        T_link_geom = _origin(element)  # noqa: N806
        mesh_element = geometry.find("mesh")
        if mesh_element is not None:
            path = _resolve_uri(mesh_element.get("filename", ""), urdf)
            loaded = _read_mesh(path, folder)
            scale = [float(x) for x in mesh_element.get("scale", "1 1 1").split()]
            T_link_geom = T_link_geom @ np.diag([*scale, 1.0])  # noqa: N806
            files.append(path)
            if path.suffix.lower() == ".obj":
                files += _obj_dependencies(path)
                obj_visuals.append((path, T_link_geom))
            part = _geometry_only(loaded)
        else:
            part = _primitive(geometry)
            if part is None:
                continue
        part.apply_transform(T_link_geom)
        parts.append(part)
    if not parts:
        raise ValueError(
            f"URDF {urdf} in {folder} names no geometry for its base link ({_EXPECTED})"
        )
    mesh = parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)
    result = _Geometry(mesh, files, urdf=urdf, urdf_tree=tree)
    if len(parts) == 1 and len(obj_visuals) == 1:
        result.visual_obj, result.T_link_visual = obj_visuals[0]
    else:
        result.visual_mesh, result.T_link_visual = mesh, np.eye(4)
    inertial = base.find("inertial")
    if inertial is not None and inertial.find("mass") is not None:
        result.urdf_mass = float(inertial.find("mass").get("value"))
    return result


def _set_xyz(element: ET.Element, offset: np.ndarray) -> None:
    """Shift (or create) the ``<origin>`` of ``element`` by ``offset``."""
    origin = element.find("origin")
    if origin is None:
        origin = ET.SubElement(element, "origin", {"xyz": "0 0 0", "rpy": "0 0 0"})
    xyz = np.array([float(x) for x in origin.get("xyz", "0 0 0").split()]) + offset
    origin.set("xyz", " ".join(f"{v:.9g}" for v in xyz))


def _write_centred_urdf(
    geometry: _Geometry,
    path: Path,
    centre: np.ndarray,
    mass: float,
    inertia_diagonal: np.ndarray,
    scale: float,
) -> None:
    """Copy of the URDF whose base link frame is the object frame.

    Every origin of the base link and of the joints leaving it moves by ``-centre``
    (file units); mesh file names become absolute. The base inertial is replaced by one
    at the object frame origin (see :attr:`ObjectAsset.inertia`) with ``mass`` (kg) and
    ``inertia_diagonal`` (kg m^2, object axes), so that pybullet's base pose is the
    object pose.
    """
    tree = geometry.urdf_tree
    root = tree.getroot()
    base = _base_link(root, geometry.urdf)
    for element in base:
        if element.tag in ("visual", "collision"):
            _set_xyz(element, -centre)
    for joint in root.findall("joint"):
        parent = joint.find("parent")
        if parent is not None and parent.get("link") == base.get("name"):
            _set_xyz(joint, -centre)
    for mesh in root.iter("mesh"):
        mesh.set("filename", str(_resolve_uri(mesh.get("filename", ""), geometry.urdf).resolve()))
    for old in base.findall("inertial"):
        base.remove(old)
    inertial = ET.SubElement(base, "inertial")
    ET.SubElement(inertial, "origin", {"xyz": "0 0 0", "rpy": "0 0 0"})
    ET.SubElement(inertial, "mass", {"value": f"{mass:.9g}"})
    # In file units: pybullet scales lengths by globalScaling but not the inertia tensor
    # (create_object_body sets the tensor again anyway).
    ixx, iyy, izz = np.asarray(inertia_diagonal) / scale**2
    moments = {"ixx": ixx, "iyy": iyy, "izz": izz, "ixy": 0.0, "ixz": 0.0, "iyz": 0.0}
    ET.SubElement(inertial, "inertia", {k: f"{v:.9g}" for k, v in moments.items()})
    ET.indent(tree)
    atomic_write_bytes(path, ET.tostring(root, encoding="utf-8", xml_declaration=True))


# --------------------------------------------------------------------------------------
# Visual mesh and resting poses
# --------------------------------------------------------------------------------------


def _write_visual(
    directory: Path,
    stem: str,
    geometry: _Geometry,
    T_obj_link: np.ndarray,  # noqa: N803
    mesh: trimesh.Trimesh,
) -> dict:
    """Write the visual OBJ (+ MTL, texture) in the object frame; returns the manifest."""
    if geometry.visual_obj is not None:
        copied = copy_obj_transformed(
            geometry.visual_obj, directory / f"{stem}.obj", T_obj_link @ geometry.T_link_visual
        )
        texture = copied.texture_paths[0].name if copied.texture_paths else None
        return {"visual": copied.obj_path.name, "texture": texture}

    source = geometry.visual_mesh
    visual = source.visual if source is not None else None
    mtl, texture = f"{stem}.mtl", None
    if (
        source is not None
        and getattr(visual, "kind", None) == "texture"
        and visual.uv is not None
        and getattr(visual.material, "image", None) is not None
    ):
        # Per-vertex UVs of the loaded mesh (seams already split by the loader).
        texture = f"{stem}_texture.png"
        image = np.asarray(visual.material.image.convert("RGB"))
        ok, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        if not ok:
            raise RuntimeError(f"could not encode the texture of {stem}")
        atomic_write_bytes(directory / texture, png.tobytes())
        vertices = trimesh.transform_points(source.vertices, T_obj_link @ geometry.T_link_visual)
        write_mtl(directory / mtl, stem, texture_file=texture)
        write_obj(
            directory / f"{stem}.obj",
            vertices,
            source.faces,
            uvs=visual.uv,
            face_uvs=source.faces,
            mtl_file=mtl,
            material=stem,
        )
    else:
        colour = (0.7, 0.7, 0.7)
        if source is not None and getattr(visual, "kind", None) in ("vertex", "face"):
            colour = tuple(float(c) / 255.0 for c in visual.main_color[:3])
        write_mtl(directory / mtl, stem, diffuse=colour)
        write_obj(directory / f"{stem}.obj", mesh.vertices, mesh.faces, mtl_file=mtl, material=stem)
    return {"visual": f"{stem}.obj", "texture": texture}


def _require_volume(mesh: trimesh.Trimesh, source: Path) -> None:
    """Raise ValueError unless the mesh's convex hull has a volume (it can rest on a table)."""
    try:
        volume = mesh.convex_hull.volume
    except Exception:  # qhull refuses flat or degenerate point sets
        volume = 0.0
    if not volume > 1e-12:
        raise ValueError(f"mesh {source} is flat or degenerate: it encloses no volume")


def _resting_rotations(
    mesh: trimesh.Trimesh, max_poses: int, min_probability: float, source: Path
) -> np.ndarray:
    """Most probable stable rotations ``R_world_obj`` (k, 3, 3) of a mesh on a plane.

    The centre of mass is the object frame origin, as for the pybullet body. The yaw of
    each rotation is arbitrary (as trimesh returns it).
    """
    transforms, probabilities = trimesh.poses.compute_stable_poses(mesh, center_mass=np.zeros(3))
    rotations = np.asarray(transforms)[:, :3, :3]
    probabilities = np.asarray(probabilities)
    # Most probable first; among (nearly) equally probable ones the closest to the file's
    # own upright pose first, so that e.g. a can stands rather than stands on its head.
    angle = np.arccos(np.clip((np.trace(rotations, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0))
    order = np.lexsort((angle, -np.round(probabilities, 3)))
    keep = [i for i in order if probabilities[i] >= min_probability][:max_poses] or [order[0]]
    logger.debug(
        "%s: %d resting poses, probabilities %s",
        source,
        len(keep),
        np.round(probabilities[keep], 3),
    )
    return rotations[keep]
