"""Vertex coordinate quantization and its optimal level (paper §6.2, Eqs. 18-19, Fig. 17).

Uniform quantization at ``n`` bits per coordinate over the bounding box: each coordinate axis
``a`` of the box ``[lo_a, hi_a]`` gets ``2**n`` evenly spaced levels *including both ends*,
``step_a = (hi_a - lo_a) / (2**n - 1)``, and every coordinate is rounded to the nearest level,
``x' = lo_a + round((x - lo_a) / step_a) * step_a``.  The largest error per coordinate is
``step_a / 2``.  (Each axis over its own extent, as most mesh coders do; an axis of zero extent is
left as it is.)  The box is that of the referenced vertices.

The optimal level is the lowest ``n`` whose score S (Eq. 19, :mod:`jnd.score`: each vertex's
displacement over its JND *in the direction of that displacement*) is below 1: the coarsest
quantization whose distortion stays below the visibility threshold on average.  The JND is computed
on the original mesh, light-independent by default (the conservative choice for a mesh viewed
interactively, where the light moves relative to the model; see :mod:`jnd.score`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .display import Camera, Display
from .lighting import DEFAULT_N_LIGHTS
from .mesh import Mesh
from .perception import PerceptualModel
from .profiler import Profiler
from .score import jnd_score

#: Quantization levels the CLI sweeps by default (bits per coordinate).
DEFAULT_BITS = tuple(range(6, 17))
#: Largest number of bits per coordinate accepted (float64 has a 52-bit mantissa).
MAX_BITS = 30


def _check_bits(bits) -> int:
    if isinstance(bits, bool) or int(bits) != bits or not (1 <= bits <= MAX_BITS):
        raise ValueError(f"bits={bits!r}: must be an integer in [1, {MAX_BITS}]")
    return int(bits)


def quantize_vertices(vertices, bits: int, *, bounds=None) -> np.ndarray:
    """Quantize coordinates to ``2**bits`` levels per axis over a box (see the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float64, model units
    bits : int
        Bits per coordinate.
    bounds : (2, 3) float64, optional
        ``[lo, hi]`` of the quantization box (default: the box of ``vertices``).

    Returns
    -------
    (n, 3) float64, model units
    """
    bits = _check_bits(bits)
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = (v.min(axis=0), v.max(axis=0)) if bounds is None else (np.asarray(bounds[0]), np.asarray(bounds[1]))
    extent = hi - lo
    step = np.where(extent > 0, extent / (2.0**bits - 1.0), 1.0)
    q = np.rint((v - lo) / step)
    out = lo + q * step
    return np.where(extent > 0, out, v)


def quantize(mesh: Mesh, bits: int) -> Mesh:
    """The mesh with its coordinates quantized at ``bits`` per coordinate over its bounding box."""
    return Mesh(quantize_vertices(mesh.vertices, bits, bounds=mesh.bounds()), mesh.faces,
                f"{mesh.source} quantized at {int(bits)} bpc")


@dataclass(frozen=True)
class QuantizationSweep:
    """S versus bits per coordinate.

    Attributes
    ----------
    bits : tuple of int
    scores : tuple of float
        S (Eq. 19) at each level.
    max_error : tuple of float, model units
        Largest vertex displacement at each level.
    optimal_bits : int or None
        The lowest level with S < 1; None if no level of the sweep has S < 1.
    monotone : bool
        Whether S decreases as the bits increase over the sweep.
    light : str or list
    seconds : float
    """

    bits: tuple
    scores: tuple
    max_error: tuple
    optimal_bits: int | None
    monotone: bool
    light: object
    seconds: float

    def to_dict(self) -> dict:
        return {
            "bits": list(self.bits),
            "scores": list(self.scores),
            "max_error": list(self.max_error),
            "optimal_bits": self.optimal_bits,
            "monotone": self.monotone,
            "light": self.light,
            "seconds": self.seconds,
        }


def quantization_sweep(
    mesh: Mesh,
    *,
    bits=DEFAULT_BITS,
    light="independent",
    n_lights: int = DEFAULT_N_LIGHTS,
    profiler: Profiler | None = None,
    display: Display | None = None,
    camera: Camera | None = None,
    model: PerceptualModel | None = None,
    upper_bound: float | None = None,
) -> QuantizationSweep:
    """S (Eq. 19) of the quantized mesh at each number of bits, and the optimal level.

    Parameters
    ----------
    mesh : Mesh
    bits : iterable of int
        Levels to evaluate (bits per coordinate).
    light, n_lights, upper_bound
        JND settings (:meth:`jnd.profiler.Profiler.thresholds`); light-independent by default.
    profiler : Profiler, optional
        The JND set-up of ``mesh``; built from ``display``, ``camera``, ``model`` if absent.

    Returns
    -------
    QuantizationSweep
    """
    levels = sorted({_check_bits(b) for b in bits})
    if not levels:
        raise ValueError("bits: give at least one level")
    start = time.perf_counter()
    if profiler is None:
        profiler = Profiler(mesh, display=display, camera=camera, model=model)
    scores = []
    errors = []
    for b in levels:
        q = quantize(mesh, b)
        disp = q.vertices - mesh.vertices
        res = jnd_score(profiler, disp, light=light, n_lights=n_lights, upper_bound=upper_bound)
        scores.append(res.score)
        errors.append(float(np.linalg.norm(disp, axis=1).max()))
    # The optimal level: the lowest n from which S stays below 1 for every finer level swept (the
    # same as the lowest with S < 1 when S falls monotonically, as it does on every test mesh).
    below = [b for k, b in enumerate(levels) if all(s < 1.0 for s in scores[k:])]
    monotone = bool(np.all(np.diff(scores) < 0)) if len(scores) > 1 else True
    return QuantizationSweep(
        bits=tuple(levels),
        scores=tuple(float(s) for s in scores),
        max_error=tuple(errors),
        optimal_bits=min(below) if below else None,
        monotone=monotone,
        light=light if isinstance(light, str) else [float(x) for x in np.ravel(light)],
        seconds=time.perf_counter() - start,
    )
