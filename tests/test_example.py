"""The shipped example: the README's main command works and the scene is physically sane."""

from pathlib import Path

import pytest

from real2sim.io import load_observation
from real2sim.scene import make_scene
from real2sim.sim.settle import settle

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "data"


@pytest.mark.parametrize(
    "name,min_objects,min_retention",
    [
        ("table_example", 5, 0.8),  # measured 6/6 (coda, the default)
        ("shelf_example", 5, 0.7),  # measured 9/9 (coda, the default)
    ],
)
def test_example_scene_compiles_and_settles(tmp_path, name, min_objects, min_retention):
    obs = load_observation(EXAMPLES / name)
    res = make_scene(obs, tmp_path / "scene.xml")
    assert len(res.manifest["objects"]) >= min_objects
    assert res.manifest["input"]["T_wc_source"] == "given"
    s = settle(res.xml, 2.0)
    assert s.finite and s.max_translation < 0.5, "an object exploded or fell out of the scene"
    assert s.retention >= min_retention, [(o.name, o.translation, o.rotation) for o in s.objects]
