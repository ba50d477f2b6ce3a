"""Modulated random noise (paper §5.1, Eq. 13) and MRMS matching for the validation study.

``v'_i = v_i + rnd_i * M(v_i) * dir_i`` with ``rnd_i = +-1`` and ``dir_i`` the vertex normal or a
random unit direction, and the magnitude

- ``uniform``: ``M = beta_unif`` (model units);
- ``roughness``: ``M = beta_rough * lr(v)``, ``lr`` the FMPD local roughness (:mod:`jnd.roughness`,
  radians, so ``beta_rough`` is in model units per radian);
- ``jnd``: ``M = beta_jnd * jnd(v)``, ``beta_jnd`` dimensionless (the paper's levels are 1 and 2),
  ``jnd(v)`` the JND of the vertex *in the direction ``rnd_i * dir_i`` actually used* (the JND
  depends on the sign of the direction), light-independent by default as in §5.1.

Choices the paper leaves open, made here:

- Signs and directions come from ``numpy.random.default_rng(seed)``: first one sign per merged
  vertex (``rng.integers(0, 2)``, 0 -> -1, 1 -> +1), then, for ``direction="random"``, one direction per
  merged vertex (:func:`jnd.directions.random_directions`).  They do not depend on the method, so
  the three noises of one seed differ only in their magnitudes.  Copies of a vertex at the same
  position (merged by :mod:`jnd.topology`) move together, so the mesh does not tear; unreferenced
  vertices do not move.
- ``normal`` is the area-weighted vertex normal of :mod:`jnd.topology`.
- The JND is the profile's, which is always an invisible displacement: where the visibility jumps
  across the threshold band (``FLAG_JUMP``) the search returns the largest displacement found below
  the jump (:mod:`jnd.kernel`); a vertex invisible up to the search's upper bound gets the bound.
- MRMS matching (``match_mrms``): §5.1 fixes ``beta_unif`` and ``beta_rough`` "such that for the
  meshes altered using our JND model, the MRMS is the biggest for each noise level".  We fit each
  ``beta`` so that its mesh's MRMS is ``ratio`` (default 0.95) times the JND mesh's MRMS, same seed,
  same directions and signs, the same MRMS samples; 0.95 keeps the ordering robust to the MRMS
  sampling error (about 0.1 %) while keeping the geometric error nearly equal.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

import checks

from .directions import random_directions, vertex_frames
from .display import Camera, Display
from .lighting import DEFAULT_N_LIGHTS, check_n_lights
from .mesh import Mesh
from .mrms import DEFAULT_SAMPLES, MrmsReference, MrmsResult, union_diagonal
from .perception import PerceptualModel
from .profiler import Profiler
from .roughness import local_roughness_merged
from .score import first_copies

Method = Literal["uniform", "roughness", "jnd"]
Direction = Literal["normal", "random"]
METHODS = ("uniform", "roughness", "jnd")
DIRECTIONS = ("normal", "random")


@dataclass(frozen=True)
class NoiseOptions:
    """How to draw and modulate the noise.

    Attributes
    ----------
    method : ``"uniform"``, ``"roughness"`` or ``"jnd"``
    level : float
        ``beta`` of Eq. (13): model units (uniform), model units per radian of roughness
        (roughness), dimensionless (jnd).
    direction : ``"normal"`` or ``"random"``
    seed : int
        Seeds the signs and the random directions.
    light : ``"independent"``, ``"front"``, ``"top-left"`` or (3,) float
        Light of the JND (jnd method only).
    n_lights : int
        Lights per vertex in the light-independent mode.
    upper_bound : float, model units, optional
        Upper bound of the JND search (default a tenth of the bounding-box diagonal).
    """

    method: Method = "jnd"
    level: float = 1.0
    direction: Direction = "normal"
    seed: int = 0
    light: object = "independent"
    n_lights: int = DEFAULT_N_LIGHTS
    upper_bound: float | None = None

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method={self.method!r}: expected one of {', '.join(METHODS)}")
        if self.direction not in DIRECTIONS:
            raise ValueError(f"direction={self.direction!r}: expected one of {', '.join(DIRECTIONS)}")
        object.__setattr__(self, "level", checks.number("level", self.level, lo=0))
        checks.integer("seed", self.seed, lo=0)
        check_n_lights(self.n_lights)
        checks.number("upper_bound", self.upper_bound, lo=0, lo_open=True, allow_none=True)


@dataclass(frozen=True, eq=False)
class NoiseResult:
    """A noisy mesh and how it was made.

    Attributes
    ----------
    mesh : Mesh
        The noisy mesh (same faces and vertex order as the input).
    displacements : (n, 3) float64, model units
        ``rnd * M * dir`` per input-file vertex (zero for unreferenced vertices).
    magnitude : (n,) float64, model units
        ``M(v)``; ``||displacements|| == magnitude`` (NaN-free; 0 for unreferenced vertices).
    signs : (n,) float64
        ``rnd``, +1 or -1 (0 for unreferenced vertices).
    directions : (n, 3) float64
        Unit ``dir`` before the sign (zero for unreferenced vertices).
    modulation : (n,) float64
        ``M / beta``: 1 (uniform), ``lr`` (roughness) or ``jnd`` (jnd); NaN for unreferenced vertices.
    options : NoiseOptions
    counts : dict
        ``at_bound`` and ``jumps`` vertices of the JND search (jnd method).
    seconds : float
    """

    mesh: Mesh
    displacements: np.ndarray
    magnitude: np.ndarray
    signs: np.ndarray
    directions: np.ndarray
    modulation: np.ndarray
    options: NoiseOptions
    counts: dict = field(default_factory=dict)
    seconds: float = 0.0


def noise_signs_and_directions(topology, *, direction: Direction, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Per merged vertex ``(signs (nu,), unit directions (nu, 3))`` drawn as the module docstring says."""
    if direction not in DIRECTIONS:
        raise ValueError(f"direction={direction!r}: expected one of {', '.join(DIRECTIONS)}")
    rng = np.random.default_rng(seed)
    nu = topology.n_vertices
    signs = np.where(rng.integers(0, 2, size=nu) == 1, 1.0, -1.0)
    if direction == "normal":
        dirs = vertex_frames(topology)[0]
    else:
        dirs = random_directions(nu, rng)
    return signs, dirs


