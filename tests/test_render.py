"""The renderer on the offscreen (EGL) path: exact pixels, the paper's stimuli as rendered, transfer and dithering.

Reference values: Eq. (1) and Eq. (2) evaluated in float64 numpy on the same geometry
(``stimuli.geometry``); the frequency of a pair measured on the face-id pass from the centroids of
its two faces (for a pair ``(e0, e1, a, b)`` the screen-space centroids differ by ``(P(b) - P(a)) / 3``,
so the cycle is three times their distance), converted by Eq. (4).
"""

from __future__ import annotations

import numpy as np
import pytest

from jnd.display import Camera
from jnd.lighting import camera_light
from jnd.mesh import Mesh, load_mesh
from jnd.perception import PerceptualModel
from stimuli import geometry as geo
from stimuli.csf import csf_stimulus
from stimuli.lab import LAB_DISPLAY, PAPER_CSF_FREQUENCIES_CPD, paper_mask_contrasts
from stimuli.masking import masking_stimulus
from stimuli.render import Renderer
from stimuli.transfer import Calibration, GammaTransfer, bayer_thresholds, decode_codes, encode_codes

W, H = 1920, 1080
LSB = 1.0 / 255.0


@pytest.fixture(scope="module")
def linear(gl_context):
    """Gamma 1, no dithering, no multisampling: codes are the luminance, rounded."""
    r = Renderer(gl_context, (W, H), transfer=GammaTransfer(1.0), dither=False)
    yield r
    r.release()


@pytest.fixture(scope="module")
def lab(gl_context):
    """The lab configuration: gamma 2.2, dithering, 8 bits."""
    r = Renderer(gl_context, (W, H))
    yield r
    r.release()


