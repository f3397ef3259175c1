"""real2sim.render: pinhole intrinsics in MuJoCo, depth, segmentation, silhouettes."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest

from real2sim.camera import (
    intrinsics_matrix,
    invert_rigid,
    look_at,
    project_points,
    transform_points,
)
from real2sim.errors import InputError
from real2sim.render import PinholeCamera, Renderer, add_camera, render_model

W, H = 320, 240
K = intrinsics_matrix(290.0, 275.0, 150.3, 130.7)  # off-centre principal point, fx != fy
T_WC = look_at(np.array([0.55, -0.35, 0.8]), np.array([0.0, 0.0, 0.1]), roll=0.3)
BALL = np.array([0.05, 0.02, 0.12])
R_BALL = 0.01


def _model(with_camera=True):
    spec = mujoco.MjSpec()
    b = spec.worldbody.add_body(name="ball", pos=BALL.tolist())
    b.add_geom(name="ball_geom", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[R_BALL, 0, 0])
    box = spec.worldbody.add_body(name="box", pos=[-0.1, 0.1, 0.0])
    box.add_geom(name="box_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.05, 0.05])
    if with_camera:
        add_camera(spec, "cam", K, T_WC, W, H)
    else:
        spec.visual.global_.offwidth, spec.visual.global_.offheight = W, H
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def _predicted():
    pc = transform_points(invert_rigid(T_WC), BALL[None])
    uv, z = project_points(pc, K)
    return uv[0], z[0], pc[0]


@pytest.fixture(scope="module")
def model():
    return _model()


@pytest.mark.parametrize("camera", ["cam", "pinhole"])
def test_sphere_renders_where_K_predicts(model, camera):
    m, d = model
    cam = "cam" if camera == "cam" else PinholeCamera(K, T_WC)
    with Renderer(m, W, H) as r:
        res = r.render(d, cam)
    uv, _z, pc = _predicted()
    ys, xs = np.nonzero(res.body_id == m.body("ball").id)
    assert len(xs) > 10
    # The centroid of a small sphere's image is within a fraction of a pixel of K's projection.
    np.testing.assert_allclose([xs.mean(), ys.mean()], uv, atol=0.35)
    # Depth at the pixel nearest the projected centre: analytic ray-sphere intersection z.
    u, v = round(uv[0]), round(uv[1])
    ray = np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0])
    dn = ray / np.linalg.norm(ray)
    b = dn @ pc
    t = b - np.sqrt(b * b - (pc @ pc - R_BALL**2))
    z_hit = t * dn[2]
    assert abs(res.depth[v, u] - z_hit) < 5e-4
    assert res.depth.dtype == np.float32 and res.rgb.dtype == np.uint8
    assert res.geom_id.shape == (H, W) and res.body_id.dtype == np.int32


def test_depth_of_a_plane_facing_the_camera_is_constant():
    spec = mujoco.MjSpec()
    T = look_at(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0]), up=np.array([0, 1.0, 0]))
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[2, 2, 0.01], pos=[0, 0, -0.01])
    spec.visual.global_.offwidth, spec.visual.global_.offheight = W, H
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    res = render_model(m, d, K, T, W, H)
    # z-depth (not ray length) of the plane z = 0 seen from 1 m straight above is 1 m everywhere.
    np.testing.assert_allclose(res.depth, 1.0, atol=1e-3)


def test_background_has_no_depth_and_no_ids(model):
    m, d = model
    away = look_at(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 3.0]), up=np.array([0, 1.0, 0]))
    res = render_model(m, d, K, away, W, H)
    assert (res.depth == 0).all() and (res.geom_id == -1).all() and (res.body_id == -1).all()


def test_render_model_matches_named_camera(model):
    m, d = model
    m2, d2 = _model(with_camera=False)
    a = render_model(m2, d2, K, T_WC, W, H)
    with Renderer(m, W, H) as r:
        b = r.render(d, "cam")
    agree = (a.body_id == b.body_id).mean()
    assert agree > 0.995
    both = (a.depth > 0) & (b.depth > 0)
    assert np.median(np.abs(a.depth[both] - b.depth[both])) < 1e-3


def test_silhouettes_are_amodal(model):
    m, d = model
    cam = PinholeCamera(K, T_WC)
    with Renderer(m, W, H) as r:
        res = r.render(d, cam)
        sil = r.render_silhouettes(d, cam, [[m.geom("ball_geom").id], [m.geom("box_geom").id]])
        again = r.render(d, cam)
    for k, body in enumerate(["ball", "box"]):
        visible = res.body_id == m.body(body).id
        assert visible.sum() > 0
        assert (sil[k] | ~visible).all()  # visible pixels are inside the silhouette
    np.testing.assert_array_equal(res.depth, again.depth)  # the scene is restored afterwards


def test_too_large_image_is_an_input_error(model):
    m, _ = model
    with pytest.raises(InputError, match="offscreen"):
        Renderer(m, 4 * W, 4 * H)


def test_cropped_silhouettes_match_full_frame(model):
    m, d = model
    cam = PinholeCamera(K, T_WC)
    groups = [[m.geom("ball_geom").id], [m.geom("box_geom").id]]
    with Renderer(m, W, H) as r:
        full = r.render_silhouettes(d, cam, groups)
        boxes = []
        for k in range(2):
            v, u = np.nonzero(full[k])
            boxes.append((u.min() - 2, v.min() - 2, u.max() + 3, v.max() + 3))
        crop = r.render_silhouettes(d, cam, groups, boxes)
        assert (crop != full).sum() <= 2
        assert r.render_silhouettes(d, cam, groups, [(0, 0, 0, 0), None])[0].sum() == 0
