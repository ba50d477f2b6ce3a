"""JNDs of vertices along their edges, on the mesh as it is now (the cost step's input).

For a batch of half-edges ``u -> v`` this computes the JND of ``u`` displaced towards ``v``
(Algorithm 1, :mod:`jnd.kernel`) from ``u``'s neighbourhood in the mesh state, in one compiled,
parallel call, without building a :class:`~jnd.profiler.Profiler` per change.  Per vertex it
gathers what a Profiler of the current mesh would hold for it, computed the way the Profiler
computes it:

- the face pairs ``u`` affects (those across its edges and those across the edges opposite it), in
  the topology's convention (face A is the one whose half-edge comes first, :func:`jnd.topology.pair_faces`),
  and their unit normals (as ``Topology.pair_normals``);
- its vertex normal (the area-weighted mean of :func:`jnd.topology.area_weighted_vertex_normals`,
  summed in the same order), ``alpha_bar`` (as :func:`jnd.topology.build_topology`) and its light
  frame towards its lowest-index neighbour (as :func:`jnd.directions.vertex_frames` and
  :func:`jnd.lighting.tangent_frames`);
- the pairs' CSF sensitivities at their frequencies, with the kernel's own on-screen length and
  CSF (the rule the kernel applies to displaced pairs, :func:`jnd.display.Camera.length_px`);
- then the kernel's light pattern (once per vertex), its preparation (initial contrasts and masking
  terms, once per edge, as the search moves the scratch on) and its search (``jnd.kernel._first_crossing``
  or ``_bisection``, the Profiler's), with the Profiler's CSF cap and behind-camera rule.

So a JND here is the one a Profiler of the current mesh gives for that vertex, direction and
search bound, up to rounding (``tests/test_apps_simplification.py`` compares them).  The search
bound of each edge is :func:`.cost.edge_search_bound`.
"""

from __future__ import annotations

import functools

import numpy as np

from .. import kernel
from .._numba import lane_count, lane_take, lane_walk, numba
from ..display import Camera, Display
from ..lighting import MIN_ALPHA_BAR, IndependentLights, resolve_light
from ..perception import PerceptualModel
from ..profiler import MAX_EVALUATIONS, Profiler, csf_upper_bound
from ..topology import ROLE_A, ROLE_B, ROLE_E0, ROLE_E1
from .cost import EDGE_REACH
from .state import MeshState, corner, cross, sorted_faces, twin

#: Distinct values of the kernel's flag bit field (``flag_counts``' length).
_FLAG_VALUES = 2 * kernel.FLAG_BEHIND_CAMERA
#: The flag value :func:`_edge_jnds` returns for a half-edge proved visible below its test displacement.
PROVED_BELOW = -1

#: A guess at least this fraction of the search bound (or an infinite one) first tries to prove the
#: whole edge invisible in one evaluation (:func:`_edge_jnds`).  (A guess is not used to start the
#: search nearer the JND: that saved 9 % of the evaluations of the subdivided buste.off's
#: simplification but moved each JND within the search's band, so that a fresh search of the result
#: no longer found exactly the costs the run had used.)
REACH_GUESS_FRACTION = 0.9

_SEARCH_METHODS = {"first-crossing": kernel.METHOD_FIRST_CROSSING, "bisection": kernel.METHOD_BISECTION}


def profiler_search_settings(profiler: Profiler, *, light, n_lights: int, upper_bound: float | None) -> dict:
    """The Profiler's own search settings (threshold, precision, bound, method, light band) for these options.

    Read from the settings of an empty query, so that the defaults of Algorithm 1 are the ones the
    Profiler defines and are not written a second time here.
    """
    res = profiler.thresholds(light=light, n_lights=n_lights, upper_bound=upper_bound,
                              vertices=np.zeros(0, dtype=np.int64))
    return res.settings