def add_noise(
    mesh: Mesh,
    *,
    options: NoiseOptions = NoiseOptions(),
    profiler: Profiler | None = None,
    display: Display | None = None,
    camera: Camera | None = None,
    model: PerceptualModel | None = None,
) -> NoiseResult:
    """Eq. (13): add ``uniform``, ``roughness`` or ``jnd`` modulated noise to a mesh.

    Parameters
    ----------
    mesh : Mesh
    options : NoiseOptions
    profiler : Profiler, optional
        The JND set-up of ``mesh`` (jnd method); built from ``display``, ``camera``, ``model`` if absent.

    Returns
    -------
    NoiseResult
    """
    start = time.perf_counter()
    if profiler is None:
        profiler = Profiler(mesh, display=display, camera=camera, model=model)
    elif profiler.mesh is not mesh:
        raise ValueError("profiler: must be the Profiler of the mesh being altered")
    return _NoiseFields.of(mesh, options, profiler).result(options.level, start=start)


@dataclass(frozen=True, eq=False)
class _NoiseFields:
    """Everything of a noise but its level: per merged vertex signs, unit directions and modulation.

    ``result(beta)`` is ``add_noise`` at level ``beta``, bit for bit, without recomputing the fields
    (the MRMS matching tries several levels of one noise).
    """

    mesh: Mesh
    options: NoiseOptions
    topology: object
    signs: np.ndarray
    directions: np.ndarray
    modulation: np.ndarray
    counts: dict

    @classmethod
    def of(cls, mesh: Mesh, options: NoiseOptions, profiler: Profiler) -> "_NoiseFields":
        topo = profiler.topology
        signs_m, dirs_m = noise_signs_and_directions(topo, direction=options.direction, seed=options.seed)
        counts: dict = {}
        if options.method == "uniform":
            mod_m = np.ones(topo.n_vertices)
        elif options.method == "roughness":
            mod_m = local_roughness_merged(topo)
        else:
            field_file = topo.to_file_order(signs_m[:, None] * dirs_m, fill=0.0)
            field_file[topo.file_to_merged < 0] = (0.0, 0.0, 1.0)
            res = profiler.thresholds(direction=field_file, light=options.light, n_lights=options.n_lights,
                                      upper_bound=options.upper_bound)
            counts = {"at_bound": res.n_at_bound, "jumps": res.n_jumps}
            mod_m = res.jnd[first_copies(profiler)]
        return cls(mesh=mesh, options=options, topology=topo, signs=signs_m, directions=dirs_m, modulation=mod_m,
                   counts=counts)

    def vertices(self, level: float) -> np.ndarray:
        """(n, 3) vertex positions of the noisy mesh at ``level``."""
        return self.mesh.vertices + self._displacements(level)

    def _displacements(self, level: float) -> np.ndarray:
        mag_m = level * self.modulation
        disp_m = (self.signs * mag_m)[:, None] * self.directions
        return self.topology.to_file_order(disp_m, fill=0.0)

    def result(self, level: float, *, start: float | None = None) -> NoiseResult:
        start = time.perf_counter() if start is None else start
        topo, options = self.topology, replace(self.options, level=level)
        mag_m = options.level * self.modulation
        ref = topo.file_to_merged >= 0
        disp = self._displacements(options.level)
        out = Mesh(self.mesh.vertices + disp, self.mesh.faces,
                   f"{self.mesh.source} + {options.method} noise (level {options.level:g})")
        return NoiseResult(
            mesh=out,
            displacements=disp,
            magnitude=np.where(ref, topo.to_file_order(mag_m, fill=0.0), 0.0),
            signs=topo.to_file_order(self.signs, fill=0.0),
            directions=topo.to_file_order(self.directions, fill=0.0),
            modulation=topo.to_file_order(self.modulation),
            options=options,
            counts=self.counts,
            seconds=time.perf_counter() - start,
        )


