import numpy as np
import pybullet as p
import pytest

from lifelong_manip.geometry.camera import CameraModel
from lifelong_manip.geometry.se3 import look_at
from lifelong_manip.sim.rendering import connect, render


@pytest.fixture(scope="module", params=["tiny", "auto"])
def client(request):
    c = connect(request.param)
    yield c
    c.close()


def test_rendered_box_matches_the_camera_model(client):
    """A cube rendered by pybullet lands on the pixels and depths the pinhole model predicts."""
    cid = client.id
    half = 0.05
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[half] * 3, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[half] * 3, physicsClientId=cid)
    body = p.createMultiBody(0, col, vis, basePosition=[0.5, 0.05, half], physicsClientId=cid)
    # An off-centre principal point catches a sign error in the projection matrix.
    camera = CameraModel.from_intrinsics(
        459.906,
        460.156,
        347.191,
        256.039,
        640,
        480,
        look_at(np.array([0.0, 0.0, 0.6]), np.array([0.45, 0.0, 0.0])),
    )
    out = render(client, camera)
    mask = out.segmentation == body
    assert mask.sum() > 1000
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners = np.array([0.5, 0.05, half]) + half * signs
    uv, _ = camera.project_world(corners)
    v, u = np.nonzero(mask)
    # EGL rasterises pixel centres exactly; TinyRenderer's edge rule is up to ~1.5 px tighter.
    tol = 1.0 if client.egl else 1.6
    assert abs(u.min() - uv[:, 0].min()) <= tol and abs(u.max() - uv[:, 0].max()) <= tol
    assert abs(v.min() - uv[:, 1].min()) <= tol and abs(v.max() - uv[:, 1].max()) <= tol
    # The depth at the top face's centre is the model's depth of that point.
    top = np.array([[0.5, 0.05, 2 * half]])
    (uc, vc), z = camera.project_world(top)[0][0], camera.project_world(top)[1][0]
    assert abs(out.depth[int(round(vc)), int(round(uc))] - z) < 1e-3
    # Back-projected cube pixels lie on the cube's surface.
    pts = camera.depth_to_points(out.depth, mask=mask, frame="world")
    local = np.abs(pts - [0.5, 0.05, half])
    assert np.all(local <= half + 2e-3)
    assert np.quantile(np.abs(local.max(axis=1) - half), 0.95) < 1e-3
    p.removeBody(body, physicsClientId=cid)


def test_background_is_invalid(client):
    camera = CameraModel.from_intrinsics(
        100,
        100,
        32,
        24,
        64,
        48,
        look_at(np.array([0.0, 0.0, 5.0]), np.array([0.0, 0.0, 100.0]), up=np.array([1.0, 0, 0])),
    )
    out = render(client, camera)
    assert out.depth.dtype == np.float32 and out.rgb.shape == (48, 64, 3)
    assert np.all(out.depth == 0)


def test_one_egl_client_per_process():
    first = connect("auto")
    try:
        second = connect("auto")
        assert not (first.egl and second.egl)
        second.close()
        if first.egl:
            with pytest.raises(RuntimeError, match="holds the EGL renderer"):
                connect("egl")
    finally:
        first.close()
    again = connect("auto")
    assert again.egl == first.egl  # released on close
    again.close()


def test_unknown_renderer():
    with pytest.raises(ValueError, match="renderer must be"):
        connect("vulkan")
