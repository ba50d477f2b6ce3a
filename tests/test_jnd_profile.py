"""The per-vertex JND: the compiled kernel against a literal reference, the search's stopping test on
real meshes, and the properties the paper's Figs. 1 and 10 describe."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from jnd import kernel
from jnd.directions import random_directions
from jnd.display import Camera, Display
from jnd.lighting import IndependentLights
from jnd.mesh import Mesh, load_mesh
from jnd.profiler import Profiler, profile, profile_details
from jnd.search import SearchOptions

from jnd_reference import Reference

TH, PREC = 0.95, 0.005  # Algorithm 1's defaults (paper §4.3)
#: flags that still leave the JND in the band (the visibility was seen to fall somewhere, but the
#: first crossing was found)
IN_BAND = kernel.FLAG_NON_MONOTONE


def in_band(flags):
    return (flags >= 0) & ((flags & ~IN_BAND) == 0)


def grid_mesh(n: int, size: float, heights=None) -> Mesh:
    """A regular (n+1) x (n+1) grid in the xy plane, ``size`` wide, optional z heights per vertex."""
    xs = np.linspace(-size / 2, size / 2, n + 1)
    x, y = np.meshgrid(xs, xs, indexing="xy")
    z = np.zeros_like(x) if heights is None else heights.reshape(x.shape)
    verts = np.c_[x.ravel(), y.ravel(), z.ravel()]
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.c_[a, b, d], np.c_[a, d, c]])
    return Mesh(verts, faces, source=f"grid{n}")


def bumpy_grid(rng, n=24, size=1.0, amplitude=0.01) -> Mesh:
    return grid_mesh(n, size, amplitude * rng.standard_normal((n + 1) ** 2))


# ----------------------------------------------------------------------------- kernel vs the literal reference


@pytest.fixture(scope="module")
def cow(meshes_dir):
    return load_mesh(meshes_dir / "cow.obj")


def test_kernel_visibility_equals_reference(cow, rng):
    prof = Profiler(cow)
    ref = Reference(prof.topology.positions, prof.topology.faces, prof.camera, prof.display, prof.model)
    light = np.array([0.3, 0.5, 0.81])
    light /= np.linalg.norm(light)
    verts = rng.choice(cow.n_vertices, 25, replace=False)
    diag = prof.topology.diagonal()
    n = cow.n_vertices
    for d_rel in (1e-5, 1e-4, 1e-3, 1e-2):
        disp = np.zeros((n, 3))
        dirs = rng.standard_normal((verts.size, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        disp[verts] = dirs * d_rel * diag
        vis = prof.visibility(disp, light=light)
        expected = [ref.visibility(v, dirs[i], d_rel * diag, light) for i, v in enumerate(verts)]
        np.testing.assert_allclose(vis[verts], expected, rtol=1e-9, atol=1e-12)


def test_independent_thresholds_match_per_light_algorithm1(cow):
    """The kernel searches once over the max over lights; the paper's definition is the minimum over
    lights of each light's Algorithm 1 threshold.  Both must land on the same visibility band."""
    prof = Profiler(cow)
    ref = Reference(prof.topology.positions, prof.topology.faces, prof.camera, prof.display, prof.model)
    n_lights = 8
    verts = np.arange(0, cow.n_vertices, 290)[:10]
    res = prof.thresholds(light="independent", n_lights=n_lights, vertices=verts)
    pattern = IndependentLights.spiral(n_lights)
    normals, t1, t2, alpha = prof._query_arrays(verts)
    upper = prof.topology.diagonal() / 10
    for i, v in enumerate(verts):
        ang = alpha[i] * pattern.polar_fraction
        lights = (np.cos(ang)[:, None] * normals[i]
                  + np.sin(ang)[:, None] * (np.cos(pattern.azimuth_rad)[:, None] * t1[i]
                                            + np.sin(pattern.azimuth_rad)[:, None] * t2[i]))
        per_light = [ref.threshold(v, normals[i], l, upper=upper) for l in lights]
        d_ref = min(d for d, _ in per_light)
        # the kernel's threshold is in the band of the most sensitive light ...
        vis_at_kernel = max(ref.visibility(v, normals[i], res.jnd[i], l) for l in lights)
        assert abs(vis_at_kernel - TH) <= PREC + 1e-9
        # ... and agrees with the per-light minimum up to the band's width (|dx/x| < 1% -> ~1-3% in d)
        assert res.jnd[i] == pytest.approx(d_ref, rel=0.05)


