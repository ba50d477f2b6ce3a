"""The perceptual model of the paper (§3.3, §4.2.3): CSF (Eq. 6), masking (Eq. 7), threshold (Eq. 8)
and the psychometric function (Eq. 11), with the paper's fitted parameters as defaults.

This is the one home of these formulas.  The JND search kernel compiles the ``*_formula`` functions
below with numba, and the analysis fits call them on arrays; both therefore use the same code.
The formula functions take plain numbers (scalars or arrays) so that numba can compile them;
the dataclass methods are the readable entry points.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

import checks


# --------------------------------------------------------------------------- formulas (numba-compilable)


def csf_formula(f_cpd, a, f0, p):
    """Eq. (6), Mannos & Sakrison: ``csf(f) = (1 - a + f/f0) * exp(-f**p)`` (sensitivity = 1/threshold)."""
    return (1.0 - a + f_cpd / f0) * np.exp(-(f_cpd**p))


def masking_formula(c_norm, k1, k2, s, b):
    """Eq. (7), Daly: ``masking(c~) = (1 + (k1 * (k2 * c~)**s)**b)**(1/b)``; ``c~`` is CSF-normalised contrast."""
    return masking_of_power((k2 * c_norm) ** s, k1, b)


def masking_of_power(x_s, k1, b):
    """Eq. (7) from its inner power ``x_s = (k2 * c~)**s``: ``(1 + (k1 * x_s)**b)**(1/b)`` (the compiled kernel
    computes ``x_s`` without a power at ``s = 1``, :func:`jnd.kernel._masking`)."""
    return (1.0 + (k1 * x_s) ** b) ** (1.0 / b)


def threshold_formula(contrast, f_cpd, a, f0, p, k1, k2, s, b):
    """Eq. (8): ``T = masking(c * csf(f)) / csf(f)``, the contrast change needed to see a difference."""
    sensitivity = csf_formula(f_cpd, a, f0, p)
    return masking_formula(contrast * sensitivity, k1, k2, s, b) / sensitivity


def detection_probability_formula(delta_c, threshold, beta):
    """Eq. (11): ``p = 1 - exp(-(delta_c / T)**beta)``."""
    return 1.0 - np.exp(-((delta_c / threshold) ** beta))


# --------------------------------------------------------------------------- parameters


def _check_positive(owner: str, name: str, value: float) -> float:
    """A model parameter: a finite number > 0 (the message shows it as a float: ``csf.f0=-1.0``)."""
    return checks.number(f"{owner}.{name}", checks.real(f"{owner}.{name}", value), lo=0, lo_open=True)


@dataclass(frozen=True)
class CSF:
    """Mannos-Sakrison CSF (Eq. 6).  Defaults: the paper's fit, a = -15.13, f0 = 0.0096, p = 0.64."""

    a: float = -15.13
    f0: float = 0.0096
    p: float = 0.64

    def __post_init__(self) -> None:
        a = float(self.a)
        if not np.isfinite(a) or a >= 1.0:
            raise ValueError(f"csf.a={self.a!r}: must be finite and < 1 (so that csf(0) = 1 - a > 0)")
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "f0", _check_positive("csf", "f0", self.f0))
        object.__setattr__(self, "p", _check_positive("csf", "p", self.p))

    def __call__(self, f_cpd) -> np.ndarray:
        """Sensitivity (1 / threshold contrast) at ``f_cpd`` cycles per degree."""
        return csf_formula(np.asarray(f_cpd, dtype=np.float64), self.a, self.f0, self.p)

    def peak_cpd(self) -> float:
        """Frequency of maximal sensitivity, cpd (the root of d csf / df, found numerically)."""
        from scipy.optimize import minimize_scalar

        res = minimize_scalar(lambda lf: -self(np.exp(lf)), bounds=(np.log(1e-3), np.log(100.0)), method="bounded",
                              options={"xatol": 1e-10})
        return float(np.exp(res.x))


@dataclass(frozen=True)
class Masking:
    """Daly's masking (Eq. 7).  Defaults: the paper's fit, k1 = 0.0078, k2 = 88.29, s = 1.00, b = 4.207.

    With ``s = 1`` only the product ``k1 * k2`` changes the curve (see :attr:`gain`).
    """

    k1: float = 0.0078
    k2: float = 88.29
    s: float = 1.00
    b: float = 4.207

    def __post_init__(self) -> None:
        for name in ("k1", "k2", "s", "b"):
            object.__setattr__(self, name, _check_positive("masking", name, getattr(self, name)))

    def __call__(self, c_norm) -> np.ndarray:
        """Threshold elevation (>= 1; 1 means no masking) at CSF-normalised mask contrast ``c_norm`` (>= 0)."""
        return masking_formula(np.asarray(c_norm, dtype=np.float64), self.k1, self.k2, self.s, self.b)

    @property
    def gain(self) -> float:
        """``k1 * k2**s``: the curve is ``(1 + (gain * c~**s)**b)**(1/b)``, so only this product is identifiable."""
        return self.k1 * self.k2**self.s


@dataclass(frozen=True)
class Psychometric:
    """Eq. (11) with slope ``beta``; the paper fits 3.6 (its C++ code uses 3.5)."""

    beta: float = 3.6

    def __post_init__(self) -> None:
        object.__setattr__(self, "beta", _check_positive("psychometric", "beta", self.beta))

    def __call__(self, delta_c, threshold) -> np.ndarray:
        return detection_probability_formula(
            np.asarray(delta_c, dtype=np.float64), np.asarray(threshold, dtype=np.float64), self.beta
        )

    def ratio_at(self, probability: float) -> float:
        """``delta_c / T`` at which the detection probability equals ``probability``: ``(-ln(1-p))**(1/beta)``."""
        if not (0.0 < probability < 1.0):
            raise ValueError(f"probability={probability!r}: must be in (0, 1)")
        return float((-np.log1p(-probability)) ** (1.0 / self.beta))


@dataclass(frozen=True)
class PerceptualModel:
    """CSF, masking and psychometric slope together: what ``params.toml`` holds."""

    csf: CSF = field(default_factory=CSF)
    masking: Masking = field(default_factory=Masking)
    psychometric: Psychometric = field(default_factory=Psychometric)

    def replace(self, **changes) -> "PerceptualModel":
        return dataclasses.replace(self, **changes)

    def threshold(self, contrast, f_cpd) -> np.ndarray:
        """Eq. (8) for initial contrast ``contrast`` (Michelson) at frequency ``f_cpd``."""
        c = self.csf
        m = self.masking
        return threshold_formula(np.asarray(contrast, dtype=np.float64), np.asarray(f_cpd, dtype=np.float64),
                                 c.a, c.f0, c.p, m.k1, m.k2, m.s, m.b)

    def as_tuple(self) -> tuple[float, ...]:
        """``(a, f0, p, k1, k2, s, b, beta)``: the order the search kernel takes them in."""
        c, m = self.csf, self.masking
        return (c.a, c.f0, c.p, m.k1, m.k2, m.s, m.b, self.psychometric.beta)

    def to_dict(self) -> dict:
        return {
            "csf": dataclasses.asdict(self.csf),
            "masking": dataclasses.asdict(self.masking),
            "psychometric": dataclasses.asdict(self.psychometric),
        }
