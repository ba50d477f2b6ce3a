"""Stimulus geometry without GL: lattice, icosphere, face pairs, solver, the lab camera."""

from __future__ import annotations

import numpy as np
import pytest

from jnd.display import Display, LAB_VIEWING_DISTANCE_CM
from jnd.perception import CSF
from stimuli import geometry as geo
from stimuli.lab import (LAB_DISPLAY, PAPER_CSF_FREQUENCIES_CPD, half_viewport_px, paper_mask_contrasts,
                         stimulus_camera)


def _edges(faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.sort(e, axis=1)


def test_triangular_lattice_is_equilateral_and_counter_clockwise():
    uw, faces, centre = geo.triangular_lattice(5, 4, edge=0.7)
    assert np.allclose(uw[centre], 0.0)
    p = uw[faces]
    lengths = np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2)
    assert np.allclose(lengths, 0.7, rtol=1e-12)
    signed = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    assert np.all(signed > 0)
    # Six neighbours of the centre, at 30 + 60 k degrees.
    edges = _edges(faces)
    nbrs = np.unique(edges[np.any(edges == centre, axis=1)])
    nbrs = nbrs[nbrs != centre]
    angles = np.sort(np.rad2deg(np.arctan2(uw[nbrs, 1], uw[nbrs, 0])) % 360)
    assert np.allclose(angles, [30, 90, 150, 210, 270, 330])
    # Every face pair of an equilateral lattice has its opposite vertices sqrt(3) * edge apart.
    pairs, _ = geo.face_pairs(faces)
    d = np.linalg.norm(uw[pairs[:, 2]] - uw[pairs[:, 3]], axis=1)
    assert np.allclose(d, np.sqrt(3) * 0.7)


@pytest.mark.parametrize("kwargs, match", [
    (dict(half_columns=0, half_rows=3), "half_columns=0"),
    (dict(half_columns=2, half_rows=1.5), "half_rows=1.5"),
    (dict(half_columns=2, half_rows=2, edge=-1.0), "edge=-1.0"),
])
def test_triangular_lattice_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        geo.triangular_lattice(**kwargs)


