"""The harness end to end on a hand-built view (boxes on a table), no generator needed."""

import json

import numpy as np
import pytest
import trimesh

import real2sim.eval.baselines  # noqa: F401  (registers "oracle")
from real2sim.backends.registry import get_backend, register_backend
from real2sim.camera import intrinsics_matrix, look_at
from real2sim.errors import InputError
from real2sim.eval.aggregate import aggregate
from real2sim.eval.dataset import EvalView, ReferenceScene, RefObject, ViewRef
from real2sim.eval.harness import HarnessConfig, evaluate_backend, write_backend_summary
from real2sim.eval.metrics import EvalConfig, evaluate_view
from real2sim.eval.raster import rasterize
from real2sim.eval.tables import full_report
from real2sim.observation import Observation, Workspace
from real2sim.reconstruction import EnvironmentPart, ReconstructedObject, Reconstruction

W, H = 160, 120
K = intrinsics_matrix(150.0, 150.0, 79.5, 59.5)


def _scene():
    table = trimesh.creation.box((0.8, 0.8, 0.04)).apply_translation([0, 0, -0.02])
    a = trimesh.creation.box((0.08, 0.06, 0.10)).apply_translation([-0.08, 0.0, 0.05])
    b = trimesh.creation.box((0.06, 0.06, 0.06)).apply_translation([0.09, 0.03, 0.03])
    c = trimesh.creation.icosphere(2, radius=0.03).apply_translation([0.0, 0.12, 0.03])
    return table, [a, b, c]


@pytest.fixture(scope="module")
def view():
    table, objs = _scene()
    T = look_at([0.0, -0.55, 0.45], [0.0, 0.03, 0.03])
    r = rasterize([table] + objs, [0, 1, 2, 3], K, T, W, H)
    obs = Observation(
        rgb=np.full((H, W, 3), 128, np.uint8),
        depth=r.depth.astype(np.float32),
        K=K,
        T_wc=T,
        T_wc_source="given",
        workspace=Workspace([0, 0, 0.3], [1.0, 1.0, 1.0]),
        source="test",
    )
    refs = []
    for i, m in enumerate(objs):
        vis = r.label == i + 1
        amodal = rasterize([m], [0], K, T, W, H).label == 0
        refs.append(RefObject(f"ref_{i}", "box", m, vis, vis.sum() / amodal.sum(), amodal))
    return EvalView("v0", obs, ReferenceScene(refs, [table], "table"))


def _recon(meshes, env, lift=None):
    objs = [ReconstructedObject(f"object_{i:02d}", m.copy()) for i, m in enumerate(meshes)]
    if lift is not None:
        objs[lift].mesh.apply_translation([0, 0, 0.05])
    return Reconstruction([EnvironmentPart("env_00", env.copy())], objs, "test", 0)


def test_oracle_view_scores_one(view):
    rec = get_backend("oracle").reconstruct(view.observation_with_ground_truth())
    res = evaluate_view(view, rec, EvalConfig())
    assert len(res.targets) == 3 and all(t.matched for t in res.targets)
    for t in res.targets:
        assert t.complete["f5"] > 0.99 and t.input_view["f5"] > 0.99
        assert t.iou > 0.99
    assert res.retention_matched == 1.0
    agg = aggregate([res])
    assert agg.complete_f5 > 0.99 and agg.input_f5 > 0.99 and agg.retention == 1.0


def test_oracle_without_ground_truth_is_a_clear_error(view):
    with pytest.raises(InputError, match="ground truth"):
        get_backend("oracle").reconstruct(view.observation)


def test_swapped_order_and_hover(view):
    """Predictions in reverse order are matched back; the one lifted by 5 cm is not retained,
    and its complete F@5 drops (it is 5 cm off)."""
    table, objs = _scene()
    rec = _recon(objs[::-1], table, lift=0)  # object_00 = reference 2, lifted
    res = evaluate_view(view, [rec], EvalConfig())
    by = {t.name: t for t in res.targets}
    assert by["ref_0"].matched == "object_02" and by["ref_1"].matched == "object_01"
    assert by["ref_0"].complete["f5"] > 0.99
    assert by["ref_2"].matched == "object_00"
    assert by["ref_2"].retained is False and by["ref_0"].retained is True
    assert by["ref_2"].complete["f5"] < 0.2
    assert res.retention_matched == pytest.approx(2 / 3)