def test_bisection_is_algorithm1_and_the_first_crossing_is_never_later(cow):
    prof = Profiler(cow)
    a = prof.thresholds(light="front", options=SearchOptions(search="bisection"))
    b = prof.thresholds(light="front")  # first crossing (default)
    ok = (a.flags == 0) & in_band(b.flags)
    assert ok.mean() > 0.5
    assert np.all(np.abs(a.visibility[a.flags == 0] - TH) <= PREC)  # Algorithm 1's two-sided stopping test
    assert np.all((b.visibility[in_band(b.flags)] >= TH - PREC) & (b.visibility[in_band(b.flags)] < TH))  # one-sided
    # Both land in the band; where the visibility is monotone they find the same crossing (up to the
    # band's width), and the first crossing is never beyond the one bisection finds by more than that.
    close = np.isclose(a.jnd[ok], b.jnd[ok], rtol=0.05)
    assert close.mean() > 0.98
    assert np.all(b.jnd[ok] <= a.jnd[ok] * 1.05)


# ----------------------------------------------------------------------------- the stopping test on real meshes


def _check_band_or_flagged(prof: Profiler, res, light, n_lights=64):
    jnd = res.jnd
    flags = res.flags
    ok = in_band(flags)
    # in band: the visibility at the returned threshold is within the precision below 0.95
    assert np.all((res.visibility[ok] >= TH - PREC) & (res.visibility[ok] < TH))
    n = jnd.size
    dirs = prof.topology.to_file_order(prof._normals, fill=0.0)
    vis = prof.visibility(np.where(ok[:, None], dirs * jnd[:, None], 0.0), light=light, n_lights=n_lights)
    np.testing.assert_allclose(vis[ok], res.visibility[ok], rtol=1e-9)  # recomputed by the plain evaluation
    at_bound = (flags & kernel.FLAG_AT_BOUND) != 0
    upper = prof.topology.diagonal() / 10
    np.testing.assert_allclose(jnd[at_bound], upper)
    assert np.all(res.visibility[at_bound] < TH - PREC)
    # jumps: the returned displacement is still invisible (below the band): the sweep closed in on a
    # point it could not prove past (a jump of the visibility, or a face swinging round)
    jump = (flags & kernel.FLAG_JUMP) != 0
    if jump.any():
        below = prof.visibility(np.where(jump[:, None], dirs * jnd[:, None], 0.0), light=light, n_lights=n_lights)
        assert np.all(below[jump] < TH - PREC)
        np.testing.assert_allclose(res.visibility[jump], below[jump], rtol=1e-9)
    # out of evaluations: the search stopped at its last proved displacement, still invisible
    out_of_evals = (flags & kernel.FLAG_MAX_EVALS) != 0
    if out_of_evals.any():
        last = prof.visibility(np.where(out_of_evals[:, None], dirs * jnd[:, None], 0.0), light=light,
                               n_lights=n_lights)
        assert np.all(last[out_of_evals] < TH)
        assert out_of_evals.sum() <= 0.001 * n  # rare: 1 of 48,485 on the oriented horse under the front light
    assert ok.sum() + at_bound.sum() + jump.sum() + out_of_evals.sum() == n
    return ok.sum(), at_bound.sum(), jump.sum()


@pytest.mark.parametrize("name", ["buste.off", "horse.ply"])
@pytest.mark.parametrize("light", ["front", "independent"])
def test_every_vertex_meets_the_stopping_test_or_is_flagged(mesh_path, name, light):
    prof = Profiler(mesh_path(name))
    res = prof.thresholds(light=light)
    ok, at_bound, jump = _check_band_or_flagged(prof, res, light)
    # Jumps (both faces of a pair going dark at once) are rare: < 0.5 % of vertices.
    assert jump < 0.005 * res.jnd.size
    if light == "independent":
        assert at_bound == 0  # every vertex is lit by its own lights
    print(f"{name} {light}: {ok} in band, {at_bound} at bound, {jump} jumps")