def _interior(face: np.ndarray) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood shows the same face."""
    f = np.pad(face, 1, constant_values=-2)
    same = np.ones(face.shape, dtype=bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            same &= f[1 + dy:1 + dy + face.shape[0], 1 + dx:1 + dx + face.shape[1]] == face
    return same & (face >= 0)


def _pair_region(stimulus, slot: int, margin: int = 4) -> tuple[int, int, int, int]:
    px, _ = stimulus.camera.project_px(stimulus.test.vertices[stimulus.pair])
    px[:, 0] += slot * W // 2
    lo = np.floor(px.min(axis=0)).astype(int) - margin
    hi = np.ceil(px.max(axis=0)).astype(int) + margin
    return (int(lo[0]), int(lo[1]), int(hi[0] - lo[0]), int(hi[1] - lo[1]))


def _pair_luminance(renderer, stimulus, slot, reader="read_luminance"):
    """Mean luminance of faces A and B of the stimulus pair over the pixels that show them."""
    region = _pair_region(stimulus, slot)
    lum = getattr(renderer, reader)(region_px=region)
    ids = renderer.read_face_ids(region_px=region)
    means = []
    for face in stimulus.pair_faces:
        mask = (ids.slot == slot) & (ids.face == face)
        assert mask.sum() >= 1, "a face of the pair covers no pixel"
        means.append(float(lum[mask].mean()))
    return means


def _michelson(l1, l2):
    return abs(l1 - l2) / (l1 + l2)


def _measured_frequency(renderer, stimulus, slot, scale):
    ids = renderer.read_face_ids(region_px=_pair_region(stimulus, slot), scale=scale)
    xy = ids.sample_xy()
    ca, cb = (xy[(ids.slot == slot) & (ids.face == f)].mean(axis=0) for f in stimulus.pair_faces)
    cycle_px = 3.0 * np.linalg.norm(cb - ca)
    return float(stimulus.display.cycles_per_degree(cycle_px))


def _within(measured, commanded, rel=0.05, abs_=0.002):
    return abs(measured - commanded) <= max(rel * abs(commanded), abs_)


# --------------------------------------------------------------------------- exact pixels


@pytest.mark.parametrize("light", ["front", "top-left"])
def test_every_interior_pixel_shows_eq1_of_its_face(linear, mesh_path, light):
    mesh = load_mesh(mesh_path("buste.off"))
    camera = Camera.framing(mesh.bounds(), distance=0.45 * mesh.diagonal(), viewport_px=(W, H))
    linear.draw(mesh, camera, light)
    ids = linear.read_face_ids()
    lum = linear.read_luminance()
    codes = linear.read_codes()[:, :, 0]
    l_model = camera_light(light, camera)
    expected_face = np.maximum(geo.face_normals(mesh.vertices, mesh.faces) @ l_model, 0.0)
    covered = ids.face >= 0
    inside = _interior(ids.face)
    assert covered.mean() > 0.3 and inside.sum() > 0.1 * W * H  # the bust fills a good part of the frame
    expected = expected_face[ids.face[inside]]
    assert np.max(np.abs(codes[inside] / 255.0 - expected)) <= LSB  # the acceptance bar: within 1/255
    assert np.max(np.abs(codes[inside] / 255.0 - expected)) <= 0.5 * LSB + 1e-6  # in fact: rounding only
    assert np.max(np.abs(lum[inside] - expected)) < 1e-6  # the float pass: exact to float32
    # Without multisampling even edge pixels show exactly one face's value, and background is 0.
    assert np.max(np.abs(lum[covered] - expected_face[ids.face[covered]])) < 1e-6
    assert np.all(lum[~covered] == 0.0)


def test_ambient_and_background_levels(gl_context):
    plane = csf_stimulus(2.0, 0.0)
    with Renderer(gl_context, (W, H), transfer=GammaTransfer(1.0), dither=False, ambient=0.2, background=0.1) as r:
        r.draw_stimulus(plane)
        ids = r.read_face_ids()
        lum = r.read_luminance()
        assert np.allclose(lum[ids.face >= 0], 0.2 + 0.8 * 0.5, atol=1e-6)
        assert np.allclose(lum[ids.face < 0], 0.1, atol=1e-7)


def test_a_renderer_draws_into_its_own_context_whatever_context_is_current(gl_context, mesh_path):
    """GL calls go to the current context: a second context made (or released) after a renderer used to receive
    them, and the first renderer then read an all-black frame (found by a review)."""
    import moderngl

    cow = load_mesh(mesh_path("cow.obj"))

    def picture(r):
        r.draw(cow, Camera.framing(cow.bounds(), viewport_px=r.size_px), "front")
        return r.read_codes()

    with Renderer(gl_context, (64, 48), dither=False) as r1:
        first = picture(r1)
        assert np.mean(first > 0) > 0.1  # a picture of the cow (12 % of the frame), not an empty one
        other = Renderer.offscreen((64, 48), dither=False)  # a second context, made current by its creation
        np.testing.assert_array_equal(picture(r1), first)
        np.testing.assert_array_equal(picture(other), first)
        other.release()
        probe = moderngl.create_standalone_context(backend="egl")  # a probe, as experiments.screens.gl_limits makes
        probe.release()
        np.testing.assert_array_equal(picture(r1), first)


# --------------------------------------------------------------------------- the paper's stimuli, rendered


@pytest.mark.parametrize("frequency_cpd", PAPER_CSF_FREQUENCIES_CPD)
def test_csf_stimulus_renders_the_commanded_contrast_and_frequency(linear, frequency_cpd):
    scale = int(np.clip(np.ceil(64.0 / float(LAB_DISPLAY.cycle_px(frequency_cpd))), 2, 16))  # >= 64 samples a cycle
    for contrast in (0.005, 0.02, 0.1, 0.5):
        s = csf_stimulus(frequency_cpd, contrast)
        linear.draw_stimulus(s)
        l_ref = _pair_luminance(linear, s, slot=0)
        l_test = _pair_luminance(linear, s, slot=1)
        assert _michelson(*l_ref) < 1e-6  # the reference plane: contrast 0
        measured = _michelson(*l_test)
        assert _within(measured, contrast)
        assert abs(measured - contrast) < 1e-4 * contrast + 1e-6  # float pass: Eq. (2) to float32
        f_test = _measured_frequency(linear, s, slot=1, scale=scale)
        assert _within(f_test, frequency_cpd, abs_=0.0)
        assert abs(f_test / frequency_cpd - 1) < 0.01  # measured: within 0.4 %
        if frequency_cpd <= 2.83:  # faces of >= 60 pixels: measurable at the screen's own resolution
            assert _within(_measured_frequency(linear, s, slot=1, scale=1), frequency_cpd, abs_=0.0)


@pytest.mark.parametrize("frequency_cpd", [1.12, 2.0, 2.83])
def test_csf_contrast_on_the_dithered_8bit_output(lab, frequency_cpd):
    """What the display emits (8-bit codes through gamma 2.2, dithered) has the commanded contrast."""
    for contrast in (0.005, 0.02, 0.1, 0.5):
        s = csf_stimulus(frequency_cpd, contrast)
        lab.draw_stimulus(s)
        measured = _michelson(*_pair_luminance(lab, s, slot=1, reader="read_displayed_luminance"))
        assert _within(measured, contrast), (contrast, measured)


@pytest.mark.parametrize("mask_contrast", paper_mask_contrasts())
def test_masking_stimulus_renders_the_commanded_contrasts_and_frequency(linear, lab, mask_contrast):
    threshold = float(PerceptualModel().threshold(mask_contrast, 2.0))
    for ratio in (0.25, 1.0, 2.0):
        s = masking_stimulus(mask_contrast, ratio * threshold)
        linear.draw_stimulus(s)
        mask = _michelson(*_pair_luminance(linear, s, slot=0))
        raised = _michelson(*_pair_luminance(linear, s, slot=1))
        assert _within(mask, mask_contrast) and abs(mask - mask_contrast) < 1e-5
        assert _within(raised, s.contrast) and abs(raised - s.contrast) < 1e-5
        assert _within(raised - mask, ratio * threshold)
        for slot in (0, 1):
            assert abs(_measured_frequency(linear, s, slot=slot, scale=4) / 2.0 - 1) < 0.01
            assert _within(_measured_frequency(linear, s, slot=slot, scale=1), 2.0, abs_=0.0)
    # And on the lab output (gamma 2.2, dithered 8 bits): the mask contrast the display emits.
    lab.draw_stimulus(s)
    emitted = _michelson(*_pair_luminance(lab, s, slot=0, reader="read_displayed_luminance"))
    assert _within(emitted, mask_contrast)


# --------------------------------------------------------------------------- transfer and dithering


def _uniform_face(luminance: float) -> tuple[Mesh, Camera, np.ndarray]:
    """A large square facing the camera and a light at acos(luminance) from its normal."""
    v = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    camera = Camera(position=(0.0, 0.0, 2.0), fov_deg=60.0, viewport_px=(W, H))
    theta = np.arccos(luminance)
    light = np.array([np.sin(theta), 0.0, np.cos(theta)])
    return Mesh(v, f, "square"), camera, light


def test_dithering_sets_the_mean_luminance_finer_than_one_step(gl_context):
    target = 0.5 + 0.3 / 255.0
    mesh, camera, light = _uniform_face(target)
    means = {}
    for dither in (True, False):
        with Renderer(gl_context, (W, H), transfer=GammaTransfer(1.0), dither=dither) as r:
            r.draw(mesh, camera, light)
            inside = _interior(r.read_face_ids().face)
            codes = r.read_codes()[:, :, 0]
            means[dither] = codes[inside].mean() / 255.0
            if dither:
                assert set(np.unique(codes[inside])) == {127, 128}
    assert abs(means[True] - target) <= 0.1 / 255.0  # the acceptance bar
    assert abs(means[True] - target) <= 0.01 / 255.0  # measured: 1/128 of a step over whole tiles
    assert abs(means[False] - target) > 0.1 / 255.0  # without dithering: 128/255, 0.2 steps off


def test_dithering_is_in_the_luminance_domain_with_gamma(gl_context):
    """With gamma 2.2 the mean *emitted* luminance, not the mean code, is the commanded one."""
    target = 0.5 + 0.3 / 255.0
    mesh, camera, light = _uniform_face(target)
    with Renderer(gl_context, (W, H), transfer=GammaTransfer(2.2)) as r:
        r.draw(mesh, camera, light)
        inside = _interior(r.read_face_ids().face)
        emitted = r.read_displayed_luminance()[inside].mean()
    step = (187 / 255) ** 2.2 - (186 / 255) ** 2.2  # codes around 0.5 ** (1 / 2.2) * 255 = 186.1
    assert abs(emitted - target) <= step / 64


def test_ten_bit_output(gl_context):
    target = 0.5 + 0.3 / 1023.0
    mesh, camera, light = _uniform_face(target)
    with Renderer(gl_context, (W, H), transfer=GammaTransfer(1.0), output_bits=10) as r:
        r.draw(mesh, camera, light)
        inside = _interior(r.read_face_ids().face)
        codes = r.read_codes()[:, :, 0]
        assert codes.max() <= 1023 and set(np.unique(codes[inside])) == {511, 512}
        assert abs(codes[inside].mean() / 1023.0 - target) <= 0.01 / 1023.0


def test_gamma_22_encodes_l_to_the_one_over_gamma(gl_context, linear):
    mesh = csf_stimulus(2.0, 0.4)
    with Renderer(gl_context, (W, H), transfer=GammaTransfer(2.2), output_bits=None) as r:
        r.draw_stimulus(mesh)
        lum = r.read_luminance()
        encoded = r.read_encoded()[:, :, 0]
        assert np.max(np.abs(encoded - lum ** (1 / 2.2))) < 2e-6  # unquantised: exactly L^(1/gamma)
    with Renderer(gl_context, (W, H), transfer=GammaTransfer(2.2), dither=False) as r:
        r.draw_stimulus(mesh)
        codes = r.read_codes()[:, :, 0].astype(int)
        assert np.max(np.abs(codes / 255.0 - lum ** (1 / 2.2))) <= 0.5 * LSB + 1e-6
        assert np.array_equal(codes, encode_codes(lum, GammaTransfer(2.2), bits=8))
    # Values seen: the plane (0.5), the displaced pair's darker face, the background.
    assert {0, 186} <= set(np.unique(codes).tolist())


def _dither_thresholds_for(shape):
    """The shader's threshold for array element [i, j] (row 0 at the top): Bayer[(H-1-i) % 8, j % 8]."""
    h, w = shape
    t = bayer_thresholds(8)
    rows = (h - 1 - np.arange(h)) % 8
    cols = np.arange(w) % 8
    return t[rows[:, None], cols[None, :]]


