"""Modulated noise (jnd.noise, paper Eq. 13) and MRMS matching (§5.1)."""

from __future__ import annotations

import numpy as np
import pytest

from jnd.mesh import Mesh, load_mesh
from jnd.mrms import MrmsReference
from jnd.noise import NoiseOptions, add_noise, match_mrms, noise_signs_and_directions
from jnd.profiler import Profiler
from jnd.roughness import local_roughness


@pytest.fixture(scope="module")
def cow(meshes_dir):
    return load_mesh(meshes_dir / "cow.obj")


@pytest.fixture(scope="module")
def cow_profiler(cow):
    return Profiler(cow)


@pytest.mark.parametrize("direction", ["normal", "random"])
def test_magnitudes_equal_M_for_each_method(cow, cow_profiler, direction):
    lr = local_roughness(cow)
    for method, level, expected in (
        ("uniform", 0.003, lambda r: np.full(cow.n_vertices, 0.003)),
        ("roughness", 0.002, lambda r: 0.002 * lr),
        ("jnd", 1.5, lambda r: 1.5 * r.modulation),
    ):
        r = add_noise(cow, options=NoiseOptions(method=method, level=level, direction=direction, seed=5),
                      profiler=cow_profiler)
        np.testing.assert_allclose(r.magnitude, expected(r), rtol=1e-15)
        # ||rnd * M * dir|| = M up to one rounding of the unit direction.
        np.testing.assert_allclose(np.linalg.norm(r.displacements, axis=1), r.magnitude, rtol=1e-14)
        # v' - v recovers it up to the rounding of v + d (a few ulps of the coordinates).
        ulp = 4 * np.finfo(float).eps * np.abs(cow.vertices).max()
        np.testing.assert_allclose(np.linalg.norm(r.mesh.vertices - cow.vertices, axis=1), r.magnitude, rtol=0,
                                   atol=ulp)
        assert set(np.unique(r.signs)) == {-1.0, 1.0}
        np.testing.assert_allclose(np.linalg.norm(r.directions, axis=1), 1.0, rtol=1e-14)


def test_signs_and_directions_depend_on_the_seed_only(cow, cow_profiler):
    a = add_noise(cow, options=NoiseOptions(method="uniform", level=1e-3, direction="random", seed=9),
                  profiler=cow_profiler)
    b = add_noise(cow, options=NoiseOptions(method="jnd", level=1.0, direction="random", seed=9),
                  profiler=cow_profiler)
    c = add_noise(cow, options=NoiseOptions(method="uniform", level=1e-3, direction="random", seed=10),
                  profiler=cow_profiler)
    np.testing.assert_array_equal(a.signs, b.signs)
    np.testing.assert_array_equal(a.directions, b.directions)
    assert np.mean(a.signs != c.signs) > 0.3
    # Normal noise goes along the topology's area-weighted vertex normals.
    n = add_noise(cow, options=NoiseOptions(method="uniform", level=1e-3, seed=9), profiler=cow_profiler)
    np.testing.assert_allclose(n.directions, cow_profiler.topology.to_file_order(cow_profiler.topology.vertex_normals))


def test_jnd_is_taken_in_the_signed_direction(cow, cow_profiler):
    r = add_noise(cow, options=NoiseOptions(method="jnd", level=1.0, seed=2), profiler=cow_profiler)
    used = cow_profiler.thresholds(direction=r.signs[:, None] * r.directions, light="independent").jnd
    opposite = cow_profiler.thresholds(direction=-r.signs[:, None] * r.directions, light="independent").jnd
    ok = np.isfinite(used)
    # Equal to the JND along rnd * dir except where the search flagged a jump (stepped below it).
    assert np.mean(np.isclose(r.modulation[ok], used[ok], rtol=1e-8)) > 0.99
    assert np.all(r.modulation[ok] <= used[ok] * (1 + 1e-12))
    # ... and the sign matters: along -rnd * dir many JNDs differ by more than 10 %.
    assert np.mean(np.abs(opposite[ok] / used[ok] - 1) > 0.1) > 0.1


@pytest.mark.parametrize("direction", ["normal", "random"])
def test_level_one_jnd_noise_stays_within_the_threshold_band(cow, cow_profiler, direction):
    """Acceptance: at beta_jnd = 1 each vertex's own displacement has light-independent visibility <= 0.955."""
    r = add_noise(cow, options=NoiseOptions(method="jnd", level=1.0, direction=direction, seed=1),
                  profiler=cow_profiler)
    vis = cow_profiler.visibility(r.displacements, light="independent")
    assert np.nanmax(vis) <= 0.95 + 0.005
    assert np.nanmedian(vis) > 0.94  # and it is at the threshold, not far below it
    # At level 2 the same noise is clearly visible.
    r2 = add_noise(cow, options=NoiseOptions(method="jnd", level=2.0, direction=direction, seed=1),
                   profiler=cow_profiler)
    assert np.nanmedian(cow_profiler.visibility(r2.displacements, light="independent")) > 0.99


