"""The CSF and masking fits of many simulated experiments at once (Levenberg-Marquardt over arrays).

A bootstrap replicate is fitted by the same estimator as the data (:func:`analysis.csf_fit.fit_csf`,
:func:`analysis.masking_fit.fit_masking`: weighted least squares in log10 units, in the same
log-parameters and search box), but one ``scipy.optimize.least_squares`` call with a numerical
Jacobian costs 20-60 ms, which hundreds of replicates times a hundred coverage panels cannot afford.
Here every replicate takes its Levenberg-Marquardt step together (analytic Jacobians of Eqs. 6 and
7, 3 x 3 normal equations solved as one stacked array, steps projected onto the search box), each
from the data's fit.  A replicate that has not converged after :data:`MAX_ITER` steps is refitted by
the scalar function (the callers do that); elsewhere the two reach the same optimum (fitted curves
within 1e-5, where scipy stops at its ``ftol``; the cost never higher; tested).
"""

from __future__ import annotations

import numpy as np

from jnd.perception import CSF, Masking

from .csf_fit import BOUNDS as CSF_BOUNDS
from .csf_fit import weights
from .masking_fit import BOUNDS as MASKING_BOUNDS

LN10 = np.log(10.0)
MAX_ITER = 200


def _lm(residual_jac, theta0: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, tol: float = 1e-12):
    """Batched Levenberg-Marquardt with box bounds (projected steps).

    ``residual_jac(theta (R, P)) -> (r (R, K), J (R, K, P))``.  Returns ``theta (R, P)`` and a
    (R,) bool of converged replicates (relative cost change and step below ``tol``-ish limits).
    """
    theta = np.clip(np.array(theta0, dtype=np.float64), lo, hi)
    n_rep, n_par = theta.shape
    lam = np.full(n_rep, 1e-3)
    r, jac = residual_jac(theta)
    cost = 0.5 * np.sum(r**2, axis=1)
    done = np.zeros(n_rep, dtype=bool)
    eye = np.eye(n_par)
    for _ in range(MAX_ITER):
        jtj = np.einsum("rkp,rkq->rpq", jac, jac)
        jtr = np.einsum("rkp,rk->rp", jac, r)
        diag = np.einsum("rpp->rp", jtj)
        a = jtj + lam[:, None, None] * (eye[None] * np.maximum(diag, 1e-12)[:, :, None])
        # Active set: a parameter on the box that the gradient pushes outwards is held there.
        held = ((theta <= lo + 1e-12) & (jtr > 0)) | ((theta >= hi - 1e-12) & (jtr < 0))
        free = ~held
        a = a * (free[:, :, None] & free[:, None, :]) + eye[None] * held[:, :, None]
        rhs = np.where(held, 0.0, jtr)
        try:
            step = -np.linalg.solve(a, rhs[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:  # pragma: no cover (damping keeps a positive definite)
            break
        trial = np.clip(theta + step, lo, hi)
        r_new, jac_new = residual_jac(trial)
        cost_new = 0.5 * np.sum(r_new**2, axis=1)
        better = (cost_new < cost) & ~done & np.isfinite(cost_new)
        moved = np.max(np.abs(trial - theta), axis=1)
        small = (np.abs(cost - cost_new) <= tol * np.maximum(cost, 1e-300)) | (moved <= 1e-10)
        done |= better & small
        done |= ~better & (moved <= 1e-10)
        theta = np.where(better[:, None], trial, theta)
        r = np.where(better[:, None], r_new, r)
        jac = np.where(better[:, None, None], jac_new, jac)
        cost = np.where(better, cost_new, cost)
        lam = np.where(better, np.maximum(lam / 3.0, 1e-12), np.minimum(lam * 4.0, 1e12))
        if done.all():
            break
    return theta, done


def csf_residual_jac(frequency_cpd, log10_sensitivity, w):
    """The CSF fit's weighted residual and analytic Jacobian, ``theta (R, 3) -> (r (R, K), J (R, K, 3))``.

    ``theta`` = ``ln(1 - a), ln f0, ln p`` (:mod:`analysis.csf_fit`); ``frequency_cpd`` (K,) or (R, K);
    ``log10_sensitivity`` and ``w`` (R, K) (``w = 1``, ``y = 0``: the Jacobian is the gradient of
    ``log10 csf``).
    """
    f = np.asarray(frequency_cpd, dtype=np.float64)
    ln_f = np.log(f)

    def residual_jac(theta):
        big_a, f0, p = np.exp(theta[:, 0:1]), np.exp(theta[:, 1:2]), np.exp(theta[:, 2:3])
        lin = big_a + f / f0
        fp = f**p
        r = w * (np.log10(lin) - fp / LN10 - log10_sensitivity)
        jac = np.stack(np.broadcast_arrays(big_a / lin, -(f / f0) / lin, -fp * ln_f * p), axis=2) / LN10
        return r, w[:, :, None] * jac

    return residual_jac


def masking_residual_jac(mask_norm, log10_threshold_norm, w):
    """The masking fit's weighted residual and analytic Jacobian, ``theta (R, 3) -> (r (R, K), J (R, K, 3))``.

    ``theta`` = ``ln g, ln s, ln b`` (:mod:`analysis.masking_fit`); ``mask_norm``, ``log10_threshold_norm``
    and ``w`` (R, K).
    """
    ln_c = np.log(np.asarray(mask_norm, dtype=np.float64))

    def residual_jac(theta):
        ln_g, s, b = theta[:, 0:1], np.exp(theta[:, 1:2]), np.exp(theta[:, 2:3])
        z = ln_g + s * ln_c  # ln(g c^s)
        bz = b * z
        soft = np.logaddexp(0.0, bz)  # ln(1 + (g c^s)^b)
        sig = np.exp(bz - soft)  # u / (1 + u)
        r = w * (soft / (b * LN10) - log10_threshold_norm)
        jac = np.stack([sig, sig * s * ln_c, sig * z - soft / b], axis=2) / LN10
        return r, w[:, :, None] * jac

    return residual_jac


def fit_csf_replicates(frequency_cpd, log10_sensitivity, se, *, start: CSF):
    """:func:`analysis.csf_fit.fit_csf` (one start: ``start``) of every row of ``log10_sensitivity``.

    Parameters
    ----------
    frequency_cpd : (K,) float, cycles per degree
    log10_sensitivity, se : (R, K) float
    start : CSF

    Returns
    -------
    params : (R, 3) float64
        ``a, f0, p``.
    ok : (R,) bool
        Converged (possibly onto the search box, as the scalar fit can); False: refit with the scalar function.
    """
    f = np.asarray(frequency_cpd, dtype=np.float64)
    y = np.asarray(log10_sensitivity, dtype=np.float64)
    w = np.stack([weights(row, f.size) for row in np.asarray(se, dtype=np.float64)])

    residual_jac = csf_residual_jac(f, y, w)
    s0 = np.array([np.log(1.0 - start.a), np.log(start.f0), np.log(start.p)])
    theta, done = _lm(residual_jac, np.tile(s0, (y.shape[0], 1)), *CSF_BOUNDS)
    params = np.stack([1.0 - np.exp(theta[:, 0]), np.exp(theta[:, 1]), np.exp(theta[:, 2])], axis=1)
    return params, done & np.all(np.isfinite(y), axis=1)


def fit_masking_replicates(mask_norm, log10_threshold_norm, se, *, start: Masking):
    """:func:`analysis.masking_fit.fit_masking` (one start: ``start``) of every row.

    Parameters
    ----------
    mask_norm, log10_threshold_norm, se : (R, K) float
        One replicate's normalised points per row (the mask contrasts are normalised by each
        replicate's own CSF, so they differ between rows).
    start : Masking

    Returns
    -------
    params : (R, 3) float64
        ``gain, s, b``.
    ok : (R,) bool
    """
    c = np.asarray(mask_norm, dtype=np.float64)
    y = np.asarray(log10_threshold_norm, dtype=np.float64)
    w = np.stack([weights(row, c.shape[1]) for row in np.asarray(se, dtype=np.float64)])
    residual_jac = masking_residual_jac(c, y, w)
    s0 = np.log([start.gain, start.s, start.b])
    theta, done = _lm(residual_jac, np.tile(s0, (y.shape[0], 1)), *MASKING_BOUNDS)
    return np.exp(theta), done & np.all(np.isfinite(y) & np.isfinite(c), axis=1)