class EdgeJnd:
    """One viewing set-up (display, camera, model, light, search settings) ready for edge-JND batches.

    Parameters
    ----------
    display, camera, model
        As the Profiler of the original mesh has them.
    light : ``"independent"``, ``"front"``, ``"top-left"`` or (3,) float
    n_lights : int
    settings : dict
        :func:`profiler_search_settings` (``visibility_threshold``, ``precision``, ``upper_bound``, ``search``,
        ``light_band``).
    reach : float
        Search bound along an edge as a fraction of its length (:data:`.cost.EDGE_REACH`; ``inf``
        searches every edge up to ``upper_bound``, as a Profiler does).
    first_step_tangent : float
        The tangent term of the search's first step (:data:`jnd.kernel.FIRST_STEP_TANGENT`; 0 starts
        as the Profiler does, which only the step control and so the last digits of the JND depend on).

    Attributes
    ----------
    queries, evaluations : int
        Half-edge JNDs searched so far and the visibility evaluations used (tests included).
    tests, proofs : int
        Half-edges tested at a displacement (``test_at``) and those the test proved visible below it.
    flag_counts : (64,) int64
        How many searches ended with each :mod:`jnd.kernel` flag value (0: found in the band).
    """

    def __init__(self, display: Display, camera: Camera, model: PerceptualModel, *, light, n_lights: int,
                 settings: dict, reach: float = EDGE_REACH,
                 first_step_tangent: float = kernel.FIRST_STEP_TANGENT) -> None:
        self.display = display
        self.camera = camera
        self.model = model
        self.upper_bound = float(settings["upper_bound"])
        self.reach = float(reach)
        self.first_step_tangent = float(first_step_tangent)
        self.threshold = float(settings["visibility_threshold"])
        self.precision = float(settings["precision"])
        self.method = _SEARCH_METHODS[settings["search"]]
        self.independent = isinstance(light, str) and light == "independent"
        if self.independent:
            pattern = IndependentLights.spiral(n_lights, tuple(settings["light_band"]))
            self.fixed = np.zeros((1, 3))
        else:
            pattern = IndependentLights(np.zeros(0), np.zeros(0))
            self.fixed = resolve_light(light, camera)[None, :]
        self.polar_fraction = np.ascontiguousarray(pattern.polar_fraction, dtype=np.float64)
        self.azimuth = np.ascontiguousarray(pattern.azimuth_rad, dtype=np.float64)
        self.view = np.ascontiguousarray(camera.view_matrix())
        self.cam = np.array([camera.focal_px, *camera.viewport_px, display.pixels_per_degree], dtype=np.float64)
        self.model_array = np.array(model.as_tuple(), dtype=np.float64)
        self.csf_max = csf_upper_bound(model, display.nyquist_cpd)  # as the Profiler's bound uses it
        self.queries = 0
        self.tests = 0
        self.proofs = 0
        self.evaluations = 0
        self.last_proved = np.zeros(0, dtype=bool)
        self.flag_counts = np.zeros(_FLAG_VALUES, dtype=np.int64)

    def compute(self, state: MeshState, src: np.ndarray, dst: np.ndarray, guess: np.ndarray | None = None,
                test_at: np.ndarray | None = None) -> np.ndarray:
        """(q,) float64: the JND of ``src[i]`` displaced towards ``dst[i]`` on the current mesh, model units.

        With ``test_at`` (q,), model units: where ``test_at[i] > 0``, the visibility at that displacement
        is evaluated first; if it reaches the threshold, the search's JND is proved to be below it
        (the first-crossing search proves every displacement up to its JND invisible) and
        ``test_at[i]`` is returned instead of searching, with ``self.last_proved[i]`` True (a strict
        upper bound, not the JND; :data:`jnd.simplification.selection` uses it to prove an edge
        visible).  Otherwise, and where ``test_at[i] <= 0``, the JND is searched (``last_proved``
        False).

        ``guess`` (q,), model units, optional: an estimate of each JND (a JND of the same half-edge
        computed before a collapse nearby changed it, or with fewer lights; ``inf``: expected
        invisible all along the edge).  Where it is at least :data:`REACH_GUESS_FRACTION` of the
        search bound, the search first tries to prove the whole edge invisible with one bound
        evaluation (:func:`_edge_jnds`); the JND is the same either way, bit for bit.
        """
        src = np.ascontiguousarray(src, dtype=np.int64)
        dst = np.asarray(dst, dtype=np.int64)
        out = np.empty(src.size)
        self.last_proved = np.zeros(src.size, dtype=bool)
        if src.size == 0:
            return out
        order, verts, start, end = _by_vertex(src)
        # The vertices in a fixed random order: the parallel loop cuts them into contiguous segments (two lanes
        # walk each from either end, jnd._numba.lane_walk), and neighbouring indices cost alike (a subdivided
        # mesh's midpoints follow its original vertices).
        mix = _mixing_order(verts.size)
        verts, req_lo, req_hi = verts[mix], start[mix], end[mix]
        guess = np.zeros(src.size) if guess is None else np.asarray(guess, dtype=np.float64)[order]
        test = np.zeros(src.size) if test_at is None or self.method != kernel.METHOD_FIRST_CROSSING \
            else np.asarray(test_at, dtype=np.float64)[order]
        values, flags, evals = _edge_jnds(
            verts, req_lo, req_hi, np.ascontiguousarray(dst[order]), state.pos, state.faces, state.vf_start, state.vf_count,
            state.pool, self.upper_bound, self.reach, self.fixed, self.independent, self.polar_fraction, self.azimuth,
            self.view, self.cam, self.model_array, self.csf_max, self.threshold, self.precision, self.method,
            MAX_EVALUATIONS, self.first_step_tangent, np.ascontiguousarray(guess), np.ascontiguousarray(test),
            lane_count())
        out[order] = values
        proved = flags == PROVED_BELOW
        self.last_proved[order] = proved
        self.tests += int(np.count_nonzero(test > 0))
        self.proofs += int(np.count_nonzero(proved))
        self.queries += int(src.size - np.count_nonzero(proved))
        self.evaluations += int(evals.sum())
        self.flag_counts += np.bincount(flags[~proved], minlength=_FLAG_VALUES)
        return out