def test_shader_quantisation_matches_the_numpy_reference(gl_context):
    s = csf_stimulus(1.12, 0.3)
    with Renderer(gl_context, (W, H), transfer=GammaTransfer(2.2)) as r:
        r.draw_stimulus(s)
        lum = r.read_luminance()
        codes = r.read_codes()[:, :, 0].astype(int)
    expected = encode_codes(lum, GammaTransfer(2.2), bits=8, threshold=_dither_thresholds_for(lum.shape))
    assert np.mean(codes != expected) < 1e-4 and np.max(np.abs(codes - expected)) <= 1


def test_calibration_lookup_table_from_a_file_is_applied(gl_context, tmp_path):
    # A synthetic display: gamma 2.4 with a black level, measured every 16 codes.
    codes = list(range(0, 256, 16)) + [255]
    luminance = [0.4 + 180.0 * (c / 255) ** 2.4 for c in codes]
    path = tmp_path / "display.json"
    path.write_text(
        '{"schema_version": 1, "format": "jndlab-display-calibration", "display": "synthetic", "bits": 8, '
        f'"codes": {codes}, "luminance_cd_m2": {luminance}}}'
    )
    cal = Calibration.from_json(path.read_text(), source=str(path))
    s = csf_stimulus(1.12, 0.3)
    with Renderer(gl_context, (W, H), transfer=cal, dither=False) as r:
        r.draw_stimulus(s)
        lum = r.read_luminance()
        out = r.read_codes()[:, :, 0].astype(int)
    assert np.array_equal(out, encode_codes(lum, cal, bits=8))
    # It is the calibration, not a gamma: the plane (L = 0.5) gets the code whose measured luminance is 0.5.
    plane = out[lum == np.float32(0.5)]
    table = cal.luminance_table()
    assert np.all(np.abs(table[plane] - 0.5) <= np.diff(table).max() / 2)
    assert not np.array_equal(out, encode_codes(lum, GammaTransfer(2.2), bits=8))
    # Dithered: the emitted mean luminance of a uniform face is the commanded one.
    mesh, camera, light = _uniform_face(0.2 + 0.37 / 255)
    with Renderer(gl_context, (W, H), transfer=cal) as r:
        r.draw(mesh, camera, light)
        inside = _interior(r.read_face_ids().face)
        emitted = decode_codes(r.read_codes()[:, :, 0], cal)[inside].mean()
    assert abs(emitted - (0.2 + 0.37 / 255)) <= np.diff(table).max() / 64
    with pytest.raises(ValueError, match="measured at 8 bits per channel, the output has 10"):
        Renderer(gl_context, (W, H), transfer=cal, output_bits=10)