@dataclass(frozen=True, eq=False)
class MatchResult:
    """MRMS matching of one noise to the JND noise of the same level.

    Attributes
    ----------
    noise : NoiseResult
        The matched noise (``options.level`` is the fitted beta).
    mrms : MrmsResult
        Its MRMS against the original.
    jnd_noise : NoiseResult
    jnd_mrms : MrmsResult
    target : float
        ``ratio * jnd_mrms.mrms``, relative.
    iterations : int
        Evaluations of the fine stage (each one side at the full samples; see :func:`match_mrms`).
    converged : bool
        Whether the MRMS reached ``target`` within the tolerance (otherwise the last try is returned).
    """

    noise: NoiseResult
    mrms: MrmsResult
    jnd_noise: NoiseResult
    jnd_mrms: MrmsResult
    target: float
    iterations: int
    converged: bool = True


#: MRMS matching: samples of the coarse stage as a fraction of ``n_samples``, and its relative tolerance.
COARSE_FRACTION = 8
COARSE_TOLERANCE = 0.01
#: MRMS matching: fine tries that compute the full MRMS only when the side towards the original is on target.
FINE_ONE_SIDED = 2


def _power_step(beta: float, value: float, target: float, exponent: float) -> float:
    """Next beta if ``value`` grows like ``beta ** exponent`` near ``beta``."""
    return beta * (target / value) ** (1.0 / exponent)