def test_match_mrms_gives_the_jnd_noise_the_largest_mrms(cow, cow_profiler):
    jo = NoiseOptions(method="jnd", level=1.0, seed=4)
    ref = MrmsReference(cow, n_samples=30_000)
    jn = add_noise(cow, options=jo, profiler=cow_profiler)
    results = {m: match_mrms(cow, m, jnd_options=jo, profiler=cow_profiler, jnd_noise=jn, reference=ref)
               for m in ("uniform", "roughness")}
    for m, r in results.items():
        assert r.mrms.mrms == pytest.approx(0.95 * r.jnd_mrms.mrms, rel=0.002)
        assert r.mrms.mrms < r.jnd_mrms.mrms
        assert r.iterations <= 6
        # The fitted beta is the noise's level, and its MRMS is re-measurable from the mesh alone.
        assert ref.mrms(r.noise.mesh).mrms == r.mrms.mrms
    assert results["uniform"].noise.options.method == "uniform"


def test_matched_noise_is_add_noise_at_the_fitted_beta(cow, cow_profiler):
    # The matching scales one set of noise fields instead of calling add_noise for every try; the
    # mesh it returns must still be add_noise's at the fitted beta, bit for bit, and the MRMS it
    # reports (one side reused from its last try) must be the one re-measured from that mesh.
    jo = NoiseOptions(method="jnd", level=1.0, seed=2, direction="random")
    ref = MrmsReference(cow, n_samples=20_000)
    r = match_mrms(cow, "roughness", jnd_options=jo, profiler=cow_profiler, reference=ref)
    again = add_noise(cow, options=NoiseOptions(method="roughness", level=r.noise.options.level, direction="random",
                                                seed=2), profiler=cow_profiler)
    np.testing.assert_array_equal(r.noise.mesh.vertices, again.mesh.vertices)
    np.testing.assert_array_equal(r.noise.magnitude, again.magnitude)
    fresh = MrmsReference(cow, n_samples=20_000).mrms(again.mesh)
    assert (fresh.mrms, fresh.a_to_b.rms, fresh.b_to_a.rms) == (r.mrms.mrms, r.mrms.a_to_b.rms, r.mrms.b_to_a.rms)
    assert r.converged and r.mrms.mrms == pytest.approx(0.95 * r.jnd_mrms.mrms, rel=0.002)


def test_match_mrms_when_the_side_from_the_original_is_the_larger(cow, cow_profiler):
    # A tiny noise: the two one-sided RMS are nearly equal and either may be the MRMS.  The fine stage
    # steps on the side towards the original (times the ratio of the sides once known), so it must
    # still reach the target where the other side is the larger.  With this seed it is, for both
    # methods (found by trying seeds 0-7; the roughness case once stepped back and forth across a jump
    # of the one side, where a face gains a sample, until the full MRMS was used).
    jo = NoiseOptions(method="jnd", level=0.05, seed=3, direction="random")
    ref = MrmsReference(cow, n_samples=20_000)
    for method in ("uniform", "roughness"):
        r = match_mrms(cow, method, jnd_options=jo, profiler=cow_profiler, reference=ref, ratio=0.9)
        assert r.mrms.a_to_b.rms > r.mrms.b_to_a.rms  # the case this test is for
        assert r.converged, (method, r.mrms.mrms, r.target)
        assert r.mrms.mrms == pytest.approx(r.target, rel=0.002)
        assert r.mrms.mrms == r.mrms.a_to_b.rms / r.mrms.diagonal


def test_merged_copies_move_together():
    # Two copies of a vertex (a seam) must get the same displacement, or the surface would tear.
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.2], [1, 0, 0]])
    f = np.array([[0, 1, 2], [4, 3, 2]])
    mesh = Mesh(v, f)
    r = add_noise(mesh, options=NoiseOptions(method="uniform", level=0.01, direction="random", seed=0))
    np.testing.assert_array_equal(r.displacements[1], r.displacements[4])


def test_options_are_validated():
    with pytest.raises(ValueError, match=r"method='gauss': expected one of uniform, roughness, jnd"):
        NoiseOptions(method="gauss")
    with pytest.raises(ValueError, match=r"direction='tangent': expected one of normal, random"):
        NoiseOptions(direction="tangent")
    with pytest.raises(ValueError, match=r"level=-1: must be a finite number >= 0"):
        NoiseOptions(level=-1)
    with pytest.raises(ValueError, match=r"seed=-3"):
        NoiseOptions(seed=-3)
    with pytest.raises(ValueError, match=r"direction='x'"):
        noise_signs_and_directions(None, direction="x", seed=0)


def test_match_mrms_refuses_bad_arguments(cow, cow_profiler):
    jo = NoiseOptions(method="jnd", level=1.0)
    with pytest.raises(ValueError, match=r"method='jnd': MRMS matching applies to uniform or roughness"):
        match_mrms(cow, "jnd", jnd_options=jo, profiler=cow_profiler)
    with pytest.raises(ValueError, match=r"ratio=1.5: must be in \(0, 1\]"):
        match_mrms(cow, "uniform", jnd_options=jo, ratio=1.5, profiler=cow_profiler)
    with pytest.raises(ValueError, match=r"jnd_options.method='uniform'"):
        match_mrms(cow, "uniform", jnd_options=NoiseOptions(method="uniform"), profiler=cow_profiler)
    with pytest.raises(ValueError, match=r"max_iterations=0: must be a whole number >= 1"):
        match_mrms(cow, "uniform", jnd_options=jo, max_iterations=0, profiler=cow_profiler)