# --------------------------------------------------------------------------- multisampling, images, colour


def test_multisampling_blends_edges_and_keeps_interiors(gl_context, linear, mesh_path):
    mesh = load_mesh(mesh_path("cow.obj"))
    camera = Camera.framing(mesh.bounds(), viewport_px=(W, H))
    linear.draw(mesh, camera, "front")
    single = linear.read_luminance()
    ids = linear.read_face_ids()
    with Renderer(gl_context, (W, H), transfer=GammaTransfer(1.0), dither=False, samples=4) as r:
        r.draw(mesh, camera, "front")
        multi = r.read_luminance()
        assert np.allclose(r.read_codes()[:, :, 0] / 255.0, multi, atol=0.5 * LSB + 1e-6)
    inside = _interior(ids.face)
    assert np.max(np.abs(multi[inside] - single[inside])) < 1e-6
    edge = (ids.face >= 0) & ~inside
    assert np.mean(np.abs(multi[edge] - single[edge]) > 1e-3) > 0.2  # edges are blended


def test_show_uniform_and_show_image(gl_context):
    with Renderer(gl_context, (64, 32), transfer=GammaTransfer(1.0), dither=False, background=0.25) as r:
        r.show_uniform(0.5)
        assert np.all(r.read_codes() == 128)
        img = np.zeros((10, 20))
        img[:, 10:] = 1.0
        r.show_image(img)
        codes = r.read_codes()[:, :, 0]
        assert codes[0, 0] == 64 and codes[11, 22] == 0 and codes[11, 32] == 255  # centred: rows 11-20, cols 22-41
        with pytest.raises(ValueError, match="larger than the frame"):
            r.show_image(np.zeros((40, 10)))
        with pytest.raises(ValueError, match="luminance=1.5"):
            r.show_uniform(1.5)