@functools.lru_cache(maxsize=256)
def _mixing_order(n: int) -> np.ndarray:
    """A fixed random permutation of ``n`` (read-only; the same for every call with ``n``)."""
    mix = np.random.default_rng(0).permutation(n)
    mix.flags.writeable = False
    return mix


# --------------------------------------------------------------------------- compiled


@numba.njit(cache=True)
def _by_vertex(src):
    """Requests grouped by source vertex: ``(order, verts, start, end)``, ``src[order]`` sorted (stable) and
    the requests of ``verts[j]`` at ``order[start[j]:end[j]]`` (as ``np.argsort(kind="stable")`` and
    ``np.unique(return_index=True)``)."""
    order = np.argsort(src, kind="mergesort")
    n = src.shape[0]
    n_verts = 0
    for i in range(n):
        if i == 0 or src[order[i]] != src[order[i - 1]]:
            n_verts += 1
    verts = np.empty(n_verts, dtype=np.int64)
    start = np.empty(n_verts, dtype=np.int64)
    end = np.empty(n_verts, dtype=np.int64)
    j = -1
    for i in range(n):
        x = src[order[i]]
        if i == 0 or x != src[order[i - 1]]:
            j += 1
            verts[j] = x
            start[j] = i
        end[j] = i + 1
    return order, verts, start, end


@numba.njit(cache=True, inline="always")
def _norm(x, y, z):
    return np.sqrt(x * x + y * y + z * z)


