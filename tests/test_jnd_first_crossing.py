"""The JND is the first crossing (issue 13): no displacement below a vertex's reported JND is visible.

Algorithm 1 (paper §4.3) brackets ``[0, upper]`` and bisects, which assumes the visibility grows with
the displacement; where it does not, it can step over an earlier crossing and report an invisible
displacement beyond a visible one.  The first-crossing search of :mod:`jnd.kernel` proves every step
it takes.  These tests check the property itself on real meshes, independently of how the search
works: the visibility is evaluated by the plain per-vertex evaluation (the same one
:meth:`Profiler.visibility` uses and ``tests/jnd_reference.py`` checks against the paper's formulas)
on a fine log grid below each vertex's JND.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

import jnd.profiler as profiler_module
from jnd import kernel
from jnd.profiler import Profiler
from jnd.search import SearchOptions

TH, PREC = 0.95, 0.005  # Algorithm 1's defaults (paper §4.3)


def below_jnd_grid(jnd: np.ndarray, upper: float, n_log: int = 48) -> np.ndarray:
    """(q, n_log + 9) displacements below each JND: ``n_log`` log-spaced from ``1e-7 upper`` (or ``1e-3 jnd``
    if smaller) up to the JND, and 9 closing in on it (``jnd (1 - 10^-k)``, k = 1..9)."""
    lo = np.minimum(upper * 1e-7, jnd * 1e-3)
    frac = np.arange(n_log) / n_log
    log_part = lo[:, None] * (jnd / lo)[:, None] ** frac[None, :]
    close = jnd[:, None] * (1.0 - 10.0 ** -np.arange(1, 10))[None, :]
    return np.concatenate([log_part, close], axis=1)


def first_crossing_violations(prof: Profiler, res, **query) -> tuple[int, int]:
    """Vertices with a grid displacement below their JND whose visibility reaches the threshold, and vertices checked."""
    ok = np.isfinite(res.jnd)
    verts = np.flatnonzero(ok)
    grid = below_jnd_grid(res.jnd[ok], res.settings["upper_bound"])
    assert np.all(grid < res.jnd[ok, None])
    vis = prof.visibility_curves(grid, vertices=verts, **query)
    return int(np.sum(np.any(vis >= res.settings["visibility_threshold"], axis=1))), int(verts.size)


def check_first_crossing(prof, *, direction, light, n_lights=16, n_tangent=4):
    query = dict(direction=direction, light=light, n_lights=n_lights, n_tangent=n_tangent)
    res = prof.thresholds(**query)
    bad, n = first_crossing_violations(prof, res, **query)
    assert bad == 0, f"{bad} of {n} vertices have a visible displacement below their JND"
    # and the JND itself is in the band unless flagged (the band is one-sided: p < th)
    band = (res.flags >= 0) & ((res.flags & ~kernel.FLAG_NON_MONOTONE) == 0)
    assert np.all((res.visibility[band] >= TH - PREC) & (res.visibility[band] < TH))
    return res


def test_grid_helper_closes_in_on_the_jnd():
    g = below_jnd_grid(np.array([2.0, 1e-9]), upper=10.0)
    assert g.shape == (2, 57)
    assert g[0, 0] == pytest.approx(1e-6) and g[1, 0] == pytest.approx(1e-12)
    assert g[0, -1] == pytest.approx(2.0 * (1 - 1e-9)) and np.all(np.diff(g, axis=1) > 0)


@pytest.mark.parametrize("light", ["front", "independent"])
@pytest.mark.parametrize("direction", ["normal", "tangent"])
def test_first_crossing_on_every_vertex_of_cow(mesh_path, light, direction):
    check_first_crossing(Profiler(mesh_path("cow.obj")), direction=direction, light=light)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["horse.ply", "buste.off", "bimba.off", "rocker-arm.obj"])
@pytest.mark.parametrize("light", ["front", "independent"])
@pytest.mark.parametrize("direction", ["normal", "tangent"])
def test_first_crossing_on_every_vertex_of_real_meshes(mesh_path, name, light, direction):
    res = check_first_crossing(Profiler(mesh_path(name)), direction=direction, light=light)
    print(f"{name} {light} {direction}: {res.n_non_monotone} non-monotone, {res.n_jumps} jumps, "
          f"{res.n_at_bound} at the bound")


def test_algorithm1_steps_over_an_earlier_crossing_where_the_first_crossing_does_not(mesh_path):
    """Issue 13's finding, reproduced: bisection (Algorithm 1 verbatim) reports JNDs beyond visible
    displacements on buste.off; the default search on the same vertices does not, and flags them."""
    prof = Profiler(mesh_path("buste.off"))
    bis = prof.thresholds(light="front", options=SearchOptions(search="bisection"))
    bad_bis, _ = first_crossing_violations(prof, bis, light="front")
    assert bad_bis > 0  # the premise: Algorithm 1 does step over crossings on this mesh
    fc = prof.thresholds(light="front")
    assert first_crossing_violations(prof, fc, light="front")[0] == 0
    # where bisection's JND is itself visible (p >= th, inside its two-sided band) the first crossing is before it
    visible = (bis.flags == 0) & (bis.visibility >= TH)
    assert visible.sum() > 100 and np.all(fc.jnd[visible] < bis.jnd[visible])


def test_non_monotone_flag_marks_vertices_whose_visibility_falls(mesh_path):
    prof = Profiler(mesh_path("buste.off"))
    res = prof.thresholds(light="front")
    upper = res.settings["upper_bound"]
    flagged = (res.flags & kernel.FLAG_NON_MONOTONE) != 0
    # every vertex with a JND in the band below the bound and invisible at the bound is flagged
    # (Algorithm 1, which tests the bound first, returns the bound for them: issue 13's v7998)
    band = np.flatnonzero((res.flags >= 0) & ((res.flags & ~kernel.FLAG_NON_MONOTONE) == 0) & (res.jnd < upper))
    vis_up = prof.visibility_curves(np.full((band.size, 1), upper), light="front", vertices=band)[:, 0]
    assert np.sum(vis_up < TH) > 0
    assert np.all(flagged[band[vis_up < TH]])
    # the others were flagged because the sweep saw the visibility fall below the JND: a fine grid
    # shows the fall for most of them
    rest = band[(vis_up >= TH) & flagged[band]]
    grid = np.geomspace(upper * 1e-7, res.jnd[rest], 400, axis=1)
    curves = prof.visibility_curves(grid, light="front", vertices=rest)
    falls = np.any(np.diff(curves, axis=1) < -1e-9, axis=1)
    assert rest.size > 0 and falls.mean() > 0.5
    # an unflagged vertex in the band is visible at the bound
    unflagged = np.flatnonzero(res.flags == 0)
    vis = prof.visibility_curves(np.full((unflagged.size, 1), upper), light="front", vertices=unflagged)[:, 0]
    assert np.all(vis >= TH)


# ----------------------------------------------------------------------------- parallel = serial, bit for bit


def _profile_all(prof, **query):
    r = prof.thresholds(**query)
    return r.jnd, r.flags, r.visibility, r.evaluations


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="one numba thread: nothing to compare the serial run with")
@pytest.mark.parametrize("light", ["front", "independent"])
def test_parallel_profile_equals_the_serial_one_bit_for_bit(mesh_path, monkeypatch, light):
    prof = Profiler(mesh_path("buste.off"))
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        serial = _profile_all(prof, light=light, direction="tangent", n_tangent=3, n_lights=16)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        parallel = _profile_all(prof, light=light, direction="tangent", n_tangent=3, n_lights=16)
        monkeypatch.setattr(profiler_module, "BLOCK", 1)  # another split of the work
        blocks = _profile_all(prof, light=light, direction="tangent", n_tangent=3, n_lights=16)
    finally:
        numba.set_num_threads(before)
    for a, b, c in zip(serial, parallel, blocks):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)


@pytest.mark.parametrize("n_lanes", [2, 4, 6])
@pytest.mark.parametrize("n", [0, 1, 2, 7, 100])
def test_lane_walks_compute_every_item_whatever_the_interleaving(n_lanes, n):
    """jnd._numba.lane_walk's protocol (check ``taken``, mark, compute; stop at an item taken) under random
    interleavings of the lanes, a check and its mark being separate steps (as two threads can both see an
    item free): every item is computed, and at most one per segment twice (where the two lanes meet)."""
    from jnd._numba import lane_walk

    rng = np.random.default_rng(7)
    for _ in range(50):
        taken = np.zeros(n, dtype=bool)
        computed = np.zeros(n, dtype=int)
        walks = [list(range(*lane_walk(lane, n_lanes, n))) for lane in range(n_lanes)]
        pos = [0] * n_lanes
        seen = [None] * n_lanes  # the item a lane has checked free and will mark next
        live = [lane for lane in range(n_lanes) if walks[lane]]
        while live:
            lane = live[rng.integers(len(live))]
            if seen[lane] is None:
                item = walks[lane][pos[lane]]
                if taken[item]:
                    live.remove(lane)  # the other lane of the segment has it
                    continue
                seen[lane] = item
            else:
                taken[seen[lane]] = True
                computed[seen[lane]] += 1
                seen[lane] = None
                pos[lane] += 1
                if pos[lane] == len(walks[lane]):
                    live.remove(lane)
        assert np.all(computed >= 1)
        assert np.count_nonzero(computed > 1) <= n_lanes // 2 and computed.max(initial=1) <= 2


@pytest.mark.slow
@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="one numba thread: nothing to compare the serial run with")
def test_every_shared_mesh_profiles_the_same_serially(meshes_dir):
    from jnd.errors import JndlabError

    names = sorted(p.name for p in meshes_dir.iterdir() if p.suffix in (".obj", ".off", ".ply", ".stl"))
    assert len(names) >= 8
    before = numba.get_num_threads()
    checked = 0
    try:
        for name in names:
            try:
                prof = Profiler(meshes_dir / name)
            except JndlabError:
                continue  # a file the loader refuses (it has its own tests)
            numba.set_num_threads(1)
            serial = _profile_all(prof, light="independent")
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
            parallel = _profile_all(prof, light="independent")
            for a, b in zip(serial, parallel):
                np.testing.assert_array_equal(a, b, err_msg=name)
            checked += 1
    finally:
        numba.set_num_threads(before)
    assert checked >= 8


# ----------------------------------------------------------------------------- the trace (Fig. 10)


@pytest.mark.parametrize("light", ["front", "independent"])
def test_trace_jnd_is_the_profile_jnd_and_its_maximum_the_profile_visibility(mesh_path, light):
    prof = Profiler(mesh_path("cow.obj"))
    res = prof.thresholds(light=light)
    for v in (100, 1000, 2500):
        tr = prof.trace(v, light=light)
        assert tr.jnd == res.jnd[v] and tr.flags == res.flags[v]
        i = tr.jnd_index
        # the maximum over the pairs, under the deciding light, is the visibility the search found
        assert tr.visibility[i] == pytest.approx(res.visibility[v], rel=1e-12, abs=1e-15)
        assert np.all(tr.visibility <= 1.0) and np.all(tr.pair_visibility[:, ~tr.counts] == 0.0)
        # below the JND the maximum stays below the threshold (first crossing), and each pair's
        # visibility is at most the vertex's
        assert np.all(tr.visibility[:i] < TH)
        assert np.all(tr.pair_visibility <= tr.visibility[:, None])
        if light == "front":
            np.testing.assert_allclose(tr.light, prof.vertex_lights(v)[0])
        else:  # the deciding light is one of the vertex's own lights
            assert np.min(np.linalg.norm(prof.vertex_lights(v, light=light) - tr.light, axis=1)) == 0.0


def test_the_trace_command_writes_the_figure_and_reports_the_profiles_jnd(mesh_path, tmp_path):
    """``jndlab profile MESH --trace V -o t.png`` (README); until a review ran it, it wrote the PNG and then
    stopped with a NameError, exit 1."""
    import json
    import subprocess
    import sys

    png = tmp_path / "t.png"
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "profile", str(mesh_path("cow.obj")), "--trace",
                          "13", "-o", str(png), "--json"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = json.loads(res.stdout)
    assert out["orientation"] is not None and out["output"] == str(png)
    prof = Profiler(mesh_path("cow.obj"))
    res = prof.thresholds()  # the default (front) light, as the CLI's; vertex 13 is lit by it (flags 0)
    assert res.flags[13] == 0 and out["trace"]["flags"] == 0 and out["trace"]["jnd"] == float(res.jnd[13])


def test_trace_refuses_an_unreferenced_vertex(mesh_path):
    prof = Profiler(mesh_path("stanford-bunny.obj"))
    unreferenced = int(np.flatnonzero(prof.topology.file_to_merged < 0)[0])
    with pytest.raises(ValueError, match=f"vertex {unreferenced}: no face"):
        prof.trace(unreferenced)
    with pytest.raises(ValueError, match="vertex=99999999"):
        prof.trace(99999999)


# ----------------------------------------------------------------------------- options and progress


def test_search_options_hold_algorithm1_defaults_once():
    o = SearchOptions()
    assert (o.visibility_threshold, o.precision, o.upper_bound, o.search) == (0.95, 0.005, None, "first-crossing")
    assert o.upper_bound_for(271.0) == pytest.approx(27.1)  # a tenth of the diagonal (paper §4.3)
    assert SearchOptions(upper_bound=5.0).upper_bound_for(271.0) == 5.0
    with pytest.raises(ValueError, match=r"^--upper-bound 1e\+308: must be at most 100 bounding-box diagonals"):
        SearchOptions(upper_bound=1e308).upper_bound_for(1.0, name="--upper-bound")
    with pytest.raises(ValueError, match="precision=0.2: must be > 0 and smaller"):
        SearchOptions(precision=0.2)
    with pytest.raises(ValueError, match="upper_bound=-1"):
        SearchOptions(upper_bound=-1)
    with pytest.raises(ValueError, match="visibility_threshold=True"):
        SearchOptions(visibility_threshold=True)


def test_progress_is_reported_to_a_callback(mesh_path, monkeypatch):
    monkeypatch.setattr(profiler_module, "CHUNK", 1000)
    monkeypatch.setattr(profiler_module, "AOT_CHUNK", 1000)  # the ahead-of-time kernel's chunks (jnd._aot)
    prof = Profiler(mesh_path("cow.obj"))
    calls = []
    prof.thresholds(progress=lambda done, total: calls.append((done, total)))
    assert calls == [(1000, 2903), (2000, 2903), (2903, 2903)]


def test_memory_is_estimated_before_allocating(mesh_path):
    prof = Profiler(mesh_path("cow.obj"))
    with pytest.raises(ValueError, match=r"^n_tangent=1000000000: would need about .* GiB, above the limit of 2 GiB"):
        prof.thresholds(direction="tangent", n_tangent=10**9)
    with pytest.raises(ValueError, match=r"^n_lights=100000000: would need about"):
        prof.thresholds(light="independent", n_lights=10**8)
