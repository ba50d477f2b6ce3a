"""Per-vertex JND profile: the displacement each vertex tolerates before it becomes visible (paper §4).

Use :func:`profile` for the common case (an array aligned with the input file's vertices), or
:class:`Profiler` to compute several profiles or visibilities of one mesh under one viewing set-up
without rebuilding its topology.

Defaults (every one can be changed by a keyword):

- display: the paper's 23-inch 1920x1080 screen at 50 cm (:class:`jnd.display.Display`);
- camera: :meth:`jnd.display.Camera.framing`: 60 deg vertical field of view, on the +z side of the
  bounding-box centre at one bounding-box diagonal, the full screen as viewport;
- light: ``front`` (fixed to the camera); ``independent`` for the light-independent mode, whose
  lights cover the light band (:data:`jnd.lighting.DEFAULT_LIGHT_BAND`, a :class:`Profiler` setting);
- direction: the vertex normal;
- perceptual model: the paper's fitted parameters (β = 3.6);
- search: :class:`jnd.search.SearchOptions` (visibility threshold 0.95, precision 0.005, upper bound
  a tenth of the bounding-box diagonal, paper §4.3; the first-crossing search of :mod:`jnd.kernel`).

Vertices behind the camera (a camera placed inside or among the model) are not evaluated as if they
were visible: a face pair counts only when its four corners are in front of the camera, and a vertex
behind it gets the bound with :data:`jnd.kernel.FLAG_BEHIND_CAMERA` (and ``FLAG_AT_BOUND``).

Progress is reported to a callback ``progress(done, total)`` (vertices), never drawn here; the
command line draws it with tqdm.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import checks

from . import flags as kernel_flags
from .directions import DEFAULT_N_TANGENT, field_directions, random_directions, vertex_frames
from .display import DEFAULT_FOV_DEG, Camera, Display
from .errors import JndlabError
from .lighting import (DEFAULT_LIGHT_BAND, DEFAULT_N_LIGHTS, MIN_ALPHA_BAR, IndependentLights, check_light_band,
                       check_n_lights, resolve_light)
from .mesh import DIAGONAL_RANGE, MIN_EXTENT_TO_COORDINATE, Mesh, check_geometry, load_mesh  # noqa: F401  (re-exported)
from .perception import PerceptualModel
from .search import SearchOptions
from ._threads import concurrently
from .topology import Topology, build_topology

_SEARCH_METHODS = {"first-crossing": kernel_flags.METHOD_FIRST_CROSSING, "bisection": kernel_flags.METHOD_BISECTION}

#: Largest number of visibility evaluations per vertex before the search gives up (flagged).
MAX_EVALUATIONS = 200
#: Vertices per kernel call: progress is reported per chunk.
CHUNK = 8192
#: Most vertices per call of the ahead-of-time kernel (:func:`search_chunk`): each call forks its workers, and
#: while they run, a page either process writes is copied (horse.ply under a fixed light: 0.35 s in chunks
#: of 8192, 0.27-0.30 s in one call).
AOT_CHUNK = 1 << 17
#: Vertices x lights x directions per call of the ahead-of-time kernel: about 0.5-1 s of its search on 2 cores,
#: so that progress is reported and Ctrl-C taken at least that often (its workers hold the GIL).
AOT_WORK = 1 << 21
#: The ahead-of-time kernel forks a worker for every this many blocks at most (:func:`jnd._aot.run_lanes`: forking
#: costs 1-4 ms, a block 0.3-1.5 ms; small calls, a simplification's or an observer's, stay in this process).
MIN_BLOCKS_PER_WORKER = 8
#: Vertices per parallel work item inside the kernel (scratch arrays are allocated once per block).
BLOCK = 32
#: A search whose working memory would exceed this is refused before anything is allocated
#: (``--tangent-directions`` and ``--lights`` multiply it).
MEMORY_LIMIT_BYTES = 2 * 2**30

ProgressCallback = Callable[[int, int], None]


@dataclass(frozen=True, eq=False)
class ProfileResult:
    """A JND profile and how it was obtained.

    Attributes
    ----------
    jnd : (n,) float64, model units
        Per input-file vertex; NaN for vertices no face references.
    flags : (n,) int64
        :data:`jnd.kernel.FLAG_AT_BOUND`, ``FLAG_JUMP``, ``FLAG_NO_PAIRS``, ``FLAG_MAX_EVALS``,
        ``FLAG_NON_MONOTONE``, ``FLAG_BEHIND_CAMERA`` bits; -1 where ``jnd`` is NaN.
    visibility : (n,) float64
        Detection probability at the returned displacement: in ``[th - precision, th)`` with the
        default first-crossing search, within ``precision`` of ``th`` (either side) with
        ``search="bisection"``, unless flagged.
    evaluations : (n,) int64
        Visibility evaluations the search used.
    settings : dict
        Everything needed to reproduce the profile (display, camera, light, light band, direction,
        model, search).
    topology : Topology
    seconds : float
    """

    jnd: np.ndarray
    flags: np.ndarray
    visibility: np.ndarray
    evaluations: np.ndarray
    settings: dict
    topology: Topology
    seconds: float

    def count(self, flag: int) -> int:
        """Vertices with ``flag`` set."""
        return int(np.sum((self.flags > 0) & ((self.flags & flag) != 0)))

    @property
    def n_at_bound(self) -> int:
        return self.count(kernel_flags.FLAG_AT_BOUND)

    @property
    def n_jumps(self) -> int:
        return self.count(kernel_flags.FLAG_JUMP)

    @property
    def n_max_evals(self) -> int:
        return self.count(kernel_flags.FLAG_MAX_EVALS)

    @property
    def n_non_monotone(self) -> int:
        return self.count(kernel_flags.FLAG_NON_MONOTONE)

    @property
    def n_behind_camera(self) -> int:
        return self.count(kernel_flags.FLAG_BEHIND_CAMERA)

    def summary(self) -> dict:
        finite = self.jnd[np.isfinite(self.jnd)]
        return {
            "vertices": int(self.jnd.shape[0]),
            "vertices_with_jnd": int(finite.size),
            "unreferenced_vertices": int(np.sum(np.isnan(self.jnd))),
            "jnd_min": float(finite.min()) if finite.size else None,
            "jnd_median": _median(finite) if finite.size else None,
            "jnd_max": float(finite.max()) if finite.size else None,
            "flagged_at_bound": self.n_at_bound,
            "flagged_jump": self.n_jumps,
            "flagged_max_evaluations": self.n_max_evals,
            "flagged_non_monotone": self.n_non_monotone,
            "flagged_behind_camera": self.n_behind_camera,
            "mean_evaluations": float(self.evaluations[self.flags >= 0].mean()) if finite.size else 0.0,
            "topology": dict(self.topology.counts),
            "settings": self.settings,
            "seconds": self.seconds,
        }


@dataclass(frozen=True, eq=False)
class Trace:
    """Why vertex ``vertex`` has the JND it has (paper Fig. 10): visibility of each face pair it affects
    against the displacement, under the light and along the direction that decide its JND.

    Attributes
    ----------
    vertex : int
        Input-file vertex index.
    displacements : (G,) float64, model units
        Increasing; includes ``jnd`` exactly.
    pair_visibility : (G, m) float64
        Detection probability (Eq. 11) of each affected pair; 0 where the pair does not count under
        the light (a face unlit before the displacement).
    visibility : (G,) float64
        Their maximum: the vertex's visibility, what the search tests.
    pairs : (m, 4) int64
        Input-file vertex indices ``(e0, e1, a, b)`` of each pair; ``roles`` (m,) the vertex's role in it
        (0, 1: on the shared edge; 2, 3: opposite it).
    counts : (m,) bool
        Whether the pair counts under the light.
    jnd, jnd_visibility, flags :
        The profile's result for this vertex (:meth:`Profiler.thresholds` with the same settings).
    light, direction : (3,) float64
        The model-space light and the unit displacement direction whose visibility is largest at ``jnd``.
    threshold, precision, upper_bound : float
    settings : dict
    """

    vertex: int
    displacements: np.ndarray
    pair_visibility: np.ndarray
    visibility: np.ndarray
    pairs: np.ndarray
    roles: np.ndarray
    counts: np.ndarray
    jnd: float
    jnd_visibility: float
    flags: int
    light: np.ndarray
    direction: np.ndarray
    threshold: float
    precision: float
    upper_bound: float
    settings: dict

    @property
    def jnd_index(self) -> int:
        """Index of ``jnd`` in ``displacements``."""
        return int(np.flatnonzero(self.displacements == self.jnd)[0])

    def to_dict(self) -> dict:
        return {
            "vertex": self.vertex, "jnd": self.jnd, "jnd_visibility": self.jnd_visibility, "flags": self.flags,
            "light": self.light.tolist(), "direction": self.direction.tolist(), "pairs": self.pairs.tolist(),
            "roles": self.roles.tolist(), "counts": self.counts.tolist(), "threshold": self.threshold,
            "precision": self.precision, "upper_bound": self.upper_bound,
        }


def _as_mesh(mesh) -> Mesh:
    if isinstance(mesh, Mesh):
        return mesh
    if isinstance(mesh, (str, Path)):
        return load_mesh(mesh)
    raise TypeError(f"mesh={type(mesh).__name__}: expected a jnd.mesh.Mesh or a path to a mesh file")




def check_camera_distance(distance, diagonal: float, *, fov_deg: float = DEFAULT_FOV_DEG,
                          viewport_height_px: int = 1080, name: str = "camera_distance") -> float | None:
    """``distance`` if the model seen from it spans at least one pixel, else a :class:`checks.CheckError`."""
    if distance is None:
        return None
    d = checks.number(name, distance, lo=0.0, lo_open=True)
    focal_px = viewport_height_px / (2.0 * np.tan(np.deg2rad(fov_deg) / 2.0))
    limit = diagonal * focal_px
    if not d <= limit:
        raise checks.CheckError(f"{checks.describe(name, distance)}: the model (diagonal {diagonal:.4g}) would span "
                                f"{diagonal * focal_px / d:.3g} px on screen; must be at most {limit:.4g} model units "
                                "so that it spans at least 1 px")
    return d


def csf_upper_bound(model: PerceptualModel, nyquist_cpd: float) -> float:
    """An upper bound of the CSF over every frequency a screen shows, ``(0, nyquist_cpd]``.

    On each interval ``[f_i, f_(i+1)]`` of a fine grid the CSF is at most
    ``(1 - a + f_(i+1)/f0) exp(-f_i^p)`` (a growing factor times a falling one); the largest of those
    is within 0.1 % of the true maximum.  The first-crossing search uses it where a frequency is unknown.
    """
    c = model.csf
    f = np.concatenate([[0.0], np.geomspace(1e-6, nyquist_cpd, 20000)])
    return float(np.max((1.0 - c.a + f[1:] / c.f0) * np.exp(-(f[:-1] ** c.p))))


def search_chunk(n_lights: int = 1, n_directions: int = 1) -> int:
    """Vertices per kernel call of :meth:`Profiler.thresholds`: with the ahead-of-time kernel (:mod:`jnd._aot`)
    :data:`AOT_WORK` over the lights and directions, between :data:`CHUNK` and :data:`AOT_CHUNK`; else
    :data:`CHUNK`."""
    from . import _aot

    if _aot.entry("search_lanes") is None:
        return CHUNK
    return int(min(max(AOT_WORK // max(int(n_lights) * int(n_directions), 1), CHUNK), AOT_CHUNK))


def search_memory_bytes(n_queries: int, n_directions: int, n_lights: int, max_pairs: int, n_threads: int,
                        chunk: int = CHUNK) -> float:
    """Working memory of one :meth:`Profiler.thresholds` call, bytes (the query arrays and directions of one
    ``chunk``, the kernel's scratch per thread, the results)."""
    k, l, m = float(n_directions), float(n_lights), float(max(max_pairs, 1))
    chunk = min(float(n_queries), chunk)
    directions = chunk * (k * 3 + 10) * 8  # and the query arrays: normal, t1, t2, alpha_bar
    scratch = m * 16 * 8 + m * l * 4 * 8 + 2 * k * m * 10 * 8 + 2 * 2 * k * m * l * 8 + l * 3 * 8
    results = float(n_queries) * 8 * 8
    return directions + n_threads * scratch + results


class Profiler:
    """One mesh seen on one display through one camera, ready for JND and visibility queries.

    Parameters
    ----------
    mesh : Mesh or path
    display : Display, optional
    camera : Camera, optional
        Default :meth:`Camera.framing` of the mesh with ``fov_deg`` and ``camera_distance``, with the
        whole screen as viewport.
    fov_deg : float, optional
        Field of view of the default camera, degrees (ignored when ``camera`` is given).
    camera_distance : float, optional
        Distance of the default camera to the bounding-box centre, model units (default: the diagonal).
    model : PerceptualModel, optional
        CSF, masking and psychometric slope (default: the paper's).
    light_band : (float, float), optional
        Polar band of the light-independent mode's lights, fractions of ``alpha_bar`` (default
        :data:`jnd.lighting.DEFAULT_LIGHT_BAND`; see :mod:`jnd.lighting`).
    """

    def __init__(
        self,
        mesh,
        *,
        display: Display | None = None,
        camera: Camera | None = None,
        fov_deg: float = DEFAULT_FOV_DEG,
        camera_distance: float | None = None,
        model: PerceptualModel | None = None,
        light_band: tuple[float, float] = DEFAULT_LIGHT_BAND,
    ) -> None:
        self.mesh = _as_mesh(mesh)
        self.light_band = check_light_band(light_band)
        self.display = display or Display()
        diagonal = check_geometry(self.mesh)
        if camera is None:
            check_camera_distance(camera_distance, diagonal, fov_deg=fov_deg,
                                  viewport_height_px=self.display.resolution_px[1])
        self.topology = build_topology(self.mesh)
        if self.topology.n_vertices == 0:
            raise JndlabError(f"{self.mesh.source}: no usable vertices")
        self.camera = camera or Camera.framing(
            self.topology.bounds(), fov_deg=fov_deg, distance=camera_distance, viewport_px=self.display.resolution_px
        )
        self.model = model or PerceptualModel()
        topo = self.topology
        # three independent array pipelines, at once (jnd._threads)
        normals, sensitivities, frames = concurrently(topo.pair_normals, self._initial_sensitivities,
                                                      lambda: vertex_frames(topo))
        self._na0, self._nb0 = normals
        #: (nu,) bool: merged vertices behind the camera (or in its plane).
        self._sens0, self.behind_camera = sensitivities
        self._normals, self._t1, self._t2 = frames
        self._view = np.ascontiguousarray(self.camera.view_matrix())
        self._cam = np.array([self.camera.focal_px, *self.camera.viewport_px, self.display.pixels_per_degree], float)
        self._model = np.array(self.model.as_tuple(), float)
        self._csf_max = csf_upper_bound(self.model, self.display.nyquist_cpd)
        self._max_pairs = int(np.diff(topo.vertex_ptr).max()) if topo.n_vertices else 0

    def _initial_sensitivities(self) -> tuple[np.ndarray, np.ndarray]:
        """``(sens0 (p,), behind_camera (nu,))``: the CSF at every pair's undisplaced frequency (Eq. 6), -1 for a
        pair that does not count, and which merged vertices are behind the camera (or in its plane)."""
        topo = self.topology
        px, depth = self.camera.project_px(topo.positions)  # each vertex projected once, for every pair and the test
        f0 = self._pair_frequencies(projected=(px, depth))
        del px
        sens0 = np.ascontiguousarray(self.model.csf(f0))
        del f0  # recomputed by pair_frequency_cpd when asked: the search needs the sensitivities only
        behind = depth <= 0.0
        # A pair counts only with its four corners in front of the camera: encoded as a negative
        # sensitivity, which the kernel treats as "does not count".
        if np.any(behind):
            sens0[behind[topo.pairs].any(axis=1)] = -1.0
        return sens0, behind

    def _pair_frequencies(self, *, projected=None) -> np.ndarray:
        topo = self.topology
        return self.display.cycles_per_degree(
            self.camera.segment_lengths_px(topo.positions, topo.pairs[:, 2], topo.pairs[:, 3], projected=projected))

    @property
    def pair_frequency_cpd(self) -> np.ndarray:
        """(p,) float64, cycles per degree: the frequency of every face pair on screen, undisplaced (Eq. 4)."""
        return self._pair_frequencies()

    # ------------------------------------------------------------------ inputs

    def directions(self, direction="normal", *, n_tangent: int = DEFAULT_N_TANGENT, seed: int | None = None) -> np.ndarray:
        """(nu, K, 3) unit directions per merged vertex for a direction spec (see :mod:`jnd.directions`)."""
        return self._directions_of(self._direction_source(direction, n_tangent, seed), np.arange(self.topology.n_vertices))

    def _direction_source(self, direction, n_tangent, seed):
        """``("normal"|"tangent", K)`` or ``("field", (nu, 1, 3) array)``: directions computed per chunk."""
        topo = self.topology
        if isinstance(direction, str):
            if direction == "normal":
                return "normal", 1
            if direction == "tangent":
                return "tangent", checks.integer("n_tangent", n_tangent, lo=1)
            if direction == "random":
                if seed is None:
                    raise ValueError("direction='random': needs a seed (results must be reproducible)")
                seed = checks.integer("seed", seed, lo=0)
                field_ = random_directions(topo.file_to_merged.shape[0], np.random.default_rng(seed))
                return "field", field_directions(topo, field_)
            raise ValueError(f"direction={direction!r}: expected normal, tangent, random or an (n, 3) array")
        return "field", field_directions(topo, direction)

    def _directions_of(self, source, verts: np.ndarray) -> np.ndarray:
        kind, value = source
        if kind == "normal":
            return np.ascontiguousarray(self._normals[verts][:, None, :])
        if kind == "tangent":
            # cos * t1 + sin * t2, direction by direction: the same numbers without (q, K, 3) temporaries (the
            # working memory :func:`search_memory_bytes` counts is the result alone)
            ang = 2.0 * np.pi * np.arange(value) / value
            cos, sin = np.cos(ang), np.sin(ang)
            t1, t2 = self._t1[verts], self._t2[verts]
            out = np.empty((verts.shape[0], value, 3))
            for k in range(value):
                out[:, k] = cos[k] * t1 + sin[k] * t2
            return out
        return np.ascontiguousarray(value[verts])

    def _lights(self, light, n_lights):
        """``(independent, fixed_lights (L, 3), pattern)``."""
        if isinstance(light, str) and light == "independent":
            pattern = IndependentLights.spiral(check_n_lights(n_lights), self.light_band)
            return True, np.zeros((1, 3)), pattern
        fixed = resolve_light(light, self.camera)[None, :]
        return False, fixed, IndependentLights(np.zeros(0), np.zeros(0))

    def _query_arrays(self, verts: np.ndarray):
        alpha = self.topology.alpha_bar[verts]
        alpha = np.maximum(alpha, MIN_ALPHA_BAR)  # our fallback for sharp vertices (jnd.lighting)
        return (np.ascontiguousarray(self._normals[verts]), np.ascontiguousarray(self._t1[verts]),
                np.ascontiguousarray(self._t2[verts]), np.ascontiguousarray(alpha))

    def vertex_lights(self, vertex: int, *, light="front", n_lights: int = DEFAULT_N_LIGHTS) -> np.ndarray:
        """(L, 3) model-space lights the search uses for input-file vertex ``vertex`` (the same arithmetic)."""
        m = self._merged(vertex)
        independent, fixed, pattern = self._lights(light, n_lights)
        if not independent:
            return fixed.copy()
        normals, t1, t2, alpha = self._query_arrays(np.array([m]))
        from . import kernel

        return kernel.vertex_lights(normals[0], t1[0], t2[0], alpha[0], pattern.polar_fraction, pattern.azimuth_rad)

    def _settings(self, **extra) -> dict:
        return {
            "display": self.display.to_dict(),
            "camera": self.camera.to_dict(),
            "model": self.model.to_dict(),
            **extra,
        }

    def _merged(self, vertex) -> int:
        n_file = self.topology.file_to_merged.shape[0]
        v = checks.integer("vertex", vertex, lo=0, hi=n_file - 1)
        m = int(self.topology.file_to_merged[v])
        if m < 0:
            raise JndlabError(f"vertex {v}: no face of {self.mesh.source} references it (it has no JND)")
        return m

    def memory_bytes(self, *, n_queries: int | None = None, n_directions: int = 1, n_lights: int = 1) -> float:
        """Working memory of a :meth:`thresholds` call with these sizes (see :func:`search_memory_bytes`)."""
        from ._forked import worker_count

        nq = self.topology.n_vertices if n_queries is None else n_queries
        return search_memory_bytes(nq, n_directions, n_lights, self._max_pairs, worker_count(),
                                   search_chunk(n_lights, n_directions))

    # ------------------------------------------------------------------ queries

    def thresholds(
        self,
        *,
        direction="normal",
        light="front",
        n_lights: int = DEFAULT_N_LIGHTS,
        n_tangent: int = DEFAULT_N_TANGENT,
        seed: int | None = None,
        options: SearchOptions | None = None,
        upper_bound: float | None = None,
        vertices=None,
        progress: ProgressCallback | None = None,
    ) -> ProfileResult:
        """Per-vertex displacement thresholds: Algorithm 1's threshold crossing (by default the first one along
        the displacement, proved; ``options.search="bisection"``: Algorithm 1 verbatim, which may step over an
        earlier crossing).

        Parameters
        ----------
        direction : ``"normal"``, ``"tangent"``, ``"random"`` or (n, 3) float array
            Displacement direction; an array gives one direction per input-file vertex.
        light : ``"front"``, ``"top-left"``, ``"independent"`` or (3,) float
            Camera-relative light, the light-independent mode, or a model-space direction towards the light.
        n_lights : int
            Lights per vertex in the light-independent mode.
        n_tangent : int
            Tangent directions tried with ``direction="tangent"``.
        options : SearchOptions, optional
            Threshold, precision, upper bound and search (default: Algorithm 1's, first crossing).
        upper_bound : float, model units, optional
            Shorthand for ``options.replace(upper_bound=...)``.
        vertices : (q,) int array, optional
            Input-file vertex indices to compute (default: all).
        progress : callable ``(done, total)``, optional
            Called after each chunk of vertices.
        """
        options = options or SearchOptions()
        if upper_bound is not None:
            options = options.replace(upper_bound=upper_bound)
        n_lights = check_n_lights(n_lights)
        upper = options.upper_bound_for(self.topology.diagonal())
        source = self._direction_source(direction, n_tangent, seed)
        merged = self._select(vertices)
        ok = merged >= 0
        uniq, back = _unique_inverse(merged[ok])
        n_dirs = source[1] if source[0] == "tangent" else 1
        n_l = n_lights if isinstance(light, str) and light == "independent" else 1
        name = f"n_tangent={n_dirs}" if source[0] == "tangent" else f"n_lights={n_l}"
        checks.memory_budget(name, self.memory_bytes(n_queries=uniq.size, n_directions=n_dirs, n_lights=n_l),
                             limit_bytes=MEMORY_LIMIT_BYTES, hint="use fewer tangent directions or lights")
        independent, fixed, pattern = self._lights(light, n_lights)

        start = time.perf_counter()
        topo = self.topology
        d = np.empty(uniq.size)
        p = np.empty(uniq.size)
        flags = np.empty(uniq.size, dtype=np.int64)
        evals = np.empty(uniq.size, dtype=np.int64)
        chunk = search_chunk(n_l, n_dirs)
        for s in range(0, uniq.size, chunk):
            verts = uniq[s:s + chunk]
            normals, t1, t2, alpha = self._query_arrays(verts)
            res = _search(
                verts, self._directions_of(source, verts), topo.positions, topo.pairs, self._na0, self._nb0,
                self._sens0, topo.vertex_ptr, topo.vertex_pair, topo.vertex_role, fixed, independent, normals, t1,
                t2, alpha, pattern.polar_fraction, pattern.azimuth_rad, self._view, self._cam, self._model,
                self._csf_max, options.visibility_threshold, options.precision, upper,
                _SEARCH_METHODS[options.search], MAX_EVALUATIONS, BLOCK,
            )
            d[s:s + chunk], p[s:s + chunk], flags[s:s + chunk], evals[s:s + chunk] = res
            if progress is not None:
                progress(min(s + chunk, uniq.size), uniq.size)
        behind = self.behind_camera[uniq]
        flags[behind] |= kernel_flags.FLAG_BEHIND_CAMERA

        if back is None and uniq.size == merged.size:  # every selected vertex computed once, in order
            out_d, out_p, out_f, out_e = d, p, flags, evals
        else:
            out_d = np.full(merged.size, np.nan)
            out_p = np.full(merged.size, np.nan)
            out_f = np.full(merged.size, -1, dtype=np.int64)
            out_e = np.zeros(merged.size, dtype=np.int64)
            if back is None:
                out_d[ok], out_p[ok], out_f[ok], out_e[ok] = d, p, flags, evals
            else:
                out_d[ok], out_p[ok], out_f[ok], out_e[ok] = d[back], p[back], flags[back], evals[back]
        settings = self._settings(
            direction=direction if isinstance(direction, str) else "field",
            n_tangent=int(n_dirs) if source[0] == "tangent" else None,
            seed=seed,
            light=light if isinstance(light, str) else [float(x) for x in np.ravel(light)],
            light_model=None if independent else fixed[0].tolist(),
            n_lights=int(n_l),
            light_band=list(self.light_band) if independent else None,
            visibility_threshold=options.visibility_threshold,
            precision=options.precision,
            upper_bound=upper,
            search=options.search,
        )
        return ProfileResult(out_d, out_f, out_p, out_e, settings, topo, time.perf_counter() - start)

    def visibility(self, displacements, *, light="front", n_lights: int = DEFAULT_N_LIGHTS) -> np.ndarray:
        """Visibility of displacing each vertex by its own vector, one vertex at a time (Eqs. 9-12).

        Parameters
        ----------
        displacements : (n, 3) float64, model units
            One displacement per input-file vertex (zero rows give visibility 0).

        Returns
        -------
        (n,) float64
            Largest detection probability over the vertex's affected pairs (and lights, in the
            light-independent mode); NaN for unreferenced vertices.
        """
        topo = self.topology
        disp = np.asarray(displacements, dtype=np.float64)
        n_file = topo.file_to_merged.shape[0]
        if disp.shape != (n_file, 3) or not np.all(np.isfinite(disp)):
            raise ValueError(f"displacements: expected a finite ({n_file}, 3) array, got shape {disp.shape}")
        file_ids = np.flatnonzero(topo.file_to_merged >= 0)
        verts = topo.file_to_merged[file_ids]
        mag = np.linalg.norm(disp[file_ids], axis=1)
        dirs = np.where(mag[:, None] > 0, disp[file_ids] / np.where(mag > 0, mag, 1.0)[:, None], self._normals[verts])
        vis = self._visibility_kernel(verts, dirs[:, None, :], mag[:, None], light, n_lights)
        out = np.full(n_file, np.nan)
        out[file_ids] = vis[:, 0]
        return out

    def visibility_curves(self, magnitudes, *, direction="normal", light="front", n_lights: int = DEFAULT_N_LIGHTS,
                          n_tangent: int = DEFAULT_N_TANGENT, seed: int | None = None, vertices=None) -> np.ndarray:
        """Visibility of each vertex displaced by each of its own magnitudes, along ``direction``.

        Parameters
        ----------
        magnitudes : (q, G) float64, model units
            Displacement magnitudes per selected vertex (``vertices``, default all input-file vertices).
        direction, light, n_lights, n_tangent, seed :
            As in :meth:`thresholds` (with several directions, the largest visibility over them).

        Returns
        -------
        (q, G) float64
            Detection probabilities; NaN rows for unreferenced vertices.
        """
        merged = self._select(vertices)
        mag = np.asarray(magnitudes, dtype=np.float64)
        if mag.ndim != 2 or mag.shape[0] != merged.size or not np.all(np.isfinite(mag)) or np.any(mag < 0):
            raise ValueError(f"magnitudes: expected a finite, non-negative ({merged.size}, G) array, got shape {mag.shape}")
        ok = merged >= 0
        source = self._direction_source(direction, n_tangent, seed)
        out = np.full(mag.shape, np.nan)
        if np.any(ok):
            verts = merged[ok]
            out[ok] = self._visibility_kernel(verts, self._directions_of(source, verts), mag[ok], light, n_lights)
        return out

    def _visibility_kernel(self, verts, dirs, magnitudes, light, n_lights) -> np.ndarray:
        topo = self.topology
        independent, fixed, pattern = self._lights(light, n_lights)
        normals, t1, t2, alpha = self._query_arrays(verts)
        from . import kernel

        return kernel.visibility(
            verts, np.ascontiguousarray(dirs), np.ascontiguousarray(magnitudes), topo.positions, topo.pairs,
            self._na0, self._nb0, self._sens0, topo.vertex_ptr, topo.vertex_pair, topo.vertex_role, fixed,
            independent, normals, t1, t2, alpha, pattern.polar_fraction, pattern.azimuth_rad, self._view, self._cam,
            self._model, BLOCK,
        )

    def trace(self, vertex: int, *, direction="normal", light="front", n_lights: int = DEFAULT_N_LIGHTS,
              n_tangent: int = DEFAULT_N_TANGENT, seed: int | None = None, options: SearchOptions | None = None,
              n_points: int = 241) -> Trace:
        """Paper Fig. 10 for one vertex: each affected pair's visibility against the displacement.

        The JND is the profile's (:meth:`thresholds` for this vertex with the same settings); the light
        and direction shown are those whose visibility is largest at that JND (with a fixed light, that
        light).  The displacements are ``n_points`` log-spaced from ``1e-3`` of the JND to the upper
        bound, and the JND itself.
        """
        n_points = checks.integer("n_points", n_points, lo=2, hi=100000)
        options = options or SearchOptions()
        m = self._merged(vertex)
        res = self.thresholds(direction=direction, light=light, n_lights=n_lights, n_tangent=n_tangent, seed=seed,
                              options=options, vertices=[vertex])
        d_star = float(res.jnd[0])
        upper = float(res.settings["upper_bound"])
        dirs = self._directions_of(self._direction_source(direction, n_tangent, seed), np.array([m]))[0]
        lights = self.vertex_lights(vertex, light=light, n_lights=n_lights)
        topo = self.topology
        args = (topo.positions, topo.pairs, self._na0, self._nb0, self._sens0, topo.vertex_ptr, topo.vertex_pair,
                topo.vertex_role, self._view, self._cam, self._model)
        at = np.array([d_star])
        from . import kernel

        best, best_kl = -1.0, (0, 0)
        for k in range(dirs.shape[0]):
            for li in range(lights.shape[0]):
                x = kernel.pair_ratios(m, np.ascontiguousarray(dirs[k]), at, np.ascontiguousarray(lights[li]), *args)
                xm = float(x.max()) if x.size else 0.0
                if xm > best:
                    best, best_kl = xm, (k, li)
        u, lamp = np.ascontiguousarray(dirs[best_kl[0]]), np.ascontiguousarray(lights[best_kl[1]])
        grid = np.unique(np.concatenate([np.geomspace(max(d_star, upper * 1e-12) * 1e-3, upper, n_points), at]))
        ratios = kernel.pair_ratios(m, u, grid, lamp, *args)
        beta = self.model.psychometric.beta
        pair_vis = 1.0 - np.exp(-(ratios**beta))
        sl = slice(topo.vertex_ptr[m], topo.vertex_ptr[m + 1])
        pair_ids = topo.vertex_pair[sl]
        counts = np.array([(lamp @ self._na0[p] > 0) and (lamp @ self._nb0[p] > 0) and self._sens0[p] > 0
                           for p in pair_ids], dtype=bool)
        first = self.first_file_vertices()
        return Trace(
            vertex=int(vertex), displacements=grid, pair_visibility=pair_vis,
            visibility=pair_vis.max(axis=1) if pair_vis.size else np.zeros(grid.size),
            pairs=first[topo.pairs[pair_ids]], roles=topo.vertex_role[sl].copy(), counts=counts, jnd=d_star,
            jnd_visibility=float(res.visibility[0]), flags=int(res.flags[0]), light=lamp.copy(), direction=u.copy(),
            threshold=options.visibility_threshold, precision=options.precision, upper_bound=upper,
            settings=res.settings,
        )

    def first_file_vertices(self) -> np.ndarray:
        """(nu,) int64: the lowest input-file index of each merged vertex."""
        f2m = self.topology.file_to_merged
        ids = np.flatnonzero(f2m >= 0)
        first = np.empty(self.topology.n_vertices, dtype=np.int64)
        first[f2m[ids[::-1]]] = ids[::-1]
        return first

    def _select(self, vertices) -> np.ndarray:
        """Merged index of each selected input-file vertex (-1 for unreferenced ones)."""
        n_file = self.topology.file_to_merged.shape[0]
        if vertices is None:
            return self.topology.file_to_merged
        file_ids = np.asarray(vertices, dtype=np.int64).ravel()
        if file_ids.size and (file_ids.min() < 0 or file_ids.max() >= n_file):
            raise ValueError(f"vertices: indices must be in [0, {n_file - 1}]")
        return self.topology.file_to_merged[file_ids]


def _search(*args):
    """:func:`jnd.kernel.search` of ``args`` (every argument but the lane count): the ahead-of-time kernel's lanes
    in forked processes where it is built (:mod:`jnd._aot`; numba is not imported), else numba's parallel
    loop; the same results bit for bit."""
    from . import _aot, _forked

    nq, block = args[0].shape[0], args[-1]
    if _aot.entry("search_lanes") is not None:
        outputs = (_forked.shared_empty(nq, np.float64), _forked.shared_empty(nq, np.float64),
                   _forked.shared_empty(nq, np.int64), _forked.shared_empty(nq, np.int64))
        if _aot.run_lanes("search_lanes", (nq + block - 1) // block, outputs, args,
                          min_blocks_per_worker=MIN_BLOCKS_PER_WORKER):
            return outputs
    from . import kernel
    from ._numba import lane_count

    return kernel.search(*args, lane_count())


def _median(values: np.ndarray) -> float:
    """``np.median`` of finite ``values`` (the same number: the middle one, or the mean of the middle two),
    without its check for masked arrays, which imports ``numpy.ma`` (18 ms of a profile process)."""
    n = values.size
    part = np.partition(values, [(n - 1) // 2, n // 2])
    return float(np.mean(part[(n - 1) // 2:n // 2 + 1]))


def _unique_inverse(values: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """``np.unique(values, return_inverse=True)``, with ``None`` for the inverse when ``values`` are strictly
    increasing (the whole mesh, or sorted selections: then the unique values are ``values`` themselves and the
    inverse is ``arange``), without sorting them."""
    if values.size < 2 or bool(np.all(values[1:] > values[:-1])):
        return values, None
    return np.unique(values, return_inverse=True)


_PROFILER_KEYS = ("display", "camera", "fov_deg", "camera_distance", "model", "light_band")


def profile_details(mesh, **kwargs) -> ProfileResult:
    """Like :func:`profile` but returns the :class:`ProfileResult` (flags, visibility, settings, timing)."""
    setup = {k: kwargs.pop(k) for k in _PROFILER_KEYS if k in kwargs}
    return Profiler(mesh, **setup).thresholds(**kwargs)


def profile(mesh, **kwargs) -> np.ndarray:
    """The JND profile of ``mesh``: (n,) float64 displacement thresholds in model units, NaN for unreferenced vertices.

    Keywords are those of :class:`Profiler` (``display``, ``camera``, ``fov_deg``, ``camera_distance``,
    ``model``, ``light_band``) and of :meth:`Profiler.thresholds` (``direction``, ``light``, ``n_lights``,
    ``options``, ...).
    """
    return profile_details(mesh, **kwargs).jnd