@numba.njit(cache=True)
def _face_cross(pos, faces, f, out):
    """``cross(p1 - p0, p2 - p0)`` of face ``f`` (unnormalised, as jnd.topology)."""
    i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
    x, y, z = cross(pos[i1, 0] - pos[i0, 0], pos[i1, 1] - pos[i0, 1], pos[i1, 2] - pos[i0, 2],
                    pos[i2, 0] - pos[i0, 0], pos[i2, 1] - pos[i0, 1], pos[i2, 2] - pos[i0, 2])
    out[0] = x
    out[1] = y
    out[2] = z


@numba.njit(cache=True)
def _unit_normal(pos, i0, i1, i2, out):
    """``_normalise(cross(p[i1] - p[i0], p[i2] - p[i0]))`` as jnd.topology.face_normals (zero for a zero cross)."""
    x, y, z = cross(pos[i1, 0] - pos[i0, 0], pos[i1, 1] - pos[i0, 1], pos[i1, 2] - pos[i0, 2],
                    pos[i2, 0] - pos[i0, 0], pos[i2, 1] - pos[i0, 1], pos[i2, 2] - pos[i0, 2])
    n = _norm(x, y, z)
    if n > 0.0:
        out[0] = x / n
        out[1] = y / n
        out[2] = z / n
    else:
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0


@numba.njit(cache=True)
def _vertex_frame(u, fs, pos, faces, normal, t1, t2):
    """Normal, light frame and clamped ``alpha_bar`` of ``u`` from its faces ``fs`` (index order); returns alpha_bar."""
    acc = np.zeros(3)
    c = np.empty(3)
    for k in range(3):  # jnd.topology.area_weighted_vertex_normals: np.add.at over corner k, faces in order
        for f in fs:
            if faces[f, k] == u:
                _face_cross(pos, faces, f, c)
                acc[0] += c[0]
                acc[1] += c[1]
                acc[2] += c[2]
    n = _norm(acc[0], acc[1], acc[2])
    if n > 0.0:
        normal[0], normal[1], normal[2] = acc[0] / n, acc[1] / n, acc[2] / n
    else:
        normal[0], normal[1], normal[2] = 0.0, 0.0, 0.0
    # alpha_bar (jnd.topology.build_topology): pi/2 - mean angle between the vertex normal and its faces' normals
    ang = 0.0
    for f in fs:
        _face_cross(pos, faces, f, c)
        a = _norm(c[0], c[1], c[2])
        cosang = normal[0] * (c[0] / a) + normal[1] * (c[1] / a) + normal[2] * (c[2] / a)
        ang += np.arccos(min(max(cosang, -1.0), 1.0))
    alpha = np.pi / 2 - ang / max(fs.shape[0], 1)
    if n == 0.0:  # jnd.directions.vertex_frames
        normal[0], normal[1], normal[2] = 0.0, 0.0, 1.0
    # reference: the lowest-index neighbour (jnd.topology), the light frame as jnd.lighting.tangent_frames
    ref = -1
    for f in fs:
        for k in range(3):
            x = faces[f, k]
            if x != u and (ref < 0 or x < ref):
                ref = x
    r0, r1, r2 = 0.0, 0.0, 0.0
    if ref >= 0:
        r0, r1, r2 = pos[ref, 0] - pos[u, 0], pos[ref, 1] - pos[u, 1], pos[ref, 2] - pos[u, 2]
    dot = r0 * normal[0] + r1 * normal[1] + r2 * normal[2]
    a0, a1, a2 = r0 - dot * normal[0], r1 - dot * normal[1], r2 - dot * normal[2]
    tn = _norm(a0, a1, a2)
    if tn <= 1e-12 * max(_norm(r0, r1, r2), 1e-300):
        h0, h1 = (1.0, 0.0) if abs(normal[0]) < 0.9 else (0.0, 1.0)
        dot = h0 * normal[0] + h1 * normal[1]
        a0, a1, a2 = h0 - dot * normal[0], h1 - dot * normal[1], 0.0 - dot * normal[2]
        tn = _norm(a0, a1, a2)
    t1[0], t1[1], t1[2] = a0 / tn, a1 / tn, a2 / tn
    x, y, z = cross(normal[0], normal[1], normal[2], t1[0], t1[1], t1[2])
    t2[0], t2[1], t2[2] = x, y, z
    return max(alpha, MIN_ALPHA_BAR)  # as Profiler._query_arrays


