"""The CSF stimulus geometry (paper §3.3.1): commanded frequency and contrast, exactly, in numpy."""

from __future__ import annotations

import json

import numpy as np
import pytest

from jnd.contrast import pair_contrast
from stimuli import geometry as geo
from stimuli.csf import CSFStimulus, csf_light, csf_stimulus
from stimuli.lab import LAB_DISPLAY, PAPER_CSF_FREQUENCIES_CPD

CONTRASTS = (0.005, 0.02, 0.1, 0.5)


@pytest.mark.parametrize("frequency_cpd", PAPER_CSF_FREQUENCIES_CPD)
def test_commanded_frequency_and_contrast_are_achieved(frequency_cpd):
    for contrast in CONTRASTS:
        s = csf_stimulus(frequency_cpd, contrast)
        assert abs(s.contrast - contrast) <= 1e-9 * contrast
        assert abs(s.frequency_cpd - frequency_cpd) <= 1e-9 * frequency_cpd
        assert abs(s.reference_frequency_cpd / frequency_cpd - 1) < 2.5e-3
        # Recompute independently: the largest Eq. (2) contrast over the pairs the vertex belongs to.
        pairs, pair_faces = geo.face_pairs(s.test.faces)
        around = geo.pairs_of_vertex(pairs, s.vertex)
        c = geo.pair_contrasts(s.test.vertices, pairs[around], s.light)
        assert np.isclose(c.max(), contrast, rtol=1e-9)
        assert np.array_equal(pairs[around][np.argmax(c)], s.pair)
        # Reference: a plane, contrast 0 everywhere.
        assert np.all(geo.pair_contrasts(s.reference.vertices, pairs, s.light) < 1e-12)


def test_displaced_pair_is_the_horizontal_one_to_the_right_of_the_vertex():
    s = csf_stimulus(2.0, 0.1)
    e0, e1, a, b = s.pair
    assert s.vertex == a  # one end of the cycle is the displaced vertex
    cycle = s.reference.vertices[b] - s.reference.vertices[a]
    assert cycle[0] > 0 and np.allclose(cycle[1:], 0.0, atol=1e-12)
    assert np.isclose(np.linalg.norm(cycle), np.sqrt(3) * s.edge_length)
    na, nb = geo.pair_normals(s.test.vertices, s.pair[None])
    assert np.isclose(pair_contrast(na, nb, s.light)[0], s.contrast)
    # Faces A and B are the ones the renderer draws with these ids.
    assert set(s.test.faces[s.pair_faces[0]]) == {e0, e1, a}
    assert set(s.test.faces[s.pair_faces[1]]) == {e0, e1, b}


def test_geometry_light_and_displacement():
    s = csf_stimulus(4.0, 0.05)
    assert np.array_equal(s.reference.faces, s.test.faces)
    moved = np.flatnonzero(np.any(s.reference.vertices != s.test.vertices, axis=1))
    assert moved.tolist() == [s.vertex]
    d = s.test.vertices[s.vertex] - s.reference.vertices[s.vertex]
    assert np.allclose(d, s.displacement * s.direction)
    assert np.isclose(np.rad2deg(np.arccos(s.direction @ [0, 0, 1])), 20.0)  # plane tilted by 20 deg
    # Light: 60 deg from the plane normal, from the left, the flat plane at luminance 0.5.
    assert np.isclose(s.light @ s.direction, 0.5) and s.light[0] < 0
    assert np.allclose(s.light, csf_light())
    assert np.allclose(s.reference.vertices[s.vertex], 0.0)  # centred on the camera's target
    # The plane spans extent_deg at the eye.
    half = np.abs(s.reference.vertices[:, 0]).max()
    assert np.isclose(np.rad2deg(2 * np.arctan(half / 100.0)), s.extent_deg, rtol=0.05)


def test_zero_contrast_gives_the_reference():
    s = csf_stimulus(8.0, 0.0)
    assert s.displacement == 0.0
    assert np.array_equal(s.test.vertices, s.reference.vertices)


def test_metadata_round_trips_through_json():
    s = csf_stimulus(5.66, 0.02)
    d = json.loads(json.dumps(s.to_dict()))
    assert d["kind"] == "csf" and d["schema_version"] == 1
    assert d["frequency_cpd_commanded"] == 5.66 and np.isclose(d["frequency_cpd"], 5.66)
    assert d["contrast_commanded"] == 0.02 and np.isclose(d["contrast"], 0.02)
    assert d["displacement_units"] == "cm" and d["displacement"] > 0
    assert len(d["light_model"]) == 3 and d["vertex"] == s.vertex and len(d["pair"]) == 4
    assert d["camera"]["viewport_px"] == [960, 1080]
    assert isinstance(s, CSFStimulus)


@pytest.mark.parametrize("args, kwargs, match", [
    ((0.0, 0.1), {}, "frequency_cpd=0.0"),
    ((40.0, 0.1), {}, "Nyquist"),
    ((2.0, 1.0), {}, r"contrast=1.0: must be in \[0, 1\)"),
    ((2.0, -0.1), {}, "contrast=-0.1"),
    ((2.0, float("nan")), {}, "contrast=nan"),
    ((2.0, 0.1), {"tilt_deg": 85.0}, "tilt_deg=85.0"),
    ((2.0, 0.1), {"light_polar_deg": 90.0}, "light_polar_deg=90.0"),
    ((2.0, 0.1), {"extent_deg": 0.0}, "extent_deg=0.0"),
    ((0.2, 0.1), {"extent_deg": 1.0}, "too low for extent_deg"),
])
def test_bad_arguments_name_the_parameter(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        csf_stimulus(*args, **kwargs)


def test_other_displays_and_viewports():
    from jnd.display import Display

    near = Display(viewing_distance_cm=50.0)
    s = csf_stimulus(4.0, 0.1, display=near, viewport_px=(640, 720))
    assert s.camera.viewport_px == (640, 720) and s.camera.position[2] == 50.0
    assert np.isclose(s.frequency_cpd, 4.0) and np.isclose(s.contrast, 0.1)
    assert s.display is near and LAB_DISPLAY.viewing_distance_cm == 100.0
