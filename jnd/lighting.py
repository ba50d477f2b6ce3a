"""Light directions: fixed in model space, fixed to the camera, or sampled per vertex (light-independent mode).

Every light here is a white directional light given as the unit vector *towards* the light,
in model coordinates (the ``l`` of Eq. 1).

Camera-relative lights (paper §5.2 uses a front and a top-left light fixed to the camera):

- ``front``: along the camera's backward axis, i.e. from the model towards the viewer;
- ``top-left``: ``(-1, 1, 1) / sqrt(3)`` in camera coordinates (x right, y up, z towards the viewer).

Light-independent mode (paper §4.4): the JND is the minimum over many light directions on the
half-sphere above the vertex.  The paper only says that sampling near the tangent plane suffices,
because the contrast changes slowly for lights near the normal (Eq. 3: ``tan(theta)``).  Our scheme,
deterministic so that results are reproducible (meshJND draws azimuths from an unseeded generator):

- the half-sphere is the one around the vertex normal ``n``;
- polar angles are fractions of ``alpha_bar = pi/2 - mean angle between n and the normals of the
  faces around the vertex`` (meshJND's scale: beyond it the light grazes, or goes below, the faces
  around the vertex, whose contrast is then no longer a property of the surface but of the shadow
  terminator).  The fractions form the *light band* ``(lo, hi)``, a setting
  (:data:`DEFAULT_LIGHT_BAND`, ``--light-band LO,HI`` on the command line);
- half of the ``N`` lights (rounded up) on the outer ring, polar angle ``hi * alpha_bar``, at
  evenly spaced azimuths: the contrast grows with the polar angle (Eq. 3, ``tan(theta)``), so the
  least tolerant light is almost always on that ring.  Where the visibility is a smooth function of
  the azimuth, its minimum over samples every ``2 pi / (N/2)`` converges quadratically in the
  spacing; but a face pair tilted further from the vertex normal than ``alpha_bar`` can be grazed by
  the ring's lights over a narrow range of azimuths (its faces barely lit, ``tan(theta)`` of its own
  frame without bound), and there the visibility has spikes narrower than any spacing used.  So the
  per-vertex minimum converges slowly for a few percent of the vertices, while the distribution
  hardly moves.  Measured on bimba.off against 4,096 lights: 92.8 % of the vertices within 10 % at
  64 lights, 95.6 % at 256, 97.2 % at 1,024 (the rest mostly higher, up to 28-67 times, some lower,
  where the 4,096 lights missed a spike that fewer lights hit); the median 2.0285e-4, 2.0153e-4,
  1.9951e-4 and 1.9821e-4 model units at 64, 256, 1,024 and 4,096 lights.  The same error shows as a
  dependence on the vertex numbering (the azimuth reference below rotates the ring);
- the other half on a Fibonacci spiral (golden-angle azimuths) over the band of polar angles
  ``lo * alpha_bar`` to ``hi * alpha_bar``, uniform in solid angle, for the vertices whose least
  tolerant light lies inside the band (strong masking);
- azimuths are measured from a reference direction intrinsic to the mesh (towards the vertex's
  lowest-index neighbour, projected on the tangent plane), so rotating the mesh rotates the lights
  with it;
- ``alpha_bar`` below ``pi/8`` (very sharp vertices) is raised to ``pi/8``: our choice, so that the
  lights of a sharp vertex do not collapse onto its normal (an earlier note said meshJND does this;
  its code has no such fallback).

The default band, ``(0.5, 0.85)``: its cap 0.85 is meshJND's (the authors' code draws polar angles in
``[0.80, 0.85] * alpha_bar``; the paper gives no number), and since the JND is decided on the outer
ring for almost every vertex, the lower edge only matters for strongly masked vertices, which a band
reaching down to 0.5 covers.  The README's light-band table shows how the median JND and the optimal
quantization move between ``(0.80, 0.85)``, the default and caps up to 0.95.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

import checks

from .display import Camera

#: Camera-space directions of the named camera-relative lights.
CAMERA_LIGHTS: Mapping[str, tuple[float, float, float]] = MappingProxyType({
    "front": (0.0, 0.0, 1.0),
    "top-left": (-1.0 / np.sqrt(3.0), 1.0 / np.sqrt(3.0), 1.0 / np.sqrt(3.0)),
})

#: Default number of lights in the light-independent mode.  ``tests/test_jnd_profile.py``
#: (``test_doubling_the_default_light_count...``) shows that doubling it changes the median JND by
#: less than 2 % (0.8 % on buste.off, 0.2 % on horse.ply).
DEFAULT_N_LIGHTS = 64
#: Band of polar angles, as fractions of ``alpha_bar``, that the independent lights cover (see above).
DEFAULT_LIGHT_BAND = (0.5, 0.85)
#: ``alpha_bar`` below this (radians) is replaced by it (our choice; see above).
MIN_ALPHA_BAR = np.pi / 8


def check_n_lights(n_lights, name: str = "n_lights") -> int:
    """The number of lights of the light-independent mode: a whole number >= 1 (never a bool)."""
    return checks.integer(name, n_lights, lo=1)


def check_light_band(band, name: str = "light_band") -> tuple[float, float]:
    """A light band ``(lo, hi)``: fractions of ``alpha_bar`` with ``0 <= lo <= hi <= 1`` and ``hi > 0``."""
    try:
        lo, hi = band
    except (TypeError, ValueError):
        raise checks.CheckError(f"{checks.describe(name, band)}: must be two numbers LO,HI (fractions of "
                                "alpha_bar, 0 <= LO <= HI <= 1)") from None
    lo = checks.number(name, lo, lo=0.0, hi=1.0)
    hi = checks.number(name, hi, lo=0.0, hi=1.0, lo_open=True)
    if lo > hi:
        raise checks.CheckError(f"{checks.describe(name, band)}: LO must not exceed HI (fractions of alpha_bar)")
    return float(lo), float(hi)


def parse_light_band(text: str) -> tuple[float, float]:
    """Parse ``--light-band LO,HI``."""
    parts = str(text).split(",")
    if len(parts) != 2:
        raise checks.CheckError(f"--light-band {text!r}: must be two numbers LO,HI (fractions of alpha_bar, "
                                "0 <= LO <= HI <= 1), e.g. 0.5,0.85")
    return check_light_band((checks.number("--light-band", parts[0]), checks.number("--light-band", parts[1])),
                            "--light-band")


def camera_light(name: str, camera: Camera) -> np.ndarray:
    """Model-space unit direction of the camera-relative light ``name`` (``front`` or ``top-left``)."""
    if name not in CAMERA_LIGHTS:
        raise ValueError(f"light={name!r}: expected one of {', '.join(CAMERA_LIGHTS)} or three numbers X,Y,Z")
    return camera.basis().T @ np.asarray(CAMERA_LIGHTS[name])


def model_light(direction) -> np.ndarray:
    """A fixed model-space light, normalised."""
    v = np.asarray(direction, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
        raise ValueError(f"light={np.asarray(direction).tolist()!r}: expected a non-zero direction of three finite numbers")
    return v / np.linalg.norm(v)


def parse_light(spec: str) -> str | np.ndarray:
    """Parse a CLI light spec: ``front``, ``top-left``, ``independent`` or ``X,Y,Z`` (model space)."""
    spec = spec.strip()
    if spec in CAMERA_LIGHTS or spec == "independent":
        return spec
    parts = spec.split(",")
    if len(parts) == 3:
        try:
            values = [float(p) for p in parts]
        except ValueError:
            values = None
        if values is not None:
            return model_light(values)  # its own message for a zero or non-finite direction
    raise ValueError(f"light={spec!r}: expected front, top-left, independent or three numbers X,Y,Z")


def resolve_light(spec, camera: Camera) -> np.ndarray:
    """Model-space unit light for ``spec``: a camera-relative name or a model-space vector."""
    if isinstance(spec, str):
        return camera_light(spec, camera)
    return model_light(spec)


@dataclass(frozen=True)
class IndependentLights:
    """The light-independent sampling pattern (see the module docstring).

    Attributes
    ----------
    polar_fraction : (N,) float64
        Polar angle of each light as a fraction of the vertex's ``alpha_bar``.
    azimuth_rad : (N,) float64
        Azimuth of each light from the vertex's reference tangent direction.
    """

    polar_fraction: np.ndarray
    azimuth_rad: np.ndarray

    @classmethod
    def spiral(cls, n_lights: int = DEFAULT_N_LIGHTS, band: tuple[float, float] = DEFAULT_LIGHT_BAND) -> "IndependentLights":
        """Half of the lights on the outer ring, the rest on a Fibonacci spiral over the band
        (``lo == hi``: every light on the ring's cone)."""
        n = check_n_lights(n_lights)
        lo, hi = check_light_band(band)
        n_ring = (n + 1) // 2
        n_spiral = n - n_ring
        ring_polar = np.full(n_ring, hi)
        ring_azimuth = 2.0 * np.pi * np.arange(n_ring) / n_ring
        # Spiral: uniform in solid angle over the band (cos of the polar angle evenly spaced, on a
        # reference alpha_bar of pi/2; the fraction is kept so the pattern is the same for every vertex).
        k = np.arange(n_spiral)
        cos_hi, cos_lo = np.cos(hi * np.pi / 2), np.cos(lo * np.pi / 2)
        cos_t = cos_lo - (k + 0.5) / max(n_spiral, 1) * (cos_lo - cos_hi)
        spiral_polar = np.arccos(cos_t) / (np.pi / 2)
        golden = np.pi * (3.0 - np.sqrt(5.0))
        spiral_azimuth = np.mod(k * golden + np.pi / max(n_ring, 1), 2 * np.pi)
        return cls(polar_fraction=np.concatenate([ring_polar, spiral_polar]),
                   azimuth_rad=np.concatenate([ring_azimuth, spiral_azimuth]))

    @property
    def n_lights(self) -> int:
        return int(self.polar_fraction.shape[0])


def tangent_frames(normals, reference) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal tangent axes ``(t1, t2)`` ((n, 3) each) with ``t1`` along ``reference`` projected on the tangent plane.

    Where the projection vanishes, any direction orthogonal to the normal is used.
    """
    n = np.asarray(normals, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    t1 = r - np.sum(r * n, axis=-1, keepdims=True) * n
    norm = np.linalg.norm(t1, axis=-1)
    bad = norm <= 1e-12 * np.maximum(np.linalg.norm(r, axis=-1), 1e-300)
    if np.any(bad):
        helper = np.where(np.abs(n[bad, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        t1[bad] = helper - np.sum(helper * n[bad], axis=-1, keepdims=True) * n[bad]
        norm[bad] = np.linalg.norm(t1[bad], axis=-1)
    t1 = t1 / norm[:, None]
    t2 = np.cross(n, t1)
    return t1, t2
