"""Oracle on a generated scene, and the CLI end to end (needs the synthetic generator)."""

import json
import os
import subprocess
import sys
from dataclasses import replace

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

import real2sim.eval.baselines  # noqa: F401  (registers oracle, visible-only)
from real2sim.eval.aggregate import aggregate
from real2sim.eval.dataset import list_views
from real2sim.eval.harness import HarnessConfig, evaluate_backend
from real2sim.eval.specs import SHIPPED, SpecSet, load_spec, materialize


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    pytest.importorskip("real2sim.synth.dataset")
    root = tmp_path_factory.mktemp("synth")
    spec = load_spec(SHIPPED["fixed-small"])
    spec = replace(
        spec,
        sets=(SpecSet("table", 1, 910001),),
        generator=dict(spec.generator, width=320, height=240, views=1),
    )
    materialize(spec, root)
    return root


def test_shipped_specs_are_valid():
    for name, path in SHIPPED.items():
        s = load_spec(path)
        assert s.name == name
        assert {x.layout for x in s.sets} == {"table", "shelf", "container"}
        views = s.generator["views"] * sum(x.n for x in s.sets)
        assert views == s.expected_views
    small = load_spec(SHIPPED["fixed-small"])
    large = load_spec(SHIPPED["fixed-large"])
    assert small.expected_views == 36
    assert not {x.seed for x in small.sets} & {x.seed for x in large.sets}


def test_oracle_on_generated_scene(data, tmp_path):
    views = list_views(data)
    assert len(views) == 1
    res = evaluate_backend("oracle", views, tmp_path, HarnessConfig())
    agg = aggregate(res)
    assert agg.n_targets >= 3 and agg.n_matched == agg.n_targets
    assert agg.complete_f5 > 0.95
    assert agg.input_f5 > 0.9  # sensor noise on the observed depth
    assert agg.retention > 0.9


def test_cli_smoke(data, tmp_path):
    out = tmp_path / "res"
    cmd = [
        sys.executable,
        "-m",
        "real2sim.cli",
        "eval",
        "--data",
        str(data),
        "--backend",
        "visible-only",
        "--backend",
        "oracle",
        "--out",
        str(out),
        "--no-retention",
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "| visible-only |" in p.stdout and "| oracle |" in p.stdout  # the flag repeated
    assert (out / "table.md").is_file()
    s = json.loads((out / "summary.json").read_text())
    assert [a["backend"] for a in s["aggregates"]] == ["visible-only", "oracle"]
    bad = subprocess.run(
        [sys.executable, "-m", "real2sim.cli", "eval", "--data", str(data), "--backend", "nope"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "Available backends" in bad.stderr