def test_tilted_plane_basis_is_orthonormal_and_tilted_back():
    b = geo.tilted_plane_basis(20.0)
    assert np.allclose(b @ b.T, np.eye(3))
    assert np.allclose(np.cross(b[0], b[1]), b[2])
    assert np.isclose(np.rad2deg(np.arccos(b[2] @ [0, 0, 1])), 20.0)
    assert b[1, 2] < 0 and b[2, 1] > 0  # the top recedes, the normal points up and towards +z


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_icosphere_counts_unit_radius_outward_and_closed(k):
    v, f = geo.icosphere(k)
    assert v.shape == (10 * 4**k + 2, 3) and f.shape == (20 * 4**k, 3)
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0)
    n = geo.face_normals(v, f)
    assert np.all(np.sum(n * v[f].mean(axis=1), axis=1) > 0)  # outward winding
    _, counts = np.unique(_edges(f), axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed, manifold
    pairs, _ = geo.face_pairs(f)
    assert pairs.shape[0] == 30 * 4**k  # one pair per edge
    if k == 3:  # the paper's sphere: 642 vertices, 1280 faces
        assert (v.shape[0], f.shape[0]) == (642, 1280)


def test_icosphere_rejects_bad_subdivisions():
    with pytest.raises(ValueError, match="subdivisions=-1"):
        geo.icosphere(-1)


def test_face_pairs_of_a_closed_icosphere():
    """Every edge of a closed, consistently wound mesh is one pair: E = 3F/2 (Euler), and each pair's
    face A is (e0, e1, a), face B (e1, e0, b), in the winding of the mesh's faces."""
    v, f = geo.icosphere(2)  # 320 faces -> 480 edges
    pairs, pair_faces = geo.face_pairs(f)
    assert len(pairs) == 3 * len(f) // 2 == 480
    assert len({frozenset(p[:2]) for p in pairs.tolist()}) == 480  # each edge once
    for (e0, e1, a, b), (fa, fb) in zip(pairs, pair_faces):
        assert list(np.roll(f[fa], -list(f[fa]).index(e0))) == [e0, e1, a]
        assert list(np.roll(f[fb], -list(f[fb]).index(e1))) == [e1, e0, b]


def test_pair_contrast_matches_eq3_and_frequency_matches_viewing():
    from jnd.contrast import pair_contrast_eq3
    from jnd.display import Viewing

    v, f = geo.icosphere(3)
    pairs, _ = geo.face_pairs(f)
    light = np.array([0.3, 0.4, 0.866])
    light /= np.linalg.norm(light)
    na, nb = geo.pair_normals(v, pairs)
    lit = (na @ light > 0) & (nb @ light > 0)
    c = geo.pair_contrasts(v, pairs, light)
    assert np.allclose(c[lit], pair_contrast_eq3(na[lit], nb[lit], light), atol=1e-12)
    cam = stimulus_camera()
    v4 = 4.0 * v
    f_ours = geo.pair_frequencies_cpd(v4, pairs, cam, LAB_DISPLAY)
    f_jnd = Viewing(display=LAB_DISPLAY, camera=cam).frequency_cpd(v4[pairs[:, 2]], v4[pairs[:, 3]])
    assert np.array_equal(f_ours, f_jnd)


def test_solve_bracketed_finds_roots_and_rejects_unbracketed():
    root = geo.solve_bracketed(lambda x: x**3 - 2.0, 0.0, 2.0)
    assert abs(root - 2 ** (1 / 3)) < 1e-12
    assert geo.solve_bracketed(lambda x: x, 0.0, 1.0) == 0.0
    with pytest.raises(ValueError, match="not bracketed"):
        geo.solve_bracketed(lambda x: x + 1.0, 0.0, 1.0)


@pytest.mark.parametrize("fn, lo, hi, root, max_evals", [
    (lambda x: x**3 - 2.0, 0.0, 2.0, 2 ** (1 / 3), 12),          # smooth: interpolation steps
    (lambda x: np.tanh(50 * (x - 0.3)), 0.0, 4.0, 0.3, 20),       # flat far from the root
    (lambda x: -1.0 if x < 1 / 3 else 1.0, 0.0, 1.0, 1 / 3, 55),  # a step: only bisection helps
    (lambda x: (x - 1e-9) * 1e12, 0.0, 1.0, 1e-9, 6),              # a root near 0 (absolute xtol)
])
def test_solve_bracketed_meets_its_tolerance_in_few_evaluations(fn, lo, hi, root, max_evals):
    calls = []

    def counted(x):
        calls.append(x)
        return fn(x)

    x = geo.solve_bracketed(counted, lo, hi, xtol=1e-16, rtol=1e-13)
    # the tolerance the stimuli ask for (stimuli/csf.py and masking.py), plus one ulp of slack
    assert abs(x - root) <= 1e-16 + 1e-13 * abs(root) + np.spacing(root)
    assert all(lo <= c <= hi for c in calls)  # never outside the bracket
    # bisection from [lo, hi] to that tolerance takes log2((hi - lo) / tol) halvings: 44 for the cubic
    assert len(calls) <= max_evals


def test_bracket_and_solve_grows_the_bracket_then_bisects():
    ends = []

    def fn(x):
        ends.append(x)
        return x - 3.0  # root 3

    root = geo.bracket_and_solve(fn, 0.0, 1e-3, limit=8.0, error="x: cannot be reached")
    assert abs(root - 3.0) < 1e-12
    # Upper ends tried: 1e-3 * 2**k until fn >= 0, i.e. up to 1e-3 * 2**12 = 4.096 (2.048 < 3 <= 4.096).
    assert max(ends) == 1e-3 * 2**12
    # A root at 5: the next end would be 8.192 > limit, so it is refused before being evaluated.
    with pytest.raises(ValueError, match="x: cannot be reached"):
        geo.bracket_and_solve(lambda x: x - 5.0, 0.0, 1e-3, limit=8.0, error="x: cannot be reached")
    with pytest.raises(ValueError, match="too far"):  # no growth allowed: limit = hi
        geo.bracket_and_solve(lambda x: x - 2.0, 0.0, 1.0, limit=1.0, error="too far")


def test_vertex_normals_of_the_icosphere_are_radial():
    v, f = geo.icosphere(3)
    n = geo.vertex_normals(v, f)
    assert np.all(np.sum(n * v, axis=1) > 0.999)


def test_lab_set_up_matches_the_paper():
    assert PAPER_CSF_FREQUENCIES_CPD == (1.12, 2.0, 2.83, 4.0, 5.66, 8.0, 11.30, 16.0)
    assert LAB_DISPLAY.viewing_distance_cm == LAB_VIEWING_DISTANCE_CM == 100.0
    assert LAB_DISPLAY.resolution_px == (1920, 1080) and np.isclose(LAB_DISPLAY.diagonal_in, 23.0)
    masks = paper_mask_contrasts()
    threshold = 1.0 / float(CSF()(2.0))
    assert masks.shape == (7,)
    assert np.allclose(masks / threshold, np.geomspace(0.6, 4.0, 7))
    assert np.isclose(threshold, 0.0212, atol=1e-4)  # csf(2) = 47.2 (Eq. 6)
    with pytest.raises(ValueError, match="frequency_cpd=0"):
        paper_mask_contrasts(0)


def test_stimulus_camera_sits_at_the_eye():
    cam = stimulus_camera()
    assert cam.viewport_px == (960, 1080)
    assert cam.position == (0.0, 0.0, 100.0)
    # One centimetre at the screen's distance spans one centimetre of screen.
    assert np.isclose(cam.focal_px, 100.0 * LAB_DISPLAY.pixels_per_cm)
    assert np.isclose(cam.fov_deg, 16.30, atol=0.01)  # 2 atan(28.64 cm / 2 / 100 cm)
    small = stimulus_camera(viewport_px=(320, 240))
    assert np.isclose(small.focal_px, cam.focal_px)
    with pytest.raises(ValueError, match="width must be even"):
        half_viewport_px(Display(resolution_px=(1921, 1080)))
