"""Per-vertex JND profile: the displacement each vertex tolerates before it becomes visible (paper §4).

Use :func:`profile` for the common case (an array aligned with the input file's vertices), or
:class:`Profiler` to compute several profiles or visibilities of one mesh under one viewing set-up
without rebuilding its topology.

Defaults (every one can be changed by a keyword):

- display: the paper's 23-inch 1920x1080 screen at 50 cm (:class:`jnd.display.Display`);
- camera: :meth:`jnd.display.Camera.framing`: 60 deg vertical field of view, on the +z side of the
  bounding-box centre at one bounding-box diagonal, the full screen as viewport;
- light: ``front`` (fixed to the camera); ``independent`` for the light-independent mode;
- direction: the vertex normal;
- perceptual model: the paper's fitted parameters (β = 3.6);
- search: visibility threshold 0.95, precision 0.005, upper bound a tenth of the bounding-box
  diagonal (paper §4.3).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from . import kernel
from .directions import DEFAULT_N_TANGENT, field_directions, random_directions, tangent_directions, vertex_frames
from .display import DEFAULT_FOV_DEG, Camera, Display
from .errors import JndlabError
from .lighting import DEFAULT_N_LIGHTS, MIN_ALPHA_BAR, IndependentLights, resolve_light
from .mesh import Mesh, load_mesh
from .perception import PerceptualModel
from .topology import Topology, build_topology

SearchMethod = Literal["interpolating", "bisection"]
_SEARCH_METHODS = {"interpolating": kernel.METHOD_INTERPOLATING, "bisection": kernel.METHOD_BISECTION}

#: Largest number of function evaluations per vertex before the search gives up (flagged).
MAX_EVALUATIONS = 200
#: Vertices per kernel call: the progress bar advances per chunk.
CHUNK = 4096


@dataclass(frozen=True, eq=False)
class ProfileResult:
    """A JND profile and how it was obtained.

    Attributes
    ----------
    jnd : (n,) float64, model units
        Per input-file vertex; NaN for vertices no face references.
    flags : (n,) int64
        :data:`jnd.kernel.FLAG_AT_BOUND`, ``FLAG_JUMP``, ``FLAG_NO_PAIRS``, ``FLAG_MAX_EVALS`` bits; -1 where ``jnd`` is NaN.
    visibility : (n,) float64
        Detection probability at the returned displacement (within ``precision`` of the threshold
        unless flagged).
    evaluations : (n,) int64
        Visibility evaluations the search used.
    settings : dict
        Everything needed to reproduce the profile (display, camera, light, direction, model, search).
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

    @property
    def n_at_bound(self) -> int:
        return int(np.sum((self.flags > 0) & ((self.flags & kernel.FLAG_AT_BOUND) != 0)))

    @property
    def n_jumps(self) -> int:
        return int(np.sum((self.flags > 0) & ((self.flags & kernel.FLAG_JUMP) != 0)))

    @property
    def n_max_evals(self) -> int:
        return int(np.sum((self.flags > 0) & ((self.flags & kernel.FLAG_MAX_EVALS) != 0)))

    def summary(self) -> dict:
        finite = self.jnd[np.isfinite(self.jnd)]
        return {
            "vertices": int(self.jnd.shape[0]),
            "vertices_with_jnd": int(finite.size),
            "unreferenced_vertices": int(np.sum(np.isnan(self.jnd))),
            "jnd_min": float(finite.min()) if finite.size else None,
            "jnd_median": float(np.median(finite)) if finite.size else None,
            "jnd_max": float(finite.max()) if finite.size else None,
            "flagged_at_bound": self.n_at_bound,
            "flagged_jump": self.n_jumps,
            "flagged_max_evaluations": self.n_max_evals,
            "mean_evaluations": float(self.evaluations[self.flags >= 0].mean()) if finite.size else 0.0,
            "topology": dict(self.topology.counts),
            "settings": self.settings,
            "seconds": self.seconds,
        }


