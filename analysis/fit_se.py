"""Standard errors of the fitted curves by the delta method, for many fits at once (the studentized intervals).

The CSF (Eq. 6) and masking (Eq. 7) fits are weighted least squares in log10 units over the
log-parameters ``theta`` of :mod:`analysis.csf_fit` (``ln(1 - a), ln f0, ln p``) and
:mod:`analysis.masking_fit` (``ln g, ln s, ln b`` with ``g = k1 k2^s``).  Their covariance is the
Gauss-Newton one, ``C = sigma^2 (J^T J)^+`` with ``J`` the weighted Jacobian at the optimum and
``sigma^2 = RSS / (K - P)`` (the residual variance: the weights come from standard errors that are
themselves estimated from a few sessions and participants, so their scale is not trusted); the
pseudo-inverse keeps a flat direction (a parameter the data do not determine) from blowing up the
others.  A derived quantity ``q(theta)`` (the sensitivity at a frequency, the peak, the gain, the
masking curve at a mask) then has ``se(ln q) = sqrt(grad^T C grad)``.

Used for the per-frequency gain intervals of the preliminary masking check
(:mod:`analysis.masking_frequencies`) and as the scale by which
:func:`analysis.intervals.studentized_interval` divides each replicate's error in the coverage
benchmark's comparison of interval methods.  Every function is vectorised over fits (rows).
"""

from __future__ import annotations

import numpy as np

from .batch_fit import csf_residual_jac, masking_residual_jac
from .csf_fit import weights

LN10 = np.log(10.0)


def covariance(residual_jac, theta: np.ndarray) -> np.ndarray:
    """Gauss-Newton covariance of ``theta`` ((R, P) -> (R, P, P)), scaled by the residual variance.

    ``residual_jac(theta) -> (r (R, K), J (R, K, P))`` is the fit's weighted residual and Jacobian.
    With ``K <= P`` (no residual degree of freedom) the variance scale is 1.
    """
    r, jac = residual_jac(np.asarray(theta, dtype=np.float64))
    k, p = r.shape[1], theta.shape[1]
    sigma2 = np.sum(r**2, axis=1) / (k - p) if k > p else np.ones(r.shape[0])
    jtj = np.einsum("rkp,rkq->rpq", jac, jac)
    with np.errstate(invalid="ignore", over="ignore"):
        inv = np.linalg.pinv(np.where(np.isfinite(jtj), jtj, 0.0), hermitian=True)
    return sigma2[:, None, None] * inv