def test_colour_by_per_vertex_values(linear):
    s = csf_stimulus(2.0, 0.0, viewport_px=(W, H))
    values = s.reference.vertices[:, 0]  # left to right
    cmap = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # blue -> red
    linear.draw(s.reference, s.camera, s.light, values=values, colormap=cmap)
    rgb = linear.read_linear()
    ids = linear.read_face_ids()
    row = H // 2
    cols = np.flatnonzero(ids.face[row] >= 0)
    left, right = rgb[row, cols[2]], rgb[row, cols[-3]]
    assert left[2] > 0.45 and left[0] < 0.05 and right[0] > 0.45 and right[2] < 0.05  # times L = 0.5
    assert np.all(rgb[row, cols, 1] == 0.0)
    with pytest.raises(ValueError, match="colormap: required"):
        linear.draw(s.reference, s.camera, s.light, values=values)
    bad = values.copy()
    bad[s.reference.faces[0, 0]] = np.nan
    with pytest.raises(ValueError, match="NaN or infinite"):
        linear.draw(s.reference, s.camera, s.light, values=bad, colormap=cmap)


# --------------------------------------------------------------------------- face ids, reuse, errors


def test_face_ids_in_a_region_and_at_a_scale_agree_with_the_frame(linear):
    s = csf_stimulus(4.0, 0.2)
    linear.draw_stimulus(s)
    full = linear.read_face_ids()
    region = (1300, 400, 200, 150)
    part = linear.read_face_ids(region_px=region)
    x0, y0, rw, rh = region
    assert np.array_equal(part.face, full.face[H - y0 - rh:H - y0, x0:x0 + rw])
    fine = linear.read_face_ids(region_px=region, scale=4)
    assert fine.face.shape == (rh * 4, rw * 4)
    # The sample at a pixel's centre at scale 4 is near the pixel's own sample: mostly the same face.
    centre = fine.face[2::4, 2::4]
    assert np.mean(centre == part.face) > 0.85
    assert np.allclose(fine.sample_xy()[0, 0], [x0 + 0.125, y0 + rh - 0.125])
    assert set(np.unique(part.slot)) <= {-1, 1}