def _exponent(history, fallback: float) -> float:
    """Local exponent of value(beta) from the last two points of ``history``, within [0.1, 3]."""
    if len(history) < 2:
        return fallback
    (b0, m0), (b1, m1) = history[-2], history[-1]
    if not (b0 > 0 and b1 > 0 and m0 > 0 and m1 > 0) or abs(np.log(b1 / b0)) < 1e-3:
        return fallback
    p = (np.log(m1) - np.log(m0)) / (np.log(b1) - np.log(b0))
    return float(np.clip(p, 0.1, 3.0)) if np.isfinite(p) else fallback


def match_mrms(
    mesh: Mesh,
    method: Literal["uniform", "roughness"],
    *,
    jnd_options: NoiseOptions,
    ratio: float = 0.95,
    n_samples: int = DEFAULT_SAMPLES,
    mrms_seed: int = 0,
    tolerance: float = 0.002,
    max_iterations: int = 12,
    profiler: Profiler | None = None,
    jnd_noise: NoiseResult | None = None,
    reference: MrmsReference | None = None,
    jnd_mrms: MrmsResult | None = None,
) -> MatchResult:
    """Fit ``beta`` of a ``uniform`` or ``roughness`` noise so that its MRMS is ``ratio`` times the JND noise's.

    All tries use the same signs and directions as the JND noise, the reference's one index
    (:class:`jnd.mrms.MrmsReference`) and, for a given number of samples, the same random numbers
    of the sampling; the noise's fields are computed once and only scaled by each try of ``beta``.

    1. *Coarse*: the one-sided RMS from the noisy surface to the original, relative to the
       diagonal, with ``n_samples / 8`` samples, brought within 1 % of the target by power-law
       secant steps (MRMS is close to ``c * beta ** p``: ``p`` near 1 for small noise, lower where
       spikes of a large noise face each other).
    2. *Fine*: the same side with ``n_samples``, times the ratio of the two sides of the last full
       MRMS (1 before the first), stepped the same way.  When it is within ``tolerance`` of the
       target, the other side (the original's samples to the noisy surface, which needs an index of
       the noisy mesh) completes the full MRMS (:meth:`jnd.mrms.MrmsReference.mrms`); if that is
       within ``tolerance`` too the fit is done, otherwise the ratio of the sides is updated and the
       fine stage goes on.  From the third fine try on, every try is a full MRMS (the other side may
       be the larger one, and the side towards the original can jump across the target where a face
       gains or loses a sample).  For noise the side towards the original is usually the larger one:
       two tries of it and one of the other side are usual.

    Parameters
    ----------
    mesh : Mesh
    method : ``"uniform"`` or ``"roughness"``
    jnd_options : NoiseOptions
        The JND noise to match (``method="jnd"``); its seed and direction are used for the matched noise too.
    ratio : float
        Target MRMS as a fraction of the JND noise's, in (0, 1].
    n_samples, mrms_seed : int
        MRMS sampling (:func:`jnd.mrms.mrms`).
    tolerance : float
        Relative tolerance on the target MRMS.
    max_iterations : int
        Most evaluations of each stage.
    profiler, jnd_noise, reference, jnd_mrms : optional
        Reuse an existing Profiler, JND noise, :class:`jnd.mrms.MrmsReference` or the JND noise's MRMS
        against it (the same for several methods).
    """
    if method not in ("uniform", "roughness"):
        raise ValueError(f"method={method!r}: MRMS matching applies to uniform or roughness noise")
    if jnd_options.method != "jnd":
        raise ValueError(f"jnd_options.method={jnd_options.method!r}: must be 'jnd'")
    if not (0.0 < ratio <= 1.0):
        raise ValueError(f"ratio={ratio!r}: must be in (0, 1]")
    if not (0.0 < tolerance < 0.5):
        raise ValueError(f"tolerance={tolerance!r}: must be in (0, 0.5)")
    max_iterations = checks.integer("max_iterations", max_iterations, lo=1)
    if profiler is None:
        profiler = Profiler(mesh)
    if jnd_noise is None:
        jnd_noise = add_noise(mesh, options=jnd_options, profiler=profiler)
    if reference is None:
        reference = MrmsReference(mesh, n_samples=n_samples, seed=mrms_seed)
    jnd_m = reference.mrms(jnd_noise.mesh) if jnd_mrms is None else jnd_mrms
    target = ratio * jnd_m.mrms
    if not target > 0:
        raise ValueError(f"{mesh.source}: the JND noise at level {jnd_options.level:g} has zero MRMS; nothing to match")
    fields = _NoiseFields.of(mesh, NoiseOptions(method=method, level=1.0, direction=jnd_options.direction,
                                                seed=jnd_options.seed), profiler)

    def candidate(beta: float) -> Mesh:
        return Mesh(fields.vertices(beta), mesh.faces, mesh.source)

    # Start from the beta that gives the same RMS displacement per vertex as the JND noise.
    rms_unit = float(np.sqrt(np.mean(fields.result(1.0).magnitude ** 2)))
    rms_jnd = float(np.sqrt(np.mean(jnd_noise.magnitude ** 2)))
    if not rms_unit > 0:
        raise ValueError(f"{mesh.source}: the {method} modulation is zero everywhere; it cannot be scaled")
    beta = ratio * rms_jnd / rms_unit
    # 1. Coarse stage on the one side that needs no index of the noisy mesh.
    coarse = MrmsReference(mesh, n_samples=max(1000, reference.n_samples // COARSE_FRACTION), seed=reference.seed,
                           index=reference.index)
    coarse_history: list[tuple[float, float]] = []
    exponent = 1.0
    for _ in range(max_iterations):
        mesh_b = candidate(beta)
        value = coarse.one_sided_to_reference(mesh_b).rms / reference.diagonal(mesh_b)
        coarse_history.append((beta, value))
        exponent = _exponent(coarse_history, exponent)
        if abs(value - target) <= COARSE_TOLERANCE * target or not value > 0:
            break
        beta = _power_step(beta, value, target, exponent)
    # 2. Fine stage: the same side at the full samples, the full MRMS once that side is on target (and at
    # every try after the second: the other side may be the larger one, or the side towards the original
    # may step across the target where a face gains or loses a sample).
    history: list[tuple[float, float, float | None]] = []  # (beta, MRMS or its estimate, side ratio used or None)
    side_ratio = 1.0  # MRMS / (side towards the original), from the last full MRMS
    result = None
    for it in range(1, max_iterations + 1):
        tried, mesh_b = beta, candidate(beta)
        ba = reference.one_sided_to_reference(mesh_b)
        value = ba.rms / reference.diagonal(mesh_b)
        estimate, kind = value * side_ratio, side_ratio
        if it > FINE_ONE_SIDED or abs(estimate - target) <= tolerance * target or not value > 0:
            result = reference.mrms(mesh_b, to_reference=ba)
            if abs(result.mrms - target) <= tolerance * target or not value > 0:
                break
            side_ratio = result.mrms / value
            estimate, kind = result.mrms, None
        history.append((beta, estimate, kind))
        # The secant (of two tries of the same kind) once its two points are far enough apart to be above
        # the sampling noise.
        same = [(b, m) for b, m, k in history if k == kind]
        if len(same) >= 2 and abs(np.log(same[-1][0] / same[-2][0])) > 0.02:
            exponent = _exponent(same, exponent)
        beta = _power_step(beta, estimate, target, exponent)
        result = None
    if result is None:  # out of iterations: the full MRMS of the last try
        result = reference.mrms(mesh_b, to_reference=ba)
    noise = fields.result(tried)
    converged = abs(result.mrms - target) <= tolerance * target
    return MatchResult(noise=noise, mrms=result, jnd_noise=jnd_noise, jnd_mrms=jnd_m, target=target, iterations=it,
                       converged=bool(converged))
