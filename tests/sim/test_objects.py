"""Tests of the simulation objects: built-ins, user meshes, pybullet bodies, cache."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pybullet
import pytest
import trimesh

from lifelong_manip.cache import cached_entry
from lifelong_manip.sim.objects import (
    BUILTIN_OBJECTS,
    ObjectAsset,
    builtin_object,
    create_object_body,
    get_object_pose,
    load_objects,
    load_user_object,
    set_object_pose,
)
from lifelong_manip.sim.objects.obj_io import write_mtl, write_obj
from lifelong_manip.sim.objects.shapes import BOX_FACE_AXES, BOX_FACES, UVRect, box_surface
from lifelong_manip.sim.objects.textures import box_atlas, box_texture

EXPECTED_EXTENTS = {
    "cracker_box": (0.16, 0.06, 0.21),
    "sugar_box": (0.09, 0.045, 0.175),
    "mustard_bottle": (0.095, 0.06, 0.19),
    "bleach_cleanser": (0.10, 0.07, 0.25),
}
EXPECTED_MASS = {
    "cracker_box": 0.41,
    "sugar_box": 0.51,
    "mustard_bottle": 0.6,
    "bleach_cleanser": 1.1,
}
BOTTLES = ("mustard_bottle", "bleach_cleanser")


@pytest.fixture(scope="session", autouse=True)
def object_cache(tmp_path_factory):
    """A fresh object cache for the whole test session."""
    patch = pytest.MonkeyPatch()
    path = tmp_path_factory.mktemp("object_cache")
    patch.setenv("LIFELONG_MANIP_CACHE", str(path))
    yield path
    patch.undo()


@pytest.fixture
def client():
    """A headless pybullet world with gravity and a ground plane at z = 0."""
    cid = pybullet.connect(pybullet.DIRECT)
    pybullet.setGravity(0, 0, -9.81, physicsClientId=cid)
    plane = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=cid)
    ground = pybullet.createMultiBody(0, plane, physicsClientId=cid)
    pybullet.changeDynamics(ground, -1, lateralFriction=0.8, physicsClientId=cid)
    yield cid
    pybullet.disconnect(cid)


def tilt_degrees(rotation_a: np.ndarray, rotation_b: np.ndarray) -> float:
    cos = (np.trace(rotation_a.T @ rotation_b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def settle(client_id: int, seconds: float = 1.0) -> None:
    for _ in range(int(seconds * 240)):
        pybullet.stepSimulation(physicsClientId=client_id)


def load_rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


# --------------------------------------------------------------------------------------
# Built-in objects
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", BUILTIN_OBJECTS)
def test_builtin_geometry(name):
    asset = builtin_object(name)
    mesh = asset.mesh
    assert mesh.is_watertight and mesh.is_volume
    np.testing.assert_allclose(asset.extents, EXPECTED_EXTENTS[name], atol=0.005)
    np.testing.assert_allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-9)  # object frame
    box_volume = float(np.prod(asset.extents))
    if name in BOTTLES:  # a bottle is not a box
        assert 0.45 * box_volume < mesh.volume < 0.85 * box_volume
    else:
        assert mesh.volume == pytest.approx(box_volume, rel=1e-6)
        x, y, z = asset.extents
        box_inertia = asset.mass / 12 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])
        np.testing.assert_allclose(asset.inertia_diagonal, box_inertia, rtol=1e-6)
    assert asset.mass == pytest.approx(EXPECTED_MASS[name], rel=0.1)
    assert asset.symmetric is True and asset.source == "builtin"
    assert asset.collision_paths and all(p.is_file() for p in asset.collision_paths)
    assert len(asset.resting_rotations) == (3 if name in BOTTLES else 6)
    np.testing.assert_allclose(asset.resting_rotations[0], np.eye(3))
    if name in BOTTLES:  # stands or lies on a broad (+-y) side, never on a narrow one
        assert np.all(np.abs(asset.resting_rotations[:, 2, 0]) < 1e-9)


@pytest.mark.parametrize("name", BUILTIN_OBJECTS)
def test_builtin_symmetries_map_the_shape_onto_itself(name):
    from scipy.spatial import cKDTree

    asset = builtin_object(name)
    # Boxes: the half-turns about their three axes; bottles: the half-turn about z.
    assert len(asset.symmetries) == (2 if name in BOTTLES else 4)
    np.testing.assert_array_equal(asset.symmetries[0], np.eye(3))
    assert not asset.symmetries.flags.writeable
    surface = cKDTree(asset.mesh.sample(40000, seed=1))
    points = asset.mesh.sample(500, seed=0)
    for S in asset.symmetries:
        assert surface.query(points @ S.T)[0].max() < 0.005
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert surface.query(points @ quarter.T)[0].max() > 0.01  # not a symmetry


def test_asset_symmetries_are_checked():
    base = builtin_object("sugar_box")
    kwargs = dict(
        name="x",
        mesh=base.mesh,
        visual_path=base.visual_path,
        texture_path=None,
        collision_paths=base.collision_paths,
        mass=1.0,
        resting_rotations=np.eye(3),
    )
    plain = ObjectAsset(**kwargs)
    assert plain.symmetries.shape == (1, 3, 3) and plain.symmetric is False
    half = np.diag([-1.0, -1.0, 1.0])
    turned = ObjectAsset(**kwargs, symmetries=half)  # the identity is added first
    np.testing.assert_array_equal(turned.symmetries, [np.eye(3), half])
    assert turned.symmetric is True
    with pytest.raises(ValueError, match="proper rotations"):
        ObjectAsset(**kwargs, symmetries=np.diag([-1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match=r"shape \(k, 3, 3\), got \(2, 3\)"):
        ObjectAsset(**kwargs, symmetries=np.zeros((2, 3)))


def test_builtin_is_cached_per_process():
    assert builtin_object("sugar_box") is builtin_object("sugar_box")


def test_unknown_builtin_lists_known_names():
    with pytest.raises(ValueError) as info:
        builtin_object("banana")
    for name in BUILTIN_OBJECTS:
        assert name in str(info.value)


@pytest.mark.parametrize("name", BUILTIN_OBJECTS)
def test_visual_obj_round_trip(name):
    asset = builtin_object(name)
    assert asset.texture_path is not None and asset.texture_path.is_file()
    assert asset.visual_path.with_suffix(".mtl").is_file()
    text = asset.visual_path.read_text()
    # Positions are shared (one per geometry vertex); UV seams live in the vt indices.
    assert sum(line.startswith("v ") for line in text.splitlines()) == len(asset.mesh.vertices)
    assert any(line.startswith("vt ") for line in text.splitlines())
    visual = trimesh.load(asset.visual_path, force="mesh")
    assert visual.visual.kind == "texture"
    uv = visual.visual.uv
    assert uv.min() >= 0.0 and uv.max() <= 1.0
    image = visual.visual.material.image
    assert image is not None and min(image.size) >= 1024
    np.testing.assert_allclose(visual.bounds, asset.mesh.bounds, atol=1e-5)  # same frame


@pytest.mark.parametrize("name", ["cracker_box", "sugar_box"])
def test_box_faces_have_different_texture_colours(name):
    asset = builtin_object(name)
    texture = load_rgb(asset.texture_path).astype(np.float64)
    height, width = texture.shape[:2]
    visual = trimesh.load(asset.visual_path, force="mesh")
    means = []
    for face in BOX_FACES:
        normal = np.asarray(BOX_FACE_AXES[face][0])
        uv = visual.visual.uv[visual.faces[visual.face_normals @ normal > 0.99].ravel()]
        u0, v0 = uv.min(axis=0)
        u1, v1 = uv.max(axis=0)
        region = texture[
            int((1 - v1) * height) : int((1 - v0) * height), int(u0 * width) : int(u1 * width)
        ]
        means.append(region.reshape(-1, 3).mean(axis=0))
    means = np.array(means)
    distances = np.linalg.norm(means[:, None] - means[None], axis=-1)
    assert distances[~np.eye(6, dtype=bool)].min() > 15.0


def test_textures_differ_between_objects():
    thumbnails = [
        cv2.resize(
            load_rgb(builtin_object(n).texture_path), (64, 32), interpolation=cv2.INTER_AREA
        ).astype(np.float64)
        for n in BUILTIN_OBJECTS
    ]
    for i in range(len(thumbnails)):
        for j in range(i + 1, len(thumbnails)):
            assert np.abs(thumbnails[i] - thumbnails[j]).mean() > 20.0


def test_texture_is_deterministic():
    atlas = box_atlas()
    extents = np.array(EXPECTED_EXTENTS["cracker_box"])
    first = box_texture("cracker_box", extents, atlas)
    assert np.array_equal(first, box_texture("cracker_box", extents, atlas))
    assert np.array_equal(first, load_rgb(builtin_object("cracker_box").texture_path))


@pytest.mark.parametrize("yaw", [0.0, 1.1])
def test_resting_pose_puts_lowest_point_on_table(yaw):
    for name in BUILTIN_OBJECTS:
        asset = builtin_object(name)
        for index, rotation in enumerate(asset.resting_rotations):
            pose = asset.resting_pose(index, yaw, (0.3, -0.2), table_z=0.72)
            c, s = np.cos(yaw), np.sin(yaw)
            yawed = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ rotation
            np.testing.assert_allclose(pose[:3, :3], yawed, atol=1e-12)
            np.testing.assert_allclose(pose[:2, 3], (0.3, -0.2))
            world = trimesh.transform_points(asset.mesh.vertices, pose)
            assert world[:, 2].min() == pytest.approx(0.72, abs=1e-9)
    with pytest.raises(IndexError):
        builtin_object("mustard_bottle").resting_pose(3, 0.0, (0.0, 0.0))


def test_every_builtin_rests_stably_in_every_resting_pose(client):
    placed = []
    for column, name in enumerate(BUILTIN_OBJECTS):
        asset = builtin_object(name)
        for row in range(len(asset.resting_rotations)):
            pose = asset.resting_pose(row, 0.4 * row, (0.5 * column, 0.5 * row), table_z=0.001)
            placed.append((name, row, create_object_body(asset, pose, client), pose))
    settle(client, 1.0)
    for name, row, body, pose in placed:
        final = get_object_pose(body, client)
        moved = np.linalg.norm(final[:3, 3] - pose[:3, 3])
        tilt = tilt_degrees(final[:3, :3], pose[:3, :3])
        assert moved < 0.005, f"{name} pose {row} moved {moved * 1000:.1f} mm"
        assert tilt < 3.0, f"{name} pose {row} tilted {tilt:.1f} deg"
        # The contact shape matches the mesh: it rests on the table, not above or in it.
        assert final[2, 3] == pytest.approx(pose[2, 3] - 0.001, abs=0.0005)


def test_body_mass_inertia_and_pose_helpers(client):
    asset = builtin_object("bleach_cleanser")
    pose = asset.resting_pose(1, 0.7, (0.2, 0.1), table_z=0.05)
    body = create_object_body(asset, pose, client)
    info = pybullet.getDynamicsInfo(body, -1, physicsClientId=client)
    assert info[0] == pytest.approx(asset.mass)
    assert info[1] == pytest.approx(0.8)  # lateral friction
    np.testing.assert_allclose(info[2], asset.inertia_diagonal, rtol=1e-6)
    diagonal = np.diag(asset.inertia_diagonal)  # symmetric shape: products of inertia ~ 0
    np.testing.assert_allclose(asset.inertia, diagonal, atol=1e-4 * diagonal.max())
    # The inertial frame is the object frame, so pybullet's base pose is T_world_obj.
    np.testing.assert_allclose(info[3], 0.0, atol=1e-12)
    np.testing.assert_allclose(info[4], [0, 0, 0, 1], atol=1e-12)
    position, quaternion = pybullet.getBasePositionAndOrientation(body, physicsClientId=client)
    np.testing.assert_allclose(position, pose[:3, 3], atol=1e-9)
    rotation = np.reshape(pybullet.getMatrixFromQuaternion(quaternion), (3, 3))
    np.testing.assert_allclose(rotation, pose[:3, :3], atol=1e-9)
    np.testing.assert_allclose(get_object_pose(body, client), pose, atol=1e-9)
    target = asset.resting_pose(0, -0.3, (-0.4, 0.6), table_z=0.2)
    set_object_pose(body, target, client)
    np.testing.assert_allclose(get_object_pose(body, client), target, atol=1e-9)
    assert asset.center_of_mass[2] < -0.01  # (informative) a bottle's mass sits low


def _render_object_pixels(client_id: int, body: int, eye, target) -> np.ndarray:
    view = pybullet.computeViewMatrix(eye, target, [0, 0, 1])
    projection = pybullet.computeProjectionMatrixFOV(30, 1.0, 0.01, 3.0)
    _, _, rgb, _, seg = pybullet.getCameraImage(
        160, 160, view, projection, renderer=pybullet.ER_TINY_RENDERER, physicsClientId=client_id
    )
    rgb = np.asarray(rgb, dtype=np.uint8).reshape(160, 160, 4)[..., :3]
    mask = np.asarray(seg).reshape(160, 160) == body
    assert mask.sum() > 500
    return rgb[mask].astype(np.float64)


def test_texture_shows_in_rendered_image(client):
    colours = {}
    for name in ("cracker_box", "mustard_bottle"):
        asset = builtin_object(name)
        body = create_object_body(asset, asset.resting_pose(0, 0.0, (0.0, 0.0)), client)
        height = asset.extents[2]
        pixels = _render_object_pixels(client, body, [0, -0.7, height / 2], [0, 0, height / 2])
        assert pixels.std(axis=0).max() > 25  # printed content, not one flat colour
        colours[name] = pixels.mean(axis=0)
        pybullet.removeBody(body, physicsClientId=client)
    red, green, blue = colours["cracker_box"]
    assert red > green + 40 and red > blue + 40  # the red front of the cracker box
    red, green, blue = colours["mustard_bottle"]
    assert red > blue + 60 and green > blue + 40  # a yellow bottle


# --------------------------------------------------------------------------------------
# User meshes
# --------------------------------------------------------------------------------------

USER_BOX = np.array([0.05, 0.04, 0.08])
USER_OFFSET = np.array([0.3, -0.1, 0.04])  # the files are not centred


def _write_textured_box(directory: Path, stem: str) -> None:
    atlas = {
        f: UVRect((i % 3) / 3, (i // 3) / 2, (i % 3 + 1) / 3, (i // 3 + 1) / 2)
        for i, f in enumerate(BOX_FACES)
    }
    surface = box_surface(USER_BOX, atlas).translated(USER_OFFSET)
    image = np.zeros((128, 192, 3), dtype=np.uint8)
    for i in range(6):
        image[(1 - i // 3) * 64 : (2 - i // 3) * 64, (i % 3) * 64 : (i % 3 + 1) * 64] = (
            40 * i,
            255 - 40 * i,
            128,
        )
    cv2.imwrite(str(directory / "texture_map.png"), image)
    write_mtl(directory / f"{stem}.mtl", "box", texture_file="texture_map.png")
    write_obj(
        directory / f"{stem}.obj",
        surface.vertices,
        surface.faces,
        uvs=surface.uvs,
        face_uvs=surface.face_uvs,
        mtl_file=f"{stem}.mtl",
        material="box",
    )


@pytest.fixture(scope="module")
def user_folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("user_objects")
    ycb = root / "003_test_box" / "google_16k"
    ycb.mkdir(parents=True)
    _write_textured_box(ycb, "textured")

    ply = root / "ply_cylinder"
    ply.mkdir()
    cylinder = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32)
    cylinder.apply_translation(USER_OFFSET)
    cylinder.export(ply / "cylinder.ply")

    stl = root / "stl_millimetres"
    stl.mkdir()
    box_mm = trimesh.creation.box([60.0, 40.0, 30.0])
    box_mm.apply_translation([100.0, 0.0, 15.0])
    box_mm.export(stl / "part.stl")

    urdf = root / "urdf_object"
    (urdf / "meshes").mkdir(parents=True)
    _write_textured_box(urdf / "meshes", "visual")
    (urdf / "model.urdf").write_text(
        '<?xml version="1.0"?>\n<robot name="box">\n <link name="base">\n'
        '  <inertial><origin xyz="0.3 -0.1 0.08"/><mass value="0.3"/>'
        '<inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>\n'
        '  <visual><origin xyz="0 0 0.04"/><geometry><mesh filename="meshes/visual.obj"/>'
        "</geometry></visual>\n"
        '  <collision><origin xyz="0 0 0.04"/><geometry><mesh filename="meshes/visual.obj"/>'
        "</geometry></collision>\n </link>\n</robot>\n"
    )
    return {"ycb": ycb.parent, "ply": ply, "stl": stl, "urdf": urdf}


def _check_user_asset(asset, extents, client_id):
    np.testing.assert_allclose(asset.extents, extents, atol=1e-6)
    np.testing.assert_allclose(asset.mesh.bounds.mean(axis=0), 0.0, atol=1e-9)
    assert asset.visual_path.is_file()
    visual = trimesh.load(asset.visual_path, force="mesh")
    np.testing.assert_allclose(visual.bounds, asset.mesh.bounds, atol=1e-5)
    assert 1 <= len(asset.resting_rotations) <= 6
    assert asset.collision_paths and all(p.is_file() for p in asset.collision_paths)
    pose = asset.resting_pose(0, 0.2, (0.0, 0.0), table_z=0.001)
    body = create_object_body(asset, pose, client_id)
    np.testing.assert_allclose(get_object_pose(body, client_id), pose, atol=1e-9)
    settle(client_id, 0.5)
    final = get_object_pose(body, client_id)
    assert np.linalg.norm(final[:3, 3] - pose[:3, 3]) < 0.005
    assert tilt_degrees(final[:3, :3], pose[:3, :3]) < 3.0
    return body


def test_user_ycb_google_16k_layout(user_folders, client):
    asset = load_user_object(user_folders["ycb"], decomposition_resolution=20_000)
    assert asset.name == "003_test_box"
    assert Path(asset.source) == user_folders["ycb"].resolve()
    assert asset.texture_path is not None and asset.texture_path.name == "texture_map.png"
    assert asset.mesh.is_watertight  # the UV seams of the file were merged
    assert len(asset.resting_rotations) == 6  # a box rests on any face
    assert asset.mass == pytest.approx(500.0 * np.prod(USER_BOX))
    _check_user_asset(asset, USER_BOX, client)
    visual = trimesh.load(asset.visual_path, force="mesh")
    assert visual.visual.kind == "texture" and visual.visual.material.image is not None
    same = load_user_object(user_folders["ycb"] / "google_16k", decomposition_resolution=20_000)
    assert same.name == "003_test_box" and same.visual_path == asset.visual_path


def test_user_ply(user_folders, client):
    asset = load_user_object(user_folders["ply"], name="can", decomposition_resolution=20_000)
    assert asset.name == "can" and asset.texture_path is None
    _check_user_asset(asset, (0.06, 0.06, 0.1), client)
    np.testing.assert_allclose(asset.resting_rotations[0] @ [0, 0, 1], [0, 0, 1], atol=1e-6)


def test_user_stl_in_millimetres_is_scaled(user_folders, client, caplog):
    with caplog.at_level(logging.WARNING):
        asset = load_user_object(user_folders["stl"], decomposition_resolution=20_000)
    assert "millimetres" in caplog.text
    _check_user_asset(asset, (0.06, 0.04, 0.03), client)


def test_user_urdf(user_folders, client):
    asset = load_user_object(user_folders["urdf"], decomposition_resolution=20_000)
    assert asset.urdf_path is not None and asset.urdf_path.is_file()
    assert asset.mass == pytest.approx(0.3)
    body = _check_user_asset(asset, USER_BOX, client)
    info = pybullet.getDynamicsInfo(body, -1, physicsClientId=client)
    assert info[0] == pytest.approx(0.3)
    np.testing.assert_allclose(info[2], asset.inertia_diagonal, rtol=1e-6)
    np.testing.assert_allclose(info[3], 0.0, atol=1e-9)  # inertial frame = object frame


def test_load_objects_mixes_names_and_folders(user_folders):
    assets = load_objects(["mustard_bottle", user_folders["stl"]])
    assert [a.name for a in assets] == ["mustard_bottle", "stl_millimetres"]
    with pytest.raises(ValueError, match="cracker_box"):
        load_objects(["no_such_object"])


# --------------------------------------------------------------------------------------
# Bad input and the cache
# --------------------------------------------------------------------------------------


def test_missing_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="does_not_exist"):
        load_user_object(tmp_path / "does_not_exist")


def test_folder_without_mesh(tmp_path):
    (tmp_path / "readme.txt").write_text("no mesh here")
    with pytest.raises(ValueError, match=r"expected one of textured\.obj, \*\.obj") as info:
        load_user_object(tmp_path)
    assert str(tmp_path) in str(info.value)


def test_empty_mesh(tmp_path):
    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(ValueError, match="empty"):
        load_user_object(tmp_path)


def test_unreadable_mesh(tmp_path):
    (tmp_path / "broken.ply").write_bytes(b"ply\nformat nonsense\n\x00\x01garbage")
    with pytest.raises(ValueError, match="broken.ply"):
        load_user_object(tmp_path)


def test_cache_entry_is_built_once(object_cache):
    calls = []

    def build(directory: Path) -> None:
        calls.append(directory)
        (directory / "data.txt").write_text("hello")

    first = cached_entry("test", "entry-1", build)
    second = cached_entry("test", "entry-1", build)
    assert first == second == object_cache / "test" / "entry-1"
    assert len(calls) == 1 and (first / "data.txt").read_text() == "hello"
    assert [p.name for p in first.parent.iterdir()] == ["entry-1"]  # no staging left over
