"""Linear luminance to display codes: a gamma value or a measured calibration, quantisation and dithering.

The renderer computes a *linear* luminance ``L`` in ``[0, 1]`` per pixel (Eq. 1, plus the optional
ambient and background levels) and the display must emit light proportional to it.  A transfer
says which luminance each code of an ``n``-bit channel emits, normalised so that code 0 is 0 and
the largest code ``N = 2**n - 1`` is 1:

- :class:`GammaTransfer`: ``luminance(code) = (code / N) ** gamma``; the continuous encoding is
  ``encoded = L ** (1 / gamma)``.
- :class:`Calibration`: measured luminance (cd/m2) at some or all codes, from a photometer, in the
  JSON format below; between measured codes the luminance is interpolated linearly in the code, and
  it is normalised *above black*: ``(Y(code) - Y(0)) / (Y(N) - Y(0))``.  So ``L = 0`` is the
  display's black and the luminance *above black* is proportional to ``L``; a physical Michelson
  contrast that counts the black level (``Y(0) > 0``) is lower than the commanded one by the factor
  ``(L1 + L2) / (L1 + L2 + 2 * Y(0) / (Y(N) - Y(0)))``.

Quantisation (:func:`encode_codes`, and the same arithmetic in ``shaders/encode.frag``).  Let
``c0`` be the largest code whose luminance is ``<= L`` and ``t = (L - lum(c0)) / (lum(c0+1) - lum(c0))``
the position of ``L`` between it and the next code, *in luminance*.

- Without dithering the code is the nearest one in the encoded value for a gamma transfer
  (``round(N * L**(1/gamma))``, the usual convention, so that ``code / N = L**(1/gamma)`` within
  half a step) and the nearest one in luminance (``c0 + (t >= 0.5)``) for a calibration.
- With dithering the code is ``c0 + (t > d)``, with ``d`` an ordered-dither threshold in ``(0, 1)``
  that varies from pixel to pixel over an 8x8 Bayer matrix (:func:`bayer_thresholds`,
  ``d = (B + 0.5) / 64``).  Over any 8x8 tile of a uniform face the fraction of pixels given
  ``c0 + 1`` is ``t`` to within 1/128, so the mean *luminance* (not the mean code) is ``L`` to
  within 1/128 of a step: sub-LSB luminance, with the dither in the luminance domain so that a
  non-linear transfer does not bias the mean.  The pattern is fixed in screen coordinates, so two
  identical stimuli side by side (offset by a multiple of 8 pixels) are dithered identically.

Calibration file (JSON, ``schema_version`` 1)::

    {
      "schema_version": 1,
      "format": "jndlab-display-calibration",
      "display": "Asus VS239, brightness 50",     (free text, optional)
      "bits": 8,                                   (bits per channel: 8 or 10)
      "codes": [0, 32, 64, 96, 128, 160, 192, 224, 255],   (optional; default every code 0..2**bits-1)
      "luminance_cd_m2": [0.3, 1.9, 8.1, 19.5, 36.0, 58.9, 88.1, 124.0, 166.2]
    }

The grey ramp is measured with R = G = B = code.  ``codes`` must be strictly increasing integers
starting at 0 and ending at ``2**bits - 1``; ``luminance_cd_m2`` must be finite and strictly
increasing (otherwise two codes would emit the same light and the inverse is not defined).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

CALIBRATION_FORMAT = "jndlab-display-calibration"
CALIBRATION_SCHEMA_VERSION = 1
SUPPORTED_BITS = (8, 10)


def max_code(bits: int) -> int:
    """Largest code of a ``bits``-bit channel (255 or 1023)."""
    if bits not in SUPPORTED_BITS:
        raise ValueError(f"bits={bits!r}: expected one of {SUPPORTED_BITS}")
    return (1 << bits) - 1


@dataclass(frozen=True)
class GammaTransfer:
    """A display with ``luminance = (code / N) ** gamma`` (``gamma = 1``: linear)."""

    gamma: float = 2.2

    kind = "gamma"

    def __post_init__(self) -> None:
        g = float(self.gamma)
        if not np.isfinite(g) or not (0.1 <= g <= 10.0):
            raise ValueError(f"gamma={self.gamma!r}: must be a finite number in [0.1, 10]")
        object.__setattr__(self, "gamma", g)

    def encode(self, luminance) -> np.ndarray:
        """Continuous encoded value in ``[0, 1]``: ``L ** (1 / gamma)`` (``L`` clipped to ``[0, 1]``)."""
        return np.clip(np.asarray(luminance, dtype=np.float64), 0.0, 1.0) ** (1.0 / self.gamma)

    def decode(self, encoded) -> np.ndarray:
        """Inverse of :meth:`encode`: linear luminance of a continuous encoded value, ``e ** gamma``."""
        return np.clip(np.asarray(encoded, dtype=np.float64), 0.0, 1.0) ** self.gamma

    def luminance_table(self, bits: int) -> np.ndarray:
        """Normalised luminance of every code, ``(2**bits,)`` float64."""
        n = max_code(bits)
        return (np.arange(n + 1) / n) ** self.gamma

    def to_dict(self) -> dict:
        return {"kind": self.kind, "gamma": self.gamma}


@dataclass(frozen=True, eq=False)
class Calibration:
    """A measured grey ramp (module docstring): the display's luminance at some or all codes.

    Attributes
    ----------
    bits : int
        Bits per channel the ramp was measured at (8 or 10); the renderer's output must use as many.
    codes : (k,) int64
        Measured codes, strictly increasing from 0 to ``2**bits - 1``.
    luminance_cd_m2 : (k,) float64, cd/m2
        Measured luminance at each code, strictly increasing.
    display : str
        Free-text description.
    """

    bits: int
    codes: np.ndarray
    luminance_cd_m2: np.ndarray
    display: str = ""

    kind = "calibration"

    def __post_init__(self) -> None:
        n = max_code(self.bits)
        codes = np.asarray(self.codes)
        lum = np.asarray(self.luminance_cd_m2, dtype=np.float64)
        if codes.ndim != 1 or codes.size < 2 or not np.all(np.isfinite(codes)) or np.any(codes != np.round(codes)):
            raise ValueError(f"codes={np.asarray(self.codes).tolist()!r}: must be at least two integer codes")
        codes = codes.astype(np.int64)
        if codes[0] != 0 or codes[-1] != n:
            raise ValueError(f"codes: must start at 0 and end at {n} (bits={self.bits}), got {codes[0]}..{codes[-1]}")
        if np.any(np.diff(codes) <= 0):
            i = int(np.flatnonzero(np.diff(codes) <= 0)[0]) + 1
            raise ValueError(f"codes[{i}]={int(codes[i])}: codes must be strictly increasing")
        if lum.shape != codes.shape:
            raise ValueError(f"luminance_cd_m2: has {lum.size} values for {codes.size} codes")
        if not np.all(np.isfinite(lum)) or np.any(lum < 0):
            raise ValueError("luminance_cd_m2: must be finite and >= 0 cd/m2")
        if np.any(np.diff(lum) <= 0):
            i = int(np.flatnonzero(np.diff(lum) <= 0)[0]) + 1
            raise ValueError(f"luminance_cd_m2[{i}]={float(lum[i])!r}: must be strictly increasing with the code "
                             f"(code {int(codes[i - 1])} gives {float(lum[i - 1])!r})")
        codes.setflags(write=False)
        lum.setflags(write=False)
        object.__setattr__(self, "codes", codes)
        object.__setattr__(self, "luminance_cd_m2", lum)

    @property
    def black_cd_m2(self) -> float:
        return float(self.luminance_cd_m2[0])

    @property
    def white_cd_m2(self) -> float:
        return float(self.luminance_cd_m2[-1])

    def luminance_table(self, bits: int | None = None) -> np.ndarray:
        """Normalised luminance above black of every code, ``(2**bits,)`` float64, from 0 to 1."""
        if bits is not None and bits != self.bits:
            raise ValueError(f"bits={bits!r}: this calibration was measured at {self.bits} bits per channel")
        all_codes = np.arange(max_code(self.bits) + 1)
        y = np.interp(all_codes, self.codes, self.luminance_cd_m2)
        return (y - y[0]) / (y[-1] - y[0])

    def encode(self, luminance) -> np.ndarray:
        """Continuous encoded value in ``[0, 1]``: the code (as a fraction of ``N``) whose interpolated luminance is ``L``."""
        table = self.luminance_table()
        n = table.size - 1
        return np.interp(np.clip(np.asarray(luminance, dtype=np.float64), 0.0, 1.0), table, np.arange(n + 1)) / n

    def decode(self, encoded) -> np.ndarray:
        """Inverse of :meth:`encode`: the interpolated luminance at a continuous code ``e * N``."""
        table = self.luminance_table()
        n = table.size - 1
        return np.interp(np.clip(np.asarray(encoded, dtype=np.float64), 0.0, 1.0) * n, np.arange(n + 1), table)

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "calibration") -> "Calibration":
        """Read the JSON object of the module docstring; errors name ``source`` and the field."""
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a JSON object")
        if data.get("format", CALIBRATION_FORMAT) != CALIBRATION_FORMAT:
            raise ValueError(f"{source}: format={data.get('format')!r}: expected {CALIBRATION_FORMAT!r}")
        version = data.get("schema_version")
        if version != CALIBRATION_SCHEMA_VERSION:
            raise ValueError(f"{source}: schema_version={version!r}: expected {CALIBRATION_SCHEMA_VERSION}")
        known = {"schema_version", "format", "display", "bits", "codes", "luminance_cd_m2"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{source}: unknown field {unknown[0]!r} (expected {', '.join(sorted(known))})")
        if "bits" not in data or "luminance_cd_m2" not in data:
            missing = "bits" if "bits" not in data else "luminance_cd_m2"
            raise ValueError(f"{source}: missing field {missing!r}")
        bits = data["bits"]
        if bits not in SUPPORTED_BITS or isinstance(bits, bool):
            raise ValueError(f"{source}: bits={bits!r}: expected one of {SUPPORTED_BITS}")
        try:
            lum = np.asarray(data["luminance_cd_m2"], dtype=np.float64)
            codes = np.asarray(data["codes"], dtype=np.float64) if "codes" in data else np.arange(max_code(bits) + 1)
        except (TypeError, ValueError):
            raise ValueError(f"{source}: codes and luminance_cd_m2 must be lists of numbers") from None
        if "codes" not in data and lum.size != max_code(bits) + 1:
            raise ValueError(f"{source}: luminance_cd_m2 has {lum.size} values; without 'codes' it needs one per code "
                             f"({max_code(bits) + 1})")
        try:
            return cls(bits=int(bits), codes=codes, luminance_cd_m2=lum, display=str(data.get("display", "")))
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None

    @classmethod
    def from_json(cls, text: str, *, source: str = "calibration") -> "Calibration":
        """Parse the JSON text of a calibration file (reading the file is the caller's job)."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
        return cls.from_dict(data, source=source)

    def to_dict(self) -> dict:
        return {
            "schema_version": CALIBRATION_SCHEMA_VERSION,
            "format": CALIBRATION_FORMAT,
            "display": self.display,
            "bits": self.bits,
            "codes": self.codes.tolist(),
            "luminance_cd_m2": self.luminance_cd_m2.tolist(),
        }


Transfer = GammaTransfer | Calibration


def bayer_matrix(size: int = 8) -> np.ndarray:
    """The ``size x size`` Bayer ordered-dither index matrix (values ``0 .. size**2 - 1``), int64."""
    if size < 1 or size & (size - 1):
        raise ValueError(f"size={size!r}: must be a power of two")
    m = np.zeros((1, 1), dtype=np.int64)
    while m.shape[0] < size:
        m = np.block([[4 * m, 4 * m + 2], [4 * m + 3, 4 * m + 1]])
    return m


def bayer_thresholds(size: int = 8) -> np.ndarray:
    """Dither thresholds ``(B + 0.5) / size**2`` in ``(0, 1)``, ``(size, size)`` float64, indexed ``[y % size, x % size]``."""
    return (bayer_matrix(size) + 0.5) / size**2


def encode_codes(luminance, transfer: Transfer, *, bits: int = 8, threshold=None) -> np.ndarray:
    """Quantise linear luminance to codes as the renderer's encode shader does (module docstring).

    Parameters
    ----------
    luminance : array_like of float
        Linear luminance, clipped to ``[0, 1]``.
    transfer : GammaTransfer or Calibration
    bits : int
        8 or 10.
    threshold : array_like of float in (0, 1), optional
        Per-element dither threshold (broadcast against ``luminance``); ``None``: no dithering.

    Returns
    -------
    ndarray of int64, codes in ``0 .. 2**bits - 1``
    """
    n = max_code(bits)
    lum = np.clip(np.asarray(luminance, dtype=np.float64), 0.0, 1.0)
    table = transfer.luminance_table(bits)
    if threshold is None and isinstance(transfer, GammaTransfer):
        return np.floor(n * transfer.encode(lum) + 0.5).astype(np.int64)
    c0 = np.clip(np.searchsorted(table, lum, side="right") - 1, 0, n - 1)
    l0, l1 = table[c0], table[c0 + 1]
    t = (lum - l0) / (l1 - l0)
    if threshold is None:
        return c0 + (t >= 0.5)
    return c0 + (t > np.asarray(threshold, dtype=np.float64))


def decode_codes(codes, transfer: Transfer, *, bits: int = 8) -> np.ndarray:
    """Normalised luminance the display emits for ``codes`` (float64, same shape)."""
    return transfer.luminance_table(bits)[np.asarray(codes, dtype=np.int64)]