# ----------------------------------------------------------------------------- properties


@settings(max_examples=4, deadline=None, derandomize=True)  # deterministic, as every test here
@given(st.floats(0, 2 * np.pi), st.floats(-1, 1), st.floats(0, 2 * np.pi), st.sampled_from(["fixed", "independent"]))
@example(5.75, 0.0, 3.5, "independent")  # a fresh draw that found vertex 272's wide band (see below)
def test_rotating_mesh_camera_and_light_together_leaves_jnd_unchanged(angle, cz, az, mode):
    axis = np.array([np.sqrt(1 - cz**2) * np.cos(az), np.sqrt(1 - cz**2) * np.sin(az), cz])
    rot = Rotation.from_rotvec(axis * angle).as_matrix()
    mesh = bumpy_grid(np.random.default_rng(5), n=16)
    cam = Camera.framing(mesh.bounds(), viewport_px=(1920, 1080))
    light = np.array([0.2, 0.3, 0.93]) / np.linalg.norm([0.2, 0.3, 0.93]) if mode == "fixed" else "independent"
    rmesh = Mesh(mesh.vertices @ rot.T, mesh.faces)
    rcam = Camera(position=tuple(rot @ np.array(cam.position)), target=tuple(rot @ np.array(cam.target)),
                  up=tuple(rot @ np.array(cam.up)), fov_deg=cam.fov_deg, viewport_px=cam.viewport_px)
    rlight = light if mode == "independent" else rot @ light
    base, rotated = Profiler(mesh, camera=cam), Profiler(rmesh, camera=rcam)
    # The visibility of a displacement is the same function of the rotated displacement (up to
    # rounding, which arccos amplifies near 1 in the independent lights' polar angle) ...
    disp = np.random.default_rng(6).standard_normal((mesh.n_vertices, 3)) * 0.005
    np.testing.assert_allclose(rotated.visibility(disp @ rot.T, light=rlight), base.visibility(disp, light=light),
                               rtol=1e-6, atol=1e-12)
    # ... so the thresholds agree up to the stopping band (the search stops at the first proved
    # displacement with 0.945 <= p < 0.95, and rounding can move a decision at the band's edge).
    # Where the visibility is not monotone near the band (it enters the band, falls back and crosses
    # 0.95 later) either entry is a valid first crossing: such vertices are compared by that property.
    ra, rb = base.thresholds(light=light), rotated.thresholds(light=rlight)
    a, b = ra.jnd, rb.jnd
    mono = ((ra.flags | rb.flags) & kernel.FLAG_NON_MONOTONE) == 0
    assert mono.mean() > 0.95
    assert np.median(np.abs(b / a - 1)) < 1e-4
    # Within 2 %, or, where the band is wider than that in displacement (the visibility flattens in it:
    # vertex 272 of this grid peaks at 0.948 and falls back, so 0.01480 and 0.01511 are both in band),
    # each threshold is an in-band point of the other mesh's visibility, which is the same function.
    far = np.flatnonzero(mono & (np.abs(b / a - 1) > 0.02))
    if far.size:
        p_b_on_base = base.visibility_curves(b[far][:, None], light=light, vertices=far)[:, 0]
        p_a_on_rot = rotated.visibility_curves(a[far][:, None], light=rlight, vertices=far)[:, 0]
        assert np.all((p_b_on_base >= TH - PREC) & (p_b_on_base < TH)), (far, p_b_on_base)
        assert np.all((p_a_on_rot >= TH - PREC) & (p_a_on_rot < TH)), (far, p_a_on_rot)
    for v in np.flatnonzero(~mono):  # each is below the other's crossing of 0.95 (first-crossing property)
        grid = np.geomspace(min(a[v], b[v]) * 1e-3, max(a[v], b[v]), 200)
        assert base.visibility_curves(grid[None, grid < b[v]], light=light, vertices=[v]).max() < TH
        assert rotated.visibility_curves(grid[None, grid < a[v]], light=rlight, vertices=[v]).max() < TH


