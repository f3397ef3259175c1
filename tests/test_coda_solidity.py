"""The hidden-interior prior on a decomposed sample (coda_model/solidity.py): an object's empty
cells between its seen surface and its own back are filled, a gap between two objects and a
gap the camera saw into stay open, and a cavity enclosed by one object is filled."""

import numpy as np
from down_camera import down_camera

from coda_model.solidity import fill_behind_surface

R = 32  # fine cells; the workspace is 0.32 m, so 1 cm per cell; cell k spans z = k cm - 16 cm


def _field(lab):
    return np.where(lab >= 0, -1.0, 1.0).astype(np.float32)


def _hollow_box():
    """A floor (label 0, cells z < 4) and a box (label 1, cells 10:16 x 10:16 x 4:14) of which
    the decomposition kept only the top and bottom layers and one side wall: the rest of its
    interior is empty (the leak of a sampled Omega)."""
    lab = np.full((R,) * 3, -1, np.int16)
    lab[:, :, :4] = 0
    lab[10:16, 10:16, 12:14] = 1  # top, seen (its top face is z = -0.02)
    lab[10:16, 10:16, 4:6] = 1  # bottom
    lab[10, 10:16, 4:14] = 1  # a side wall; the other sides are open
    return lab


def test_the_hollow_interior_behind_a_seen_top_is_filled():
    lab = _hollow_box()
    field = _field(lab)
    f2, l2, n = fill_behind_surface(field, lab, down_camera(1.0 + 0.019), truncation=3.0)
    assert (l2[10:16, 10:16, 4:14] == 1).all()
    assert (f2[10:16, 10:16, 4:14] < 0).all()
    assert n == int((lab[10:16, 10:16, 4:14] == -1).sum())
    assert (l2[:, :, :4] == 0).all()  # the floor is untouched
    assert (l2[:, :, 14:] == -1).all() and (l2[16:, :, 4:] == -1).all()  # nothing outside grows
    assert (lab[11:16, 10:16, 6:12] == -1).all()  # the inputs are not modified


def test_a_hidden_gap_between_two_objects_stays_open():
    lab = np.full((R,) * 3, -1, np.int16)
    lab[:, :, :4] = 0
    lab[10:16, 10:16, 4:8] = 2  # an object on the floor
    lab[10:16, 10:16, 10:14] = 1  # another one above it, 2 cells higher
    _, l2, n = fill_behind_surface(_field(lab), lab, down_camera(1.0 + 0.019), truncation=3.0)
    assert n == 0 and np.array_equal(l2, lab)


def test_a_gap_the_camera_saw_into_stays_open():
    lab = _hollow_box()
    lab[10:16, 10:16, 12:14] = -1  # no top: the camera looks into the box onto its bottom
    lab[10:16, 10:16, 4:6] = 1
    # the measured surface is the bottom's top face (z = -0.10): everything above it was seen
    _, l2, n = fill_behind_surface(_field(lab), lab, down_camera(1.0 + 0.099), truncation=3.0)
    assert n == 0 and np.array_equal(l2, lab)


def test_a_cavity_enclosed_by_one_object_is_filled_without_depth():
    lab = np.full((R,) * 3, -1, np.int16)
    lab[10:16, 10:16, 6:14] = 1
    lab[11:15, 11:15, 7:13] = -1  # a closed shell one cell thick
    f2, l2, n = fill_behind_surface(_field(lab), lab, down_camera(0.0), truncation=3.0)
    assert n == 4 * 4 * 6
    assert (l2[10:16, 10:16, 6:14] == 1).all() and (f2[10:16, 10:16, 6:14] < 0).all()