@numba.njit(cache=True)
def _vertex_pairs(u, fs, pos, faces, vf_start, vf_count, pool, view, cam, model):
    """The face pairs ``u`` affects: ``(pairs (m, 4), roles (m,), na0 (m, 3), nb0 (m, 3), sens0 (m,))``."""
    cap = 2 * fs.shape[0]
    pairs = np.empty((cap, 4), dtype=np.int64)
    roles = np.empty(cap, dtype=np.int64)
    w = 0
    for f in fs:
        ku = corner(faces, f, u)
        # the pair across the edge u -> x of this face (each incident edge once: the face where it runs u -> x)
        g, kg = twin(faces, vf_start, vf_count, pool, f, ku)
        if g >= 0:
            x = faces[f, (ku + 1) % 3]
            wf = faces[f, (ku + 2) % 3]
            wg = faces[g, (kg + 2) % 3]
            if wf != wg:
                if 3 * f + ku < 3 * g + kg:
                    pairs[w, 0], pairs[w, 1], pairs[w, 2], pairs[w, 3] = u, x, wf, wg
                    roles[w] = ROLE_E0
                else:
                    pairs[w, 0], pairs[w, 1], pairs[w, 2], pairs[w, 3] = x, u, wg, wf
                    roles[w] = ROLE_E1
                w += 1
        # the pair across the edge x -> y opposite u
        ko = (ku + 1) % 3
        g, kg = twin(faces, vf_start, vf_count, pool, f, ko)
        if g >= 0:
            x = faces[f, ko]
            y = faces[f, (ko + 1) % 3]
            z = faces[g, (kg + 2) % 3]
            if z != u:
                if 3 * f + ko < 3 * g + kg:
                    pairs[w, 0], pairs[w, 1], pairs[w, 2], pairs[w, 3] = x, y, u, z
                    roles[w] = ROLE_A
                else:
                    pairs[w, 0], pairs[w, 1], pairs[w, 2], pairs[w, 3] = y, x, z, u
                    roles[w] = ROLE_B
                w += 1
    na0 = np.empty((w, 3))
    nb0 = np.empty((w, 3))
    sens0 = np.empty(w)
    a_, f0_, p_ = model[0], model[1], model[2]
    rows = kernel._view_rows(view)
    for j in range(w):
        e0, e1, a, b = pairs[j, 0], pairs[j, 1], pairs[j, 2], pairs[j, 3]
        _unit_normal(pos, e0, e1, a, na0[j])  # face A = (e0, e1, a), as Topology.pair_normals
        _unit_normal(pos, e1, e0, b, nb0[j])  # face B = (e1, e0, b)
        px = kernel._length_px(pos[a, 0], pos[a, 1], pos[a, 2], pos[b, 0], pos[b, 1], pos[b, 2], rows, cam[0], cam[1],
                               cam[2])
        sens0[j] = kernel._csf(cam[3] / max(px, 2.0), a_, f0_, p_)  # Display.cycles_per_degree, then the CSF
        for c in range(4):  # a corner behind the camera: the pair does not count (as Profiler.behind_camera)
            if kernel._project(pos[pairs[j, c], 0], pos[pairs[j, c], 1], pos[pairs[j, c], 2], view, cam[0], cam[1],
                               cam[2])[2] <= 0.0:
                sens0[j] = -1.0
    return pairs[:w], roles[:w], na0, nb0, sens0