def test_gl_objects_are_reused_across_trials(linear):
    programs = (linear._prog_shade, linear._prog_id, dict(linear._prog_encode))
    s1, s2 = csf_stimulus(2.0, 0.1), csf_stimulus(2.0, 0.2)
    linear.draw_stimulus(s1)
    gpu = linear._gpu(s1.reference)
    linear.draw_stimulus(s2)
    linear.draw_stimulus(s1)
    assert linear._gpu(s1.reference) is gpu  # cached by identity
    n = len(linear._cache)
    del s2
    import gc

    gc.collect()
    linear.draw_stimulus(s1)
    assert len(linear._cache) == n - 2  # the meshes of a discarded stimulus are freed
    assert (linear._prog_shade, linear._prog_id, dict(linear._prog_encode)) == programs


def test_offscreen_renderer_owns_its_context():
    with Renderer.offscreen((32, 16)) as r:
        r.show_uniform(1.0)
        assert np.all(r.read_codes() == 255)
        ctx = r.ctx
    assert r._owned_ctx is None and ctx is not None


def test_bad_arguments_name_the_parameter(gl_context, linear):
    s = csf_stimulus(2.0, 0.1)
    with pytest.raises(ValueError, match=r"camera.viewport_px=\(960, 1080\): must be \(1920, 1080\) for draw"):
        linear.draw(s.test, s.camera, s.light)
    with pytest.raises(ValueError, match="light='sideways'"):
        linear.draw_pair(s.reference, s.test, s.camera, "sideways")
    with pytest.raises(ValueError, match="samples=3"):
        Renderer(gl_context, (W, H), samples=3)
    with pytest.raises(ValueError, match="samples=64: this GL offers at most"):
        Renderer(gl_context, (W, H), samples=64)
    with pytest.raises(ValueError, match="output_bits=12"):
        Renderer(gl_context, (W, H), output_bits=12)
    with pytest.raises(ValueError, match="size_px: required"):
        Renderer(gl_context)
    with pytest.raises(ValueError, match="size_px=\\(0, 10\\)"):
        Renderer(gl_context, (0, 10))
    with pytest.raises(ValueError, match="ambient=1.0"):
        Renderer(gl_context, (8, 8), ambient=1.0)
    with pytest.raises(ValueError, match="target="):
        Renderer("screen", (8, 8))
    with Renderer(gl_context, (33, 10)) as odd:
        with pytest.raises(ValueError, match="width must be even"):
            odd.draw_pair(s.reference, s.test, s.camera, s.light)
        with pytest.raises(ValueError, match="nothing has been drawn yet"):
            odd.read_face_ids()
    linear.draw_stimulus(s)
    with pytest.raises(ValueError, match="must lie inside"):
        linear.read_face_ids(region_px=(1900, 0, 100, 10))
    with pytest.raises(ValueError, match="too many"):
        linear.read_face_ids(scale=16)
    with pytest.raises(ValueError, match="scale=0"):
        linear.read_face_ids(scale=0)
    with Renderer(gl_context, (8, 8), output_bits=None) as float_out:
        with pytest.raises(ValueError, match="unquantised"):
            float_out.read_codes()
