"""The structure above the image: walls the top border cuts go on above what was seen."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from real2sim.backends.geometric import GeometricBackend
from real2sim.backends.geometric.config import GeometricConfig, UnseenTopConfig
from real2sim.backends.geometric.environment import environment_model
from real2sim.backends.geometric.unseen_top import cut_walls, unseen_top
from real2sim.camera import invert_rigid, project_points, transform_points
from real2sim.io import load_observation

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "data"


@pytest.fixture(scope="module")
def shelf():
    obs = load_observation(EXAMPLES / "shelf_example")
    return obs, GeometricBackend().reconstruct(obs)[0]


def test_box_above_the_cut_walls_out_of_view_and_above_the_objects(shelf):
    obs, rec = shelf
    cfg = GeometricConfig()
    env = environment_model(obs, cfg)
    assert cut_walls(obs, env, cfg.unseen_top.border)  # the example's side walls leave the image
    box = rec.environment[-1]
    lo, hi = box.mesh.bounds
    assert box.kind == "wall" and box.mesh.is_watertight
    walls = [p for p in rec.environment[:-1] if p.kind == "wall"]
    assert lo[2] >= max(p.mesh.bounds[1, 2] for p in walls) - 0.03  # where the seen walls end
    assert hi[2] - lo[2] <= cfg.unseen_top.height + 1e-6
    for o in rec.objects:  # above every object standing under it
        c = o.mesh.vertices[:, :2].mean(axis=0)
        if (lo[:2] <= c).all() and (c <= hi[:2]).all():
            assert o.mesh.bounds[1, 2] + cfg.unseen_top.clearance <= lo[2] + 1e-6, o.name
    # the camera did not see it: every corner projects above the image's top rows that count
    # as the border (or behind the camera)
    rows = round(cfg.unseen_top.border * obs.depth.shape[0])
    pc = transform_points(invert_rigid(obs.T_wc), box.mesh.vertices)
    uv, z = project_points(pc, obs.K)
    assert np.all((uv[:, 1] <= rows) | (z <= 0)), uv[:, 1].max()


def test_off_without_height_and_for_a_camera_looking_down(shelf):
    obs, rec = shelf
    off = GeometricBackend(unseen_top=UnseenTopConfig(height=0.0)).reconstruct(obs)[0]
    assert len(off.environment) == len(rec.environment) - 1
    cfg = GeometricConfig()
    env = environment_model(obs, cfg)
    down = np.eye(4)
    down[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]  # optical axis -z: image up = world +y
    down[:3, 3] = obs.T_wc[:3, 3]
    looking_down = dataclasses.replace(obs, T_wc=down)
    assert unseen_top(looking_down, env, rec.objects, cfg, "env_99") is None


def test_no_box_without_walls():
    obs = load_observation(EXAMPLES / "table_example")
    env = environment_model(obs, GeometricConfig())
    assert not cut_walls(obs, env, 0.01)
    assert unseen_top(obs, env, [], GeometricConfig(), "env_99") is None