@numba.njit(cache=True)
def _lane_scratch(mmax, nl):
    """One lane's scratch, reused by every vertex it takes (as ``kernel.search`` reuses one per block of
    queries: every search fills what it reads): the query's (``kernel._alloc`` for ``mmax`` pairs, ``nl``
    lights, one direction), pair indices ``0 .. mmax - 1``, lights (3, nl), direction (1, 3), normal and
    light frame (3,) each.  (A function, so that numba's parallel loop does not hoist it out of the lanes.)"""
    return (kernel._alloc(mmax, nl, 1), np.arange(mmax), np.empty((3, nl)), np.empty((1, 3)), np.empty(3),
            np.empty(3), np.empty(3))


@numba.njit(parallel=True, cache=True)
def _edge_jnds(verts, req_lo, req_hi, dst, pos, faces, vf_start, vf_count, pool, upper_bound, reach, fixed_lights,
               independent, polar_fraction, azimuth, view, cam, model, csf_max, th, precision, method, max_evals,
               tangent, guess, test_at, n_lanes):
    """Algorithm 1 for every request ``verts[i] -> dst[r]`` (``r`` in ``req_lo[i]:req_hi[i]``), with the
    reach-first try where ``guess[r] >= REACH_GUESS_FRACTION * upper`` and the test where ``test_at[r] > 0``
    (:meth:`EdgeJnd.compute`).

    The reach-first try: one bound evaluation over ``[0, upper]``; when it proves the whole interval
    below the *lower* edge of the visibility band (``bmax < x(th - precision)``), no displacement in it
    is visible or even within the band, so the first-crossing search would prove its way to ``upper``
    and return it, and ``upper`` is returned at once (the same JND, ``FLAG_AT_BOUND``, one evaluation).
    Otherwise the search runs as without the try (the state at ``d = 0`` is untouched), one evaluation
    dearer.  (Measured, every edge of the first mesh, the same JNDs bit for bit: 8 lights, buste.off
    subdivided once 3.49 -> 3.32 evaluations per JND, the 250k mesh of ``benchmarks/bench_simplify.py``
    4.79 -> 4.00; 64 lights 4.18 -> 4.01 and 5.34 -> 4.56.)

    The test (``test_at[r] > 0``, :meth:`EdgeJnd.compute`): beyond the bound the JND is below it
    already (no evaluation); otherwise the exact visibility at ``test_at[r]``: reaching the threshold
    ratio ``x(th)``, no proof of the search can cover that displacement (a proved interval's bound is
    below ``x(th) (1 - CERT_MARGIN)``), so the search's JND is below it; the flag is then
    :data:`PROVED_BELOW` and the value ``test_at[r]``.  Otherwise the search runs (the state at
    ``d = 0`` is untouched), one evaluation dearer.

    Returns ``(jnd, flags, evaluations)`` per request.
    """
    nr = dst.shape[0]
    out = np.empty(nr)
    flags = np.zeros(nr, dtype=np.int64)
    evals = np.zeros(nr, dtype=np.int64)
    nl = polar_fraction.shape[0] if independent else fixed_lights.shape[0]
    cos_az = np.cos(azimuth)
    sin_az = np.sin(azimuth)
    fixed_t = np.ascontiguousarray(fixed_lights.T)
    x_t = kernel._ratio_at(th, model[7])
    x_cert = x_t * (1.0 - kernel.CERT_MARGIN)  # as kernel._first_crossing
    x_acc = kernel._ratio_at(th - precision, model[7])
    mmax = 1  # the most pairs a vertex of this call can have (two per face around it)
    for i in range(verts.shape[0]):
        mmax = max(mmax, 2 * vf_count[verts[i]])
    # every vertex on its own, the threads balanced by lane_walk (``n_lanes``: lane_count())
    taken = np.zeros(verts.shape[0], dtype=np.bool_)
    for lane in numba.prange(n_lanes):
        qs, local, lights, dirs, normal, t1, t2 = _lane_scratch(mmax, nl)
        first, stop, step = lane_walk(lane, n_lanes, verts.shape[0])
        for i in range(first, stop, step):
            if not lane_take(taken, i):
                break  # the other lane of this segment has it
            u = verts[i]
            fs = sorted_faces(vf_start, vf_count, pool, u)
            alpha = _vertex_frame(u, fs, pos, faces, normal, t1, t2)
            pairs, roles, na0, nb0, sens0 = _vertex_pairs(u, fs, pos, faces, vf_start, vf_count, pool, view, cam, model)
            if pairs.shape[0] == 0:
                for r in range(req_lo[i], req_hi[i]):
                    length = _norm(pos[dst[r], 0] - pos[u, 0], pos[dst[r], 1] - pos[u, 1], pos[dst[r], 2] - pos[u, 2])
                    out[r] = min(upper_bound, reach * length)  # no pair: invisible up to the bound, as kernel.search
                    flags[r] = kernel.FLAG_NO_PAIRS | kernel.FLAG_AT_BOUND
                continue
            if independent:
                kernel._independent_lights(normal, t1, t2, alpha, polar_fraction, cos_az, sin_az, lights)
            else:
                lights[:, :] = fixed_t
            m = pairs.shape[0]
            n_count = -1  # the state at d = 0, prepared on the first request that needs it (a search never changes it)
            for r in range(req_lo[i], req_hi[i]):
                g0, g1, g2 = pos[dst[r], 0] - pos[u, 0], pos[dst[r], 1] - pos[u, 1], pos[dst[r], 2] - pos[u, 2]
                length = _norm(g0, g1, g2)
                dirs[0, 0], dirs[0, 1], dirs[0, 2] = g0 / length, g1 / length, g2 / length  # as field_directions
                upper = min(upper_bound, reach * length)  # cost.edge_search_bound
                if test_at[r] > upper:  # the JND is at most the bound
                    out[r] = test_at[r]
                    flags[r] = PROVED_BELOW
                    continue
                # the state at d = 0, once per vertex: it does not depend on the direction, and the searches keep it
                # (kernel._alloc's buffer 0), as they keep the masking terms computed on first use (t0)
                if n_count < 0:
                    n_count = kernel._prepare(u, 1, local[:m], roles, pos, pairs, na0, nb0, sens0, lights, model,
                                              view, cam, qs)
                if n_count == 0:
                    out[r] = upper  # no pair counts under any light: invisible up to the bound, as kernel.search
                    flags[r] = kernel.FLAG_AT_BOUND
                    continue
                extra = 0
                if test_at[r] > 0.0:
                    x_test, _, _, _ = kernel._evaluate(kernel._REACHES, 0, 0.0, test_at[r], pos[u], dirs, m, qs,
                                                       lights, view, cam, model, csf_max, x_t)
                    if x_test >= x_t:
                        out[r] = test_at[r]
                        flags[r] = PROVED_BELOW
                        evals[r] = 1
                        continue
                    extra = 1
                g = guess[r]
                if method == kernel.METHOD_FIRST_CROSSING and g >= REACH_GUESS_FRACTION * upper:
                    _, fail, bmax, _ = kernel._evaluate(kernel._BOUND, 0, 0.0, upper, pos[u], dirs, m, qs, lights,
                                                        view, cam, model, csf_max, x_cert)
                    if not fail and bmax < x_acc:
                        out[r] = upper
                        flags[r] = kernel.FLAG_AT_BOUND
                        evals[r] = extra + 1
                        continue
                    extra += 1
                if method == kernel.METHOD_BISECTION:
                    d, p, flag, ne = kernel._bisection(pos[u], dirs, m, qs, lights, view, cam, model, csf_max, th,
                                                       precision, upper, max_evals)
                else:
                    # (no evaluation at the bound: it only sets FLAG_NON_MONOTONE, which costs do not use)
                    d, p, flag, ne = kernel._first_crossing(pos[u], dirs, m, qs, lights, view, cam, model, csf_max, th,
                                                            precision, upper, max_evals, False,
                                                            kernel._first_step(qs, m, upper, dirs, tangent))
                out[r] = d
                flags[r] = flag
                evals[r] = ne + extra
    return out, flags, evals