@pytest.mark.parametrize("scale", [0.01, 7.5])
def test_scaling_mesh_and_camera_distance_scales_jnd(scale, rng):
    mesh = bumpy_grid(rng, n=20)
    base = profile(mesh, light="independent", n_lights=16)
    scaled = profile(Mesh(mesh.vertices * scale, mesh.faces), light="independent", n_lights=16)
    # the default camera distance is the bounding-box diagonal, which scales with the mesh; the
    # thresholds scale up to the stopping band (see the rotation test)
    np.testing.assert_allclose(scaled, base * scale, rtol=0.02)
    assert np.median(np.abs(scaled / (base * scale) - 1)) < 1e-6


def test_grazing_light_gives_smaller_jnd_than_light_along_view(rng):
    # Paper Fig. 1(c): moving the light from the front to grazing makes noise more visible.
    mesh = bumpy_grid(rng, n=30, amplitude=0.003)
    prof = Profiler(mesh)
    front = prof.thresholds(light="front")  # along the view direction (+z here)
    grazing_dir = np.array([np.sin(np.radians(75)), 0.0, np.cos(np.radians(75))])
    grazing = prof.thresholds(light=grazing_dir)
    lit = (front.flags == 0) & (grazing.flags == 0)
    assert lit.mean() > 0.8
    assert np.median(grazing.jnd[lit]) < 0.5 * np.median(front.jnd[lit])


def test_dense_mesh_jnd_grows_with_viewing_distance(rng):
    # Paper Fig. 1(b).  Pairs of a 200x200 grid seen at one diagonal project to ~ 3.6 px at 1920x1080,
    # i.e. above 4 cpd at 50 cm already, on the falling side of the CSF.
    mesh = bumpy_grid(rng, n=200, amplitude=0.0005)
    medians = []
    for distance_cm in (50, 100, 200):
        prof = Profiler(mesh, display=Display(viewing_distance_cm=distance_cm))
        assert prof.pair_frequency_cpd.min() > 4.0
        medians.append(np.median(prof.thresholds(light="independent", n_lights=16).jnd))
    assert medians[0] < medians[1] < medians[2]


