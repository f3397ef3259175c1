"""The gravity prior on a decomposed sample (coda_model/support.py): the hidden gap under an
object is filled down to what it rests on, never where the camera saw through the gap, never
farther than ``reach``, and never into another object."""

import numpy as np
from down_camera import down_camera

from coda_model.support import rest_on_support, support_gaps

R = 32  # fine cells; the workspace is 0.32 m, so 1 cm per cell


def _scene(gap: int):
    """A floor (label 0, cells z < 4) and a box (label 1) whose lowest cell is ``gap`` cells
    above it; a second box (label 2) stands on the floor beside it."""
    lab = np.full((R,) * 3, -1, np.int16)
    lab[:, :, :4] = 0
    lab[10:16, 10:16, 4 + gap : 12 + gap] = 1
    lab[20:24, 20:24, 4:9] = 2
    field = np.where(lab >= 0, -1.0, 1.0).astype(np.float32)
    return field, lab


def test_the_gap_under_a_hovering_object_is_filled_down_to_the_floor():
    field, lab = _scene(gap=2)
    obs = down_camera(1.0 + 0.02)  # the camera measured the box's top, z = -0.02 (cell 14)
    f2, l2, n = rest_on_support(field, lab, obs, truncation=3.0, reach=0.03, sink=0.0)
    assert n == 6 * 6 * 2
    assert (l2[10:16, 10:16, 4:6] == 1).all()
    assert (f2[10:16, 10:16, 4:6] < 0).all()
    assert (l2[:, :, :4] == 0).all() and (l2[20:24, 20:24, 4:9] == 2).all()  # others untouched
    assert (lab[10:16, 10:16, 4:6] == -1).all()  # the inputs are not modified


def test_a_gap_wider_than_reach_stays_open():
    field, lab = _scene(gap=5)
    _, l2, n = rest_on_support(field, lab, down_camera(0.0), truncation=3.0, reach=0.03, sink=0.0)
    assert n == 0 and np.array_equal(l2, lab)


def test_a_gap_the_camera_saw_through_stays_open():
    field, lab = _scene(gap=2)
    # the camera measured the floor (z = -0.12) through the box's columns: the gap is seen free
    _, l2, n = rest_on_support(
        field, lab, down_camera(1.0 + 0.12), truncation=3.0, reach=0.03, sink=0.0
    )
    assert n == 0 and np.array_equal(l2, lab)


def test_the_fill_stops_at_an_object_underneath():
    lab = np.full((R,) * 3, -1, np.int16)
    lab[:, :, :4] = 0
    lab[8:18, 8:18, 4:8] = 2  # a wide object on the floor
    lab[10:16, 10:16, 10:14] = 1  # an object 2 cells above it
    cells = support_gaps(lab, 1, reach=3)
    assert len(cells) == 6 * 6 * 2
    assert set(cells[:, 2].tolist()) == {8, 9}
    assert support_gaps(lab, 2, reach=3).shape == (0, 3)  # already on the floor


def test_an_object_on_the_environment_takes_the_top_of_it_and_one_on_an_object_does_not():
    lab = np.full((R,) * 3, -1, np.int16)
    lab[:, :, :4] = 0
    lab[8:18, 8:18, 4:8] = 2  # on the floor
    lab[10:16, 10:16, 10:14] = 1  # 2 cells above object 2
    cells = support_gaps(lab, 2, reach=3, sink=2)
    assert len(cells) == 10 * 10 * 2 and set(cells[:, 2].tolist()) == {2, 3}
    cells = support_gaps(lab, 1, reach=3, sink=2)  # stops at object 2: the gap only
    assert set(cells[:, 2].tolist()) == {8, 9}
    _, l2, n = rest_on_support(np.where(lab >= 0, -1.0, 1.0), lab, down_camera(0.0), 3.0, sink=0.02)
    assert n == 6 * 6 * 2 + 10 * 10 * 2
    assert (l2[8:18, 8:18, 2:4] == 2).all() and (l2[:8, :, :4] == 0).all()