def test_missing_prediction_scores_zero_and_weights(view):
    table, objs = _scene()
    res = evaluate_view(view, [_recon(objs[:2], table)], EvalConfig(retention=False))
    by = {t.name: t for t in res.targets}
    assert by["ref_2"].matched is None and by["ref_2"].complete["f5"] == 0.0
    agg = aggregate([res])
    w = np.array([t.visible_pixels for t in res.targets], float)
    f = np.array([t.complete["f5"] for t in res.targets])
    assert agg.complete_f5 == pytest.approx((w * f).sum() / w.sum())
    assert agg.n_matched == 2 and np.isnan(agg.retention)


@register_backend("test-counting")
class _Counting:
    name = "test-counting"
    calls = 0
    needs_ground_truth = True

    def reconstruct(self, obs, seed=0, samples=1):
        type(self).calls += 1
        ref = obs.extras["ground_truth"]
        objs = [
            ReconstructedObject(f"object_{i:02d}", o.mesh.copy()) for i, o in enumerate(ref.objects)
        ]
        rng = np.random.default_rng(seed)
        out = []
        for k in range(samples):  # hidden back half varies per sample
            o2 = [
                ReconstructedObject(
                    o.name, o.mesh.copy().apply_translation([0, rng.uniform(0, 0.02) * k, 0])
                )
                for o in objs
            ]
            out.append(
                Reconstruction(
                    [EnvironmentPart("env_00", ref.environment[0])], o2, self.name, seed + k
                )
            )
        return out


def test_resume_and_atomic_outputs(view, tmp_path):
    refs = [ViewRef("v0", lambda: view)]
    cfg = HarnessConfig(samples=3, eval=EvalConfig(retention=False))
    _Counting.calls = 0
    r1 = evaluate_backend("test-counting", refs, tmp_path, cfg)
    assert _Counting.calls == 1 and r1[0].warmup
    r2 = evaluate_backend("test-counting", refs, tmp_path, cfg)
    assert _Counting.calls == 1  # resumed from the per-view JSON
    assert r2[0].targets[0].complete == r1[0].targets[0].complete
    agg = write_backend_summary("test-counting", r2, tmp_path, cfg)
    d = tmp_path / "test-counting_k3"
    assert not list(d.rglob("*.tmp"))
    stored = json.loads((d / "views" / "v0.json").read_text())
    assert stored["result"]["samples"] == 3
    assert json.loads((d / "aggregate.json").read_text())["aggregate"]["n_targets"] == 3
    assert len(json.loads((d / "objects.json").read_text())) == 3
    # K = 3: D values defined, best F@10 >= sample-0 F@10
    t = r2[0].targets[0]
    assert t.best_f10 >= t.complete["f10"] - 1e-12
    assert np.isfinite(t.d_vis) and np.isfinite(t.d_hid)
    text = full_report([agg])
    assert "| test-counting (K=3) |" in text and "D_vis" in text
    # a changed protocol invalidates the stored view
    cfg2 = HarnessConfig(samples=3, eval=EvalConfig(retention=False, min_visible_pixels=11))
    evaluate_backend("test-counting", refs, tmp_path, cfg2)
    assert _Counting.calls == 2


def test_cli_backend_flag_repeated_or_listed_runs_every_backend(monkeypatch, tmp_path):
    """``--backend a --backend b`` and ``--backend a b`` (and ``a,b``) all run both, in order."""
    import argparse

    from real2sim.eval import cli

    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    for argv in (
        ["--backend", "oracle", "--backend", "visible-only"],
        ["--backend", "oracle", "visible-only"],
        ["--backend", "oracle,visible-only"],
        ["--backend", "oracle", "--backend", "visible-only", "oracle"],
    ):
        args = parser.parse_args(["--data", "x", *argv])
        assert cli._backends(args.backend) == ["oracle", "visible-only"], argv
    ran = []
    monkeypatch.setattr(
        "real2sim.eval.harness.evaluate_backend",
        lambda name, views, out, cfg, progress=None: ran.append(name) or [],
    )
    monkeypatch.setattr("real2sim.eval.dataset.list_views", lambda root, **kw: [])
    args = parser.parse_args(
        [
            "--data",
            str(tmp_path),
            "--backend",
            "oracle",
            "--backend",
            "visible-only",
            "--out",
            str(tmp_path / "res"),
        ]
    )
    assert cli.run(args) == 0
    assert ran == ["oracle", "visible-only"]
    summary = json.loads((tmp_path / "res" / "summary.json").read_text())
    assert [a["backend"] for a in summary["aggregates"]] == ["oracle", "visible-only"]