def test_rough_region_tolerates_more_than_flat_region(rng):
    # Paper Fig. 10: a vertex whose surrounding pairs all carry contrast above the CSF threshold
    # (masking) tolerates more displacement than a vertex on a flat region (all pairs below it).
    n = 40
    heights = np.zeros((n + 1, n + 1))
    heights[:, : n // 2] = 0.02 * rng.standard_normal((n + 1, n // 2))  # rough left half
    mesh = grid_mesh(n, 1.0, heights)
    prof = Profiler(mesh)
    light = np.array([0.0, 0.3, 1.0]) / np.linalg.norm([0.0, 0.3, 1.0])
    res = prof.thresholds(light=light)
    topo = prof.topology
    from jnd.contrast import pair_contrast

    normalised = pair_contrast(*topo.pair_normals(), light) * prof.model.csf(prof.pair_frequency_cpd)
    per_vertex = [normalised[topo.vertex_pair[topo.vertex_ptr[v]:topo.vertex_ptr[v + 1]]] for v in range(topo.n_vertices)]
    masked = np.array([p.size > 0 and np.all(p > 1) for p in per_vertex]) & (res.flags == 0)
    flat = np.array([p.size > 0 and np.all(p < 1) for p in per_vertex]) & (res.flags == 0)
    assert masked.sum() >= 50 and flat.sum() >= 500  # the premise: both kinds of vertex exist
    assert np.median(res.jnd[masked]) > 1.25 * np.median(res.jnd[flat])


@pytest.mark.parametrize("name", ["buste.off", "horse.ply"])
def test_doubling_the_default_light_count_changes_median_by_less_than_2_percent(mesh_path, name):
    prof = Profiler(mesh_path(name))
    default = np.median(prof.thresholds(light="independent").jnd)  # DEFAULT_N_LIGHTS = 64
    doubled = np.median(prof.thresholds(light="independent", n_lights=128).jnd)
    assert abs(doubled - default) / default < 0.02


# ----------------------------------------------------------------------------- directions, options, errors


def test_tangent_is_least_tolerant_of_its_directions(cow):
    prof = Profiler(cow)
    verts = np.arange(0, cow.n_vertices, 97)
    tan = prof.thresholds(direction="tangent", n_tangent=4, light="independent", n_lights=16, vertices=verts)
    dirs = prof.directions("tangent", n_tangent=4)
    singles = []
    for k in range(4):
        field = prof.topology.to_file_order(dirs[:, k, :], fill=1.0)
        singles.append(prof.thresholds(direction=field, light="independent", n_lights=16, vertices=verts).jnd)
    best = np.min(singles, axis=0)
    np.testing.assert_allclose(tan.jnd, best, rtol=0.05)
    assert np.all(tan.jnd <= best * 1.05)


def test_random_direction_needs_seed_and_is_reproducible(cow):
    prof = Profiler(cow)
    with pytest.raises(ValueError, match="needs a seed"):
        prof.thresholds(direction="random")
    a = prof.thresholds(direction="random", seed=3, vertices=np.arange(50)).jnd
    b = prof.thresholds(direction="random", seed=3, vertices=np.arange(50)).jnd
    np.testing.assert_array_equal(a, b)
    # the seed decides the directions: seed 3's are jnd.directions.random_directions of default_rng(3), and seed 4
    # gives others (a review found a mutant ignoring the seed passing the lines above)
    field = random_directions(cow.n_vertices, np.random.default_rng(3))
    np.testing.assert_array_equal(a, prof.thresholds(direction=field, vertices=np.arange(50)).jnd)
    assert np.any(prof.thresholds(direction="random", seed=4, vertices=np.arange(50)).jnd != a)


def test_unreferenced_vertices_get_nan(mesh_path):
    res = profile_details(mesh_path("stanford-bunny.obj"))
    # ../shared/meshes/README.md: 35,947 'v' lines, 34,834 referenced by faces
    assert np.sum(np.isnan(res.jnd)) == 35947 - 34834
    assert np.all(res.flags[np.isnan(res.jnd)] == -1)
    assert res.summary()["unreferenced_vertices"] == 1113


def test_selected_vertices_get_the_whole_profiles_values(mesh_path):
    # A selection (sorted, unsorted with repeats, with unreferenced vertices) is computed on its distinct
    # merged vertices and mapped back: every array equals the whole profile's at those indices, bit for bit.
    prof = Profiler(mesh_path("stanford-bunny.obj"))
    whole = prof.thresholds()
    unreferenced = np.flatnonzero(np.isnan(whole.jnd))[:3]
    for sel in (np.arange(100, 400), np.array([7, 3, 3, 500, 7, 0]), np.r_[unreferenced, 10, 11, unreferenced[0]]):
        part = prof.thresholds(vertices=sel)
        for name in ("jnd", "flags", "visibility", "evaluations"):
            assert getattr(part, name).tobytes() == getattr(whole, name)[sel].tobytes(), (name, sel)


def test_option_validation(cow):
    prof = Profiler(cow)
    with pytest.raises(ValueError, match="direction='sideways'"):
        prof.thresholds(direction="sideways")
    with pytest.raises(ValueError, match="light='back'"):
        prof.thresholds(light="back")
    with pytest.raises(ValueError, match="visibility_threshold=1.5"):
        SearchOptions(visibility_threshold=1.5)
    with pytest.raises(ValueError, match="search='newton'"):
        SearchOptions(search="newton")
    with pytest.raises(ValueError, match="n_lights=0"):
        prof.thresholds(light="independent", n_lights=0)
    with pytest.raises(ValueError, match=r"n_lights=True: must be a whole number >= 1 \(not a bool\)"):
        prof.thresholds(light="independent", n_lights=True)
    with pytest.raises(ValueError, match="expected shape"):
        prof.thresholds(direction=np.ones((3, 3)))
    bad = np.ones((cow.n_vertices, 3))
    bad[7] = 0
    with pytest.raises(ValueError, match="first at vertex 7"):
        prof.thresholds(direction=bad)
