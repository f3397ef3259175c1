"""Pose retention: an object dropped from 5 cm is not retained, one resting on the table is."""

import mujoco
import numpy as np
import pytest

from real2sim.eval.retention import is_retained, retention_fraction, settle_compiled, settle_model

XML = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <body name="env_00"><geom type="box" size="0.5 0.5 0.02" pos="0 0 -0.02"/></body>
    <body name="object_00" pos="0 0 {z0}">
      <freejoint name="object_00_joint"/>
      <geom type="box" size="0.03 0.03 0.03" mass="0.2"/>
    </body>
    <body name="object_01" pos="0.2 0 {z1}">
      <freejoint name="object_01_joint"/>
      <geom type="box" size="0.03 0.03 0.03" mass="0.2"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(XML.format(z0=0.03, z1=0.03 + 0.05))


@pytest.mark.parametrize("settler", [settle_model, settle_compiled])
def test_hovering_object_not_retained(model, settler):
    res = {o.name: o for o in settler(model, 2.0)}
    assert set(res) == {"object_00", "object_01"}
    assert res["object_00"].retained and res["object_00"].translation < 0.002
    assert not res["object_01"].retained
    assert res["object_01"].translation == pytest.approx(0.05, abs=0.004)
    assert retention_fraction(list(res.values())) == pytest.approx(0.5)
    assert retention_fraction(list(res.values()), ["object_00"]) == 1.0
    assert retention_fraction(list(res.values()), ["object_00", "missing"]) == 0.5


def test_criterion_is_inclusive_at_the_limits():
    assert is_retained(0.010, np.deg2rad(10.0))
    assert not is_retained(0.0101, 0.0)
    assert not is_retained(0.0, np.deg2rad(10.1))
    assert np.isnan(retention_fraction([], []))
