"""Display model, perceptual model, params.toml and contrast: reference values derived by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jnd.contrast import luminance, michelson, pair_contrast, pair_contrast_eq3
from jnd.display import Camera, Display
from jnd.errors import ParamsError
from jnd.params import load_params, model_from_dict, model_to_toml
from jnd.perception import CSF, Masking, PerceptualModel, Psychometric

# ----------------------------------------------------------------------------- display (Eqs. 4-5)


def test_pixels_per_cm_eq5_paper_screen():
    # Eq. (5): sqrt(1920^2 + 1080^2) / (23 in * 2.54 cm/in) = 2202.9071 / 58.42 = 37.7081 px/cm
    assert Display().pixels_per_cm == pytest.approx(2202.9071 / 58.42, rel=1e-7)


def test_cycles_per_degree_eq4_exact_and_small_angle():
    d = Display(viewing_distance_cm=50.0)
    # one degree spans 2 * 50 * tan(0.5 deg) = 0.8726868 cm = 0.8726868 * 37.70810 = 32.90736 px
    assert d.pixels_per_degree == pytest.approx(0.8726868 * 37.708099, rel=1e-6)
    # a cycle of 10 px is 10 / 32.90736 deg: 3.290736 cpd (Eq. 4 exact)
    assert float(d.cycles_per_degree(10.0)) == pytest.approx(3.290736, rel=1e-6)
    # small-angle form: 50 * pi / 180 * 37.708099 / 10 = 3.290728 cpd; the two differ by 2.5e-5 (relative)
    assert float(d.cycles_per_degree_small_angle(10.0)) == pytest.approx(50 * math.pi / 180 * 37.708099 / 10, rel=1e-7)
    ratio = float(d.cycles_per_degree(10.0) / d.cycles_per_degree_small_angle(10.0))
    assert ratio - 1 == pytest.approx(math.tan(math.radians(0.5)) / math.radians(0.5) - 1, rel=1e-6)


def test_cycles_per_degree_capped_at_nyquist():
    d = Display()
    assert float(d.cycles_per_degree(0.5)) == pytest.approx(d.nyquist_cpd)
    assert float(d.cycle_px(d.cycles_per_degree(7.0))) == pytest.approx(7.0)


def test_display_validation():
    with pytest.raises(ValueError, match="diagonal_cm=-1"):
        Display(diagonal_cm=-1)
    with pytest.raises(ValueError, match="viewing_distance_cm=0"):
        Display(viewing_distance_cm=0)
    with pytest.raises(ValueError, match="resolution_px"):
        Display(resolution_px=(1920, 0))
    with pytest.raises(ValueError, match="diagonal_in=nan"):
        Display.from_diagonal_in(float("nan"))
    with pytest.raises(ValueError, match="frequency_cpd"):
        Display().cycle_px(0.0)


def test_camera_projection_known_segment():
    # Camera at z = 10 looking at the origin, 60 deg vertical fov, 1080 px high viewport:
    # focal = 540 / tan(30 deg) = 935.307 px; a 1-unit segment at depth 10 parallel to the screen
    # spans 93.5307 px; seen at 45 deg out of the screen plane it spans ~ 93.5307 * cos(45 deg).
    cam = Camera(position=(0, 0, 10), target=(0, 0, 0), fov_deg=60, viewport_px=(1920, 1080))
    assert cam.focal_px == pytest.approx(540 / math.tan(math.radians(30)))
    assert float(cam.length_px([-0.5, 0, 0], [0.5, 0, 0])) == pytest.approx(93.5307, rel=1e-5)
    px, depth = cam.project_px([[0, 0, 0]])
    np.testing.assert_allclose(px, [[960, 540]])
    np.testing.assert_allclose(depth, [10])
    tilted = float(cam.length_px([-0.5 * math.cos(math.pi / 4), 0, -0.5 * math.sin(math.pi / 4)],
                                 [0.5 * math.cos(math.pi / 4), 0, 0.5 * math.sin(math.pi / 4)]))
    assert tilted == pytest.approx(93.5307 * math.cos(math.pi / 4), rel=0.01)


def test_segment_lengths_px_equal_length_px_bit_for_bit(rng):
    # segment_lengths_px projects each point once and gathers; the numbers must be length_px's exactly,
    # including segments with an end behind the camera (its fallback) and in the camera's plane, and
    # over more segments than one block.
    from jnd.display import _SEGMENT_BLOCK

    cam = Camera(position=(0.3, 0.2, 2.0), target=(0, 0, 0), fov_deg=60, viewport_px=(1920, 1080))
    pts = rng.normal(size=(500, 3))
    pts[:20, 2] = 3.0 + rng.random(20)  # behind the camera (it looks towards -z from z = 2)
    pts[20] = np.asarray(cam.position) + cam.basis()[0]  # depth 0: in the camera's plane, one unit to its right
    n = _SEGMENT_BLOCK + 1000
    i, j = rng.integers(0, 500, n), rng.integers(0, 500, n)
    i[:50] = 20
    expected = cam.length_px(pts[i], pts[j])
    got = cam.segment_lengths_px(pts, i, j)
    assert got.shape == (n,)
    assert got.tobytes() == expected.tobytes()


def test_camera_view_projection_matches_project_px():
    cam = Camera(position=(1, 2, 3), target=(0.2, -0.1, 0.3), up=(0, 0, 1), fov_deg=40, viewport_px=(800, 600))
    pts = np.array([[0.1, 0.2, 0.3], [-0.3, 0.1, 0.5]])
    clip = (cam.view_projection() @ np.c_[pts, np.ones(2)].T).T
    ndc = clip[:, :2] / clip[:, 3:4]
    px_gl = (ndc + 1) / 2 * np.array([800, 600])
    np.testing.assert_allclose(cam.project_px(pts)[0], px_gl, rtol=1e-10)


def test_camera_validation():
    with pytest.raises(ValueError, match="fov_deg=180"):
        Camera(fov_deg=180)
    with pytest.raises(ValueError, match="target"):
        Camera(position=(0, 0, 0), target=(0, 0, 0))
    with pytest.raises(ValueError, match="up="):
        Camera(position=(0, 0, 1), target=(0, 0, 0), up=(0, 0, 1))


def test_default_camera_frames_the_model():
    bounds = np.array([[-1.0, -2.0, -0.5], [3.0, 1.0, 0.5]])
    cam = Camera.framing(bounds, viewport_px=(1920, 1080))
    corners = np.array([[x, y, z] for x in bounds[:, 0] for y in bounds[:, 1] for z in bounds[:, 2]])
    px, depth = cam.project_px(corners)
    assert np.all(depth > 0)
    assert np.all((px >= 0) & (px <= [1920, 1080]))
    assert cam.distance == pytest.approx(np.linalg.norm(bounds[1] - bounds[0]))


# ----------------------------------------------------------------------------- perceptual model (Eqs. 6-8, 11)


def test_csf_eq6_values():
    c = CSF()
    # csf(2) = (1 + 15.13 + 2/0.0096) * exp(-2**0.64) = 224.46333 * exp(-1.558329) = 224.46333 * 0.210489 = 47.2467
    assert float(c(2.0)) == pytest.approx(47.2467, rel=1e-5)
    # csf(16) = (16.13 + 1666.667) * exp(-16**0.64) = 1682.797 * exp(-5.898) = 1682.797 * 0.0027475 = 4.6234
    assert float(c(16.0)) == pytest.approx(4.6234, rel=1e-4)
    # csf(0) = 1 - a = 16.13
    assert float(c(0.0)) == pytest.approx(16.13)
    # The paper: "a peak in sensitivity at around 2 cpd"; DESIGN.md: peak ~47 near 1.8-2 cpd.
    assert 1.6 < c.peak_cpd() < 2.0
    assert 47.0 < float(c(c.peak_cpd())) < 48.0


def test_masking_eq7_values():
    m = Masking()
    # k1*k2 = 0.0078*88.29 = 0.688662; masking(1) = (1 + 0.688662**4.207)**(1/4.207)
    #   = (1 + exp(4.207 * -0.3730047))**0.2376991 = (1 + exp(-1.5692307))**0.2376991
    #   = 1.2082053**0.2376991 = exp(0.2376991 * 0.1891258) = exp(0.0449552) = 1.045983
    assert float(m(1.0)) == pytest.approx(1.045983, rel=1e-6)
    # far above threshold masking ~ k1*k2*c (slope 1 for s = 1): masking(100) / 100 -> 0.68866
    assert float(m(100.0)) / 100 == pytest.approx(0.688662, rel=1e-4)
    assert float(m(0.0)) == 1.0
    assert m.gain == pytest.approx(0.688662, rel=1e-6)


def test_threshold_eq8_and_psychometric_eq11():
    model = PerceptualModel()
    # No mask: T = masking(0) / csf(f) = 1 / csf(f).
    assert float(model.threshold(0.0, 2.0)) == pytest.approx(1 / 47.2467, rel=1e-5)
    # With a mask at the CSF threshold (c * csf = 1): T = masking(1) / csf(f) = 1.045983 / 47.24672.
    assert float(model.threshold(1 / 47.24672, 2.0)) == pytest.approx(1.045983 / 47.24672, rel=1e-6)
    # Eq. (11): p(T) = 1 - exp(-1) = 0.632121
    assert float(Psychometric()(0.5, 0.5)) == pytest.approx(0.6321206, rel=1e-7)
    # delta_c / T at p = 0.95 with beta = 3.6: (ln 20)**(1/3.6) = exp(ln(2.995732) / 3.6) = exp(0.3047747) = 1.356319
    assert Psychometric().ratio_at(0.95) == pytest.approx(1.356319, rel=1e-6)


def test_model_validation_messages():
    with pytest.raises(ValueError, match=r"csf.f0=-1.0: must be a finite number > 0"):
        CSF(f0=-1)
    with pytest.raises(ValueError, match=r"csf.a=2: must be finite and < 1"):
        CSF(a=2)
    with pytest.raises(ValueError, match=r"masking.b=0.0"):
        Masking(b=0)
    with pytest.raises(ValueError, match=r"psychometric.beta=nan"):
        Psychometric(beta=float("nan"))
    with pytest.raises(ValueError, match="probability=1"):
        Psychometric().ratio_at(1)


# ----------------------------------------------------------------------------- params.toml


def test_params_round_trip(tmp_path):
    model = PerceptualModel(csf=CSF(a=-10, f0=0.02, p=0.7), psychometric=Psychometric(2.5))
    path = tmp_path / "params.toml"
    path.write_text(model_to_toml(model) + "\n[provenance]\nfiles = ['a.tsv']\n")
    assert load_params(path) == model


@pytest.mark.parametrize(
    "text, match",
    [
        ("[csf]\na=1\n", "missing 'schema_version'"),
        ("schema_version = 2\n", "schema_version=2"),
        ("schema_version = 1\n[csf]\na=-15.13\nf0=0.0096\np=0.64\n", r"missing section \[masking\]"),
        ("schema_version = 1\n[csf]\na=-15.13\nf0=0.0096\np=0.64\nq=1\n", "unknown key csf.q"),
        ("schema_version = 1\n[cfs]\n", "unknown key 'cfs'"),
        ("schema_version = 1\n[csf]\na='x'\nf0=0.0096\np=0.64\n[masking]\nk1=1\nk2=1\ns=1\nb=1\n[psychometric]\nbeta=3\n",
         r"csf.a='x': expected a number"),
        ("schema_version = 1\n[csf]\na=-15\nf0=0.0096\n[masking]\nk1=1\nk2=1\ns=1\nb=1\n[psychometric]\nbeta=3\n",
         "missing key csf.p"),
        ("schema_version = 1\n[csf]\na=-15\nf0=-1\np=1\n[masking]\nk1=1\nk2=1\ns=1\nb=1\n[psychometric]\nbeta=3\n",
         r"csf.f0=-1.0"),
        ("schema_version = 1\n[csf\n", "not valid TOML"),
    ],
)
def test_params_errors_name_file_and_key(tmp_path, text, match):
    path = tmp_path / "p.toml"
    path.write_text(text)
    with pytest.raises(ParamsError, match=match) as info:
        load_params(path)
    assert str(path) in str(info.value)


def test_params_missing_file(tmp_path):
    with pytest.raises(ParamsError, match="no such parameters file"):
        load_params(tmp_path / "absent.toml")


def test_model_from_dict_requires_table():
    with pytest.raises(ParamsError, match="expected a table"):
        model_from_dict([1, 2], source="x")


# ----------------------------------------------------------------------------- contrast (Eqs. 1-3)


def _rot_y(phi):
    return np.array([math.sin(phi), 0.0, math.cos(phi)])


def test_two_face_contrast_light_on_one_normal():
    # n1 = z, n2 tilted by phi about y, light along n1: L1 = 1, L2 = cos(phi),
    # c = (1 - cos phi) / (1 + cos phi) = tan(phi/2)**2.  phi = 30 deg: tan(15 deg)**2 = 0.0717968
    n1, n2 = np.array([0.0, 0.0, 1.0]), _rot_y(math.radians(30))
    light = n1
    assert float(pair_contrast(n1, n2, light)) == pytest.approx(0.0717968, rel=1e-6)
    # Eq. (3): the light is at theta = phi/2 = 15 deg from the bisector, in the plane of n1 - n2
    # (cos alpha = +-1): |tan 15 * tan 15| -- the same number.
    assert float(pair_contrast_eq3(n1, n2, light)) == pytest.approx(0.0717968, rel=1e-6)


def test_two_face_contrast_light_perpendicular_to_fold_axis_is_zero():
    # Light along the fold axis (y): both faces receive l.n = 0 -> both unlit -> contrast 0;
    # light in the bisector plane tilted towards y: equal luminance -> contrast 0 (cos alpha = 0).
    n1, n2 = np.array([0.0, 0.0, 1.0]), _rot_y(math.radians(40))
    bis = (n1 + n2) / np.linalg.norm(n1 + n2)
    light = bis * math.cos(0.6) + np.array([0, 1.0, 0]) * math.sin(0.6)
    assert float(pair_contrast(n1, n2, light)) == pytest.approx(0.0, abs=1e-15)
    assert float(pair_contrast(n1, n2, np.array([0.0, 1.0, 0.0]))) == 0.0


def test_contrast_unlit_cases():
    n1, n2 = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])
    # one face lit, the other facing away: |L1 - 0| / (L1 + 0) = 1
    assert float(pair_contrast(n1, n2, n1)) == 1.0
    # neither lit: defined as 0
    assert float(pair_contrast(n1, n1, -n1)) == 0.0
    assert float(michelson(0.0, 0.0)) == 0.0
    np.testing.assert_allclose(luminance([[0, 0, 1], [0, 0, -1]], [0, 0, 1]), [1.0, 0.0])


unit = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(lambda v: np.linalg.norm(v) > 0.2)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(unit, unit, unit)
def test_eq2_equals_eq3_wherever_both_faces_are_lit(a, b, l):
    n1, n2, light = (np.array(x) / np.linalg.norm(x) for x in (a, b, l))
    if light @ n1 <= 1e-3 or light @ n2 <= 1e-3 or np.linalg.norm(n1 + n2) < 1e-3:
        return
    assert float(pair_contrast(n1, n2, light)) == pytest.approx(float(pair_contrast_eq3(n1, n2, light)), rel=1e-9, abs=1e-12)