def delta_se(grad: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``sqrt(grad^T C grad)`` per fit and quantity: grad (R, Q, P), cov (R, P, P) -> (R, Q)."""
    var = np.einsum("rqp,rpt,rqt->rq", grad, cov, grad)
    return np.sqrt(np.maximum(var, 0.0))


def csf_theta(params: np.ndarray) -> np.ndarray:
    """``(a, f0, p)`` rows -> the fit's coordinates ``ln(1 - a), ln f0, ln p`` ((R, 3))."""
    p = np.atleast_2d(np.asarray(params, dtype=np.float64))
    return np.stack([np.log(1.0 - p[:, 0]), np.log(p[:, 1]), np.log(p[:, 2])], axis=1)


def csf_log_grad(theta: np.ndarray, frequency_cpd) -> np.ndarray:
    """Gradient of ``ln csf(f)`` over ``theta`` ((R, 3), f (K,) or (R, K) -> (R, K, 3))."""
    f = np.broadcast_to(np.asarray(frequency_cpd, dtype=np.float64), (theta.shape[0], np.shape(frequency_cpd)[-1]))
    _, jac = csf_residual_jac(f, np.zeros_like(f), np.ones_like(f))(theta)
    return LN10 * jac


def csf_peak_log_grad(theta: np.ndarray, peak_cpd: np.ndarray) -> np.ndarray:
    """Gradient of ``ln f*`` over ``theta``, ``f*`` the peak of Eq. (6) ((R, 3), (R,) -> (R, 3)).

    Implicit function theorem on ``h(u) = d ln csf / d ln f = x / (A + x) - p f^p`` (``x = f / f0``,
    ``A = 1 - a``), which is 0 at the peak: ``d ln f* / d theta = -(dh/d theta) / (dh/du)``.
    """
    big_a, f0, p = np.exp(theta[:, 0]), np.exp(theta[:, 1]), np.exp(theta[:, 2])
    f = np.asarray(peak_cpd, dtype=np.float64)
    x = f / f0
    lin = big_a + x
    fp = f**p
    h_u = x * big_a / lin**2 - p**2 * fp
    h_theta = np.stack([-x * big_a / lin**2, -x * big_a / lin**2, -p * fp * (1.0 + p * np.log(f))], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -h_theta / h_u[:, None]


def masking_theta(params: np.ndarray) -> np.ndarray:
    """``(gain, s, b)`` rows -> the fit's coordinates ``ln g, ln s, ln b`` ((R, 3))."""
    return np.log(np.atleast_2d(np.asarray(params, dtype=np.float64)))


def masking_log_grad(theta: np.ndarray, mask_norm) -> np.ndarray:
    """Gradient of ``ln masking(c~)`` over ``theta`` ((R, 3), c~ (K,) -> (R, K, 3))."""
    c = np.broadcast_to(np.asarray(mask_norm, dtype=np.float64), (theta.shape[0], np.shape(mask_norm)[-1]))
    _, jac = masking_residual_jac(c, np.zeros_like(c), np.ones_like(c))(theta)
    return LN10 * jac


def csf_log_se(params, frequency_cpd, y, se, *, at_cpd, peak_cpd) -> dict:
    """SEs of ln csf at ``at_cpd``, of the peak's ln sensitivity and of ln f*, for every fit (row).

    Parameters
    ----------
    params : (R, 3) a, f0, p of each fit
    frequency_cpd : (K,) the fitted frequencies; y, se : (R, K) the fitted log10 sensitivities and their SEs
    at_cpd : (F,) frequencies of the reported sensitivities
    peak_cpd : (R,) each fit's peak frequency

    Returns
    -------
    dict of ``csf`` (R, F), ``peak_sensitivity`` (R,), ``peak_cpd`` (R,)
    """
    theta = csf_theta(params)
    w = np.stack([weights(row, np.size(frequency_cpd)) for row in np.atleast_2d(se)])
    f = np.broadcast_to(np.asarray(frequency_cpd, dtype=np.float64), w.shape)
    cov = covariance(csf_residual_jac(f, np.atleast_2d(y), w), theta)
    peak = np.asarray(peak_cpd, dtype=np.float64).reshape(-1)
    return {"csf": delta_se(csf_log_grad(theta, at_cpd), cov),
            "peak_sensitivity": delta_se(csf_log_grad(theta, peak[:, None]), cov)[:, 0],
            "peak_cpd": delta_se(csf_peak_log_grad(theta, peak)[:, None, :], cov)[:, 0]}


def masking_log_se(params, mask_norm, y, se, *, at_mask_norm) -> dict:
    """SEs of ln g and of ln masking at ``at_mask_norm`` for every fit (row).

    ``params`` (R, 3) gain, s, b; ``mask_norm``, ``y``, ``se`` (R, K) each fit's normalised points.
    Returns a dict of ``gain`` (R,) and ``points`` (R, M).
    """
    theta = masking_theta(params)
    c = np.atleast_2d(np.asarray(mask_norm, dtype=np.float64))
    w = np.stack([weights(row, c.shape[1]) for row in np.atleast_2d(se)])
    cov = covariance(masking_residual_jac(c, np.atleast_2d(y), w), theta)
    gain_grad = np.zeros((theta.shape[0], 1, 3))
    gain_grad[:, 0, 0] = 1.0
    return {"gain": delta_se(gain_grad, cov)[:, 0], "points": delta_se(masking_log_grad(theta, at_mask_norm), cov)}