def _as_mesh(mesh) -> Mesh:
    if isinstance(mesh, Mesh):
        return mesh
    if isinstance(mesh, (str, Path)):
        return load_mesh(mesh)
    raise TypeError(f"mesh={type(mesh).__name__}: expected a jnd.mesh.Mesh or a path to a mesh file")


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
    ) -> None:
        self.mesh = _as_mesh(mesh)
        self.topology = build_topology(self.mesh)
        if self.topology.n_vertices == 0:
            raise JndlabError(f"{self.mesh.source}: no usable vertices")
        self.display = display or Display()
        self.camera = camera or Camera.framing(
            self.topology.bounds(), fov_deg=fov_deg, distance=camera_distance, viewport_px=self.display.resolution_px
        )
        self.model = model or PerceptualModel()
        topo = self.topology
        self._na0, self._nb0 = topo.pair_normals()
        pos = topo.positions
        f0 = self.display.cycles_per_degree(self.camera.length_px(pos[topo.pairs[:, 2]], pos[topo.pairs[:, 3]]))
        self.pair_frequency_cpd = f0
        self._sens0 = np.ascontiguousarray(self.model.csf(f0))
        self._normals, self._t1, self._t2 = vertex_frames(topo)
        self._view = np.ascontiguousarray(self.camera.view_matrix())
        self._cam = np.array([self.camera.focal_px, *self.camera.viewport_px, self.display.pixels_per_degree], float)
        self._model = np.array(self.model.as_tuple(), float)

    # ------------------------------------------------------------------ inputs

    def directions(self, direction="normal", *, n_tangent: int = DEFAULT_N_TANGENT, seed: int | None = None) -> np.ndarray:
        """(nu, K, 3) unit directions per merged vertex for a direction spec (see :mod:`jnd.directions`)."""
        topo = self.topology
        if isinstance(direction, str):
            if direction == "normal":
                return self._normals[:, None, :].copy()
            if direction == "tangent":
                return tangent_directions(topo, n_tangent)
            if direction == "random":
                if seed is None:
                    raise ValueError("direction='random': needs a seed (results must be reproducible)")
                field_ = random_directions(topo.file_to_merged.shape[0], np.random.default_rng(seed))
                return field_directions(topo, field_)
            raise ValueError(f"direction={direction!r}: expected normal, tangent, random or an (n, 3) array")
        return field_directions(topo, direction)

    def _lights(self, light, n_lights: int):
        """``(independent, fixed_lights (L, 3), pattern)``."""
        if isinstance(light, str) and light == "independent":
            pattern = IndependentLights.spiral(n_lights)
            return True, np.zeros((1, 3)), pattern
        fixed = resolve_light(light, self.camera)[None, :]
        return False, fixed, IndependentLights(np.zeros(0), np.zeros(0))

    def _query_arrays(self, verts: np.ndarray):
        alpha = self.topology.alpha_bar[verts]
        alpha = np.maximum(alpha, MIN_ALPHA_BAR)  # meshJND's fallback for sharp vertices
        return (np.ascontiguousarray(self._normals[verts]), np.ascontiguousarray(self._t1[verts]),
                np.ascontiguousarray(self._t2[verts]), np.ascontiguousarray(alpha))

    def _settings(self, **extra) -> dict:
        return {
            "display": self.display.to_dict(),
            "camera": self.camera.to_dict(),
            "model": self.model.to_dict(),
            **extra,
        }

    # ------------------------------------------------------------------ queries

    def thresholds(
        self,
        *,
        direction="normal",
        light="front",
        n_lights: int = DEFAULT_N_LIGHTS,
        n_tangent: int = DEFAULT_N_TANGENT,
        seed: int | None = None,
        visibility_threshold: float = 0.95,
        precision: float = 0.005,
        upper_bound: float | None = None,
        search: SearchMethod = "interpolating",
        vertices=None,
        progress: bool = False,
    ) -> ProfileResult:
        """Per-vertex displacement thresholds (Algorithm 1).

        Parameters
        ----------
        direction : ``"normal"``, ``"tangent"``, ``"random"`` or (n, 3) float array
            Displacement direction; an array gives one direction per input-file vertex.
        light : ``"front"``, ``"top-left"``, ``"independent"`` or (3,) float
            Camera-relative light, the light-independent mode, or a model-space direction towards the light.
        n_lights : int
            Lights per vertex in the light-independent mode.
        visibility_threshold, precision : float
            The search stops when the visibility is within ``precision`` of ``visibility_threshold``.
        upper_bound : float, model units, optional
            Largest displacement searched (default: a tenth of the bounding-box diagonal).
        search : ``"interpolating"`` or ``"bisection"``
            Split-point rule inside Algorithm 1's bracket (see :mod:`jnd.kernel`).
        vertices : (q,) int array, optional
            Input-file vertex indices to compute (default: all).
        progress : bool
            Show a progress bar on stderr when the run takes over a second.
        """
        if not (0.0 < visibility_threshold < 1.0):
            raise ValueError(f"visibility_threshold={visibility_threshold!r}: must be in (0, 1)")
        if not (0.0 < precision < min(visibility_threshold, 1.0 - visibility_threshold)):
            raise ValueError(f"precision={precision!r}: must be > 0 and smaller than the distance of the threshold to 0 and 1")
        if search not in _SEARCH_METHODS:
            raise ValueError(f"search={search!r}: expected one of {', '.join(_SEARCH_METHODS)}")
        if int(n_lights) != n_lights or n_lights < 1:
            raise ValueError(f"n_lights={n_lights!r}: must be a positive integer")
        diag = self.topology.diagonal()
        upper = diag / 10.0 if upper_bound is None else float(upper_bound)
        if not np.isfinite(upper) or upper <= 0:
            raise ValueError(f"upper_bound={upper_bound!r}: must be a finite displacement > 0 (model units)")

        start = time.perf_counter()
        topo = self.topology
        dirs_all = self.directions(direction, n_tangent=n_tangent, seed=seed)
        independent, fixed, pattern = self._lights(light, n_lights)
        merged = self._select(vertices)
        ok = merged >= 0
        uniq, back = np.unique(merged[ok], return_inverse=True)
        d = np.empty(uniq.size)
        p = np.empty(uniq.size)
        flags = np.empty(uniq.size, dtype=np.int64)
        evals = np.empty(uniq.size, dtype=np.int64)
        bar = _progress(uniq.size, progress, "JND")
        for s in range(0, uniq.size, CHUNK):
            verts = uniq[s:s + CHUNK]
            normals, t1, t2, alpha = self._query_arrays(verts)
            res = kernel.search(
                verts, np.ascontiguousarray(dirs_all[verts]), topo.positions, topo.pairs, self._na0, self._nb0,
                self._sens0, topo.vertex_ptr, topo.vertex_pair, topo.vertex_role, fixed, independent, normals, t1,
                t2, alpha, pattern.polar_fraction, pattern.azimuth_rad, self._view, self._cam, self._model,
                float(visibility_threshold), float(precision), upper, _SEARCH_METHODS[search], MAX_EVALUATIONS,
            )
            d[s:s + CHUNK], p[s:s + CHUNK], flags[s:s + CHUNK], evals[s:s + CHUNK] = res
            if bar is not None:
                bar.update(verts.size)
        if bar is not None:
            bar.close()

        out_d = np.full(merged.size, np.nan)
        out_p = np.full(merged.size, np.nan)
        out_f = np.full(merged.size, -1, dtype=np.int64)
        out_e = np.zeros(merged.size, dtype=np.int64)
        out_d[ok], out_p[ok], out_f[ok], out_e[ok] = d[back], p[back], flags[back], evals[back]
        settings = self._settings(
            direction=direction if isinstance(direction, str) else "field",
            n_tangent=int(n_tangent) if isinstance(direction, str) and direction == "tangent" else None,
            seed=seed,
            light=light if isinstance(light, str) else [float(x) for x in np.ravel(light)],
            light_model=None if independent else fixed[0].tolist(),
            n_lights=int(n_lights) if independent else 1,
            visibility_threshold=float(visibility_threshold),
            precision=float(precision),
            upper_bound=upper,
            search=search,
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
        independent, fixed, pattern = self._lights(light, n_lights)
        file_ids = np.flatnonzero(topo.file_to_merged >= 0)
        verts = topo.file_to_merged[file_ids]
        mag = np.linalg.norm(disp[file_ids], axis=1)
        dirs = np.where(mag[:, None] > 0, disp[file_ids] / np.where(mag > 0, mag, 1.0)[:, None], self._normals[verts])
        normals, t1, t2, alpha = self._query_arrays(verts)
        vis = kernel.visibility(
            verts, np.ascontiguousarray(dirs[:, None, :]), np.ascontiguousarray(mag), topo.positions, topo.pairs,
            self._na0, self._nb0, self._sens0, topo.vertex_ptr, topo.vertex_pair, topo.vertex_role, fixed,
            independent, normals, t1, t2, alpha, pattern.polar_fraction, pattern.azimuth_rad, self._view, self._cam,
            self._model,
        )
        out = np.full(n_file, np.nan)
        out[file_ids] = vis
        return out

    def _select(self, vertices) -> np.ndarray:
        """Merged index of each selected input-file vertex (-1 for unreferenced ones)."""
        n_file = self.topology.file_to_merged.shape[0]
        if vertices is None:
            return self.topology.file_to_merged
        file_ids = np.asarray(vertices, dtype=np.int64).ravel()
        if file_ids.size and (file_ids.min() < 0 or file_ids.max() >= n_file):
            raise ValueError(f"vertices: indices must be in [0, {n_file - 1}]")
        return self.topology.file_to_merged[file_ids]


def _progress(total: int, enabled: bool, desc: str):
    if not enabled or total <= CHUNK:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="vtx", delay=1.0, leave=False)


def profile_details(mesh, **kwargs) -> ProfileResult:
    """Like :func:`profile` but returns the :class:`ProfileResult` (flags, visibility, settings, timing)."""
    setup = {k: kwargs.pop(k) for k in ("display", "camera", "fov_deg", "camera_distance", "model") if k in kwargs}
    return Profiler(mesh, **setup).thresholds(**kwargs)


def profile(mesh, **kwargs) -> np.ndarray:
    """The JND profile of ``mesh``: (n,) float64 displacement thresholds in model units, NaN for unreferenced vertices.

    Keywords are those of :class:`Profiler` (``display``, ``camera``, ``fov_deg``, ``camera_distance``,
    ``model``) and of :meth:`Profiler.thresholds` (``direction``, ``light``, ``n_lights``, ...).
    """
    return profile_details(mesh, **kwargs).jnd
