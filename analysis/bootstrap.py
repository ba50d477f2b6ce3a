"""The intervals of ``jndlab fit``: a parametric bootstrap of the whole experiment, with their Monte Carlo error.

Why parametric.  The experiment's error is QUEST's: each threshold rests on 20 well-placed trials,
and the slope's maximum-likelihood estimate is biased under that placement (+14 % in the demo's
panel).  Resampling sessions within participants (this module's predecessor) has two faults that
the coverage benchmark measured: with 4 sessions it underestimates the spread of a mean by a
factor ``sqrt(3/4)``, and it cannot resample the slope (a session drawn twice duplicates trials,
which worsens the slope's bias); the slope's own interval came from 20 simulated experiments,
whose 2.5 and 97.5 percentiles are little more than the extremes.

What is simulated (:func:`run`).  Every measured (non-dummy) staircase of the data folder, as it
was run (:class:`Design`: its QUEST prior, table, placement, hardware bounds, number of trials; its
achieved frequency and mask contrast), against the fitted model: the pooled CSF and masking fits
give each staircase's true threshold (Eq. 8), the slope and the false-alarm and lapse rates are
the fitted ones (:mod:`analysis.simulate`).  Each simulated experiment is analysed as the data
were: thresholds replayed (QUEST's mean), per participant and pooled means, the CSF fit, the
masking fit normalised by that replicate's own CSF, and the joint slope fit
(:func:`analysis.slope_fit.fit_slope_replicates`).

The slope is simulated at its bias-corrected value: a first pass of :data:`PILOT_FRACTION` of the
replicates at the ML slope estimates the bias ratio, the main pass runs at the corrected slope (the
other parameters' spread depends on the slope: at the biased one, thresholds look 14 % too precise).

Intervals (:mod:`analysis.intervals`, per quantity by :data:`INTERVAL_METHODS`).  For a positive
quantity ``q`` (a sensitivity, a gain, the slope) with estimate ``q_hat`` from the data and value
``q_sim`` in the simulated model, the replicates give ``D = ln q* - ln q_sim``, the distribution of
the estimation error in log units.  The basic interval ``q_hat exp(-D_975) .. q_hat exp(-D_025)``
corrects for bias (the CSF, the slope); the percentile interval ``q_hat exp(D_025) .. q_hat exp(D_975)``
keeps the skew of replicates that pile up against a bound of their range (the masking fit, the CSF's
peak frequency).  The slope's reported value is also bias-corrected, ``q_hat * exp(-mean D)``; the
other estimates are the fits.  Each bound's Monte Carlo error is that of the order statistic it is
read from.  Each replicate also carries the delta-method SEs of its fit (:mod:`analysis.fit_se`), with
which the coverage benchmark measures the studentized (bootstrap-t) interval beside the two.

What it does not cover.  The simulated observers share the pooled curves: the intervals are for
the curves of these participants, measured with this design, not for a population of observers
(with 5 participants a population interval needs a between-participant model).  A replicate whose
fit fails is counted and left out.  The calibration of these intervals is measured, not assumed:
``make coverage`` (``benchmarks/bench_coverage.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from jnd.perception import CSF, Masking, PerceptualModel, csf_formula, masking_formula
from quest import QuestParams

from .batch_fit import fit_csf_replicates, fit_masking_replicates
from .csf_fit import fit_csf
from .fit_se import csf_log_se, masking_log_se
from .intervals import basic_interval, percentile_interval
from .logs import Folder
from .masking_fit import fit_masking
from .simulate import simulate_staircases
from .slope_fit import fit_slope_replicates
from .thresholds import QUEST_KEYS, all_thresholds

#: Share of the replicates run first, at the ML slope, to estimate its bias (module docstring).
PILOT_FRACTION = 0.25
#: Frequencies (cpd) and normalised mask contrasts of the pointwise bands in the plots.
BAND_FREQUENCIES_CPD = np.geomspace(1.0, 20.0, 41)
BAND_MASK_NORM = np.geomspace(0.3, 6.0, 41)
#: Which interval each reported quantity gets (:mod:`analysis.intervals`), chosen by ``make coverage``
#: (benchmarks/bench_coverage.py, which measures every method on the same replicates): the basic interval for the
#: CSF's sensitivities and the slope, whose errors in log units are close to a shift (the slope's ML bias, +14 %,
#: is what the basic interval corrects); the percentile interval for the masking fit and the CSF's peak
#: frequency, whose replicates pile up against a bound of their range (Eq. 7 >= 1; a peak on a flat CSF)
#: with a tail away from it, which the basic interval mirrors away from the truth.
INTERVAL_METHODS = {**dict.fromkeys(["csf_sensitivity", "csf_peak_sensitivity", "csf_a", "csf_f0", "csf_p", "beta",
                                     "csf_band"], "basic"),
                    **dict.fromkeys(["csf_peak_cpd", "masking_gain", "masking_s", "masking_b",
                                     "masking_threshold_norm", "masking_band"], "percentile")}
#: Stand-in CSF parameters (a, f0, p) for the rows of failed fits, whose SEs are then set to NaN.
CSF_SAFE = np.array([CSF().a, CSF().f0, CSF().p])
#: Normalised mask contrasts at which the masking curve's intervals are reported: the paper's 7 (§3.3.2).
MASK_NORM_POINTS = np.geomspace(0.6, 4.0, 7)


# ----------------------------------------------------------------------------- the design


@dataclass(frozen=True, eq=False)
class Design:
    """Every measured Yes/No staircase of a data folder, as it was run (one entry per staircase).

    Attributes
    ----------
    participant, session, task, condition : (S,) object arrays of str
    frequency_cpd : (S,) float64, cycles per degree
        Achieved frequency, the mean over the staircase's trials (as :mod:`analysis.thresholds`).
    mask_contrast : (S,) float64, Michelson
        Achieved mask contrast (masking); NaN for csf.
    params : tuple of quest.QuestParams
        The staircase's QUEST: the sidecar's parameters, the condition's ``t_guess`` and hardware
        bounds (the condition's ``max_contrast``, which a session may have lowered for an unreachable
        masking increment).
    n_trials : (S,) int64
    methods : tuple of str
        Placement rule.
    group : (S,) int64
        Threshold group of the joint slope fit: participant x task x condition.
    """

    participant: np.ndarray
    session: np.ndarray
    task: np.ndarray
    condition: np.ndarray
    frequency_cpd: np.ndarray
    mask_contrast: np.ndarray
    params: tuple
    n_trials: np.ndarray
    methods: tuple
    group: np.ndarray

    @property
    def size(self) -> int:
        return int(self.task.size)


def design_of(folder: Folder, thresholds: pd.DataFrame | None = None) -> Design:
    """The :class:`Design` of the csf and masking logs of ``folder`` (dummy conditions left out).

    ``thresholds``: :func:`analysis.thresholds.all_thresholds` of the folder, if already computed
    (its achieved frequencies, mask contrasts and trial counts are used).
    """
    if thresholds is None:
        thresholds = all_thresholds(folder.logs)
    by_session = {key: rows.set_index("condition") for key, rows in
                  thresholds.groupby(["participant", "session", "task"], sort=False)}
    rows = []
    for log in folder.logs:
        if log.task not in ("csf", "masking"):
            continue
        q = log.sidecar.get("quest", {})
        table = by_session.get((log.participant, log.session, log.task))
        if table is None:
            continue
        for cond in log.sidecar.get("conditions", []):
            if cond.get("dummy", False) or cond["id"] not in table.index or table.loc[cond["id"], "dummy"]:
                continue
            top = cond.get("max_contrast")
            params = QuestParams(float(cond["t_guess"]), float(q["t_guess_sd"]),
                                 **{k: q[k] for k in QUEST_KEYS if q.get(k) is not None},
                                 min_intensity=q.get("min_intensity"),
                                 max_intensity=math.log10(float(top)) if top else q.get("max_intensity"))
            row = table.loc[cond["id"]]
            rows.append((log.participant, log.session, log.task, cond["id"], float(row["frequency_cpd"]),
                         float(row["mask_contrast"]), params, int(row["n_trials"]), str(q.get("method", "quantile"))))
    if not rows:
        raise ValueError("design_of: no measured csf or masking staircase in the folder")
    part, ses, task, cond, freq, mask, params, n, methods = zip(*rows)
    keys = pd.Series([f"{p}|{t}|{c}" for p, t, c in zip(part, task, cond)])
    group, _ = pd.factorize(keys)
    obj = lambda v: np.array(v, dtype=object)  # noqa: E731
    return Design(obj(part), obj(ses), obj(task), obj(cond), np.array(freq), np.array(mask), tuple(params),
                  np.array(n, dtype=np.int64), tuple(methods), np.asarray(group, dtype=np.int64))


def true_log10_thresholds(design: Design, model: PerceptualModel) -> np.ndarray:
    """log10 of Eq. (8)'s ``T`` of every staircase under ``model`` (no mask for csf) ((S,) float64)."""
    mask = np.where(design.task == "masking", design.mask_contrast, 0.0)
    return np.log10(model.threshold(mask, design.frequency_cpd))


# ----------------------------------------------------------------------------- analysing many experiments


def _group_stats(values: np.ndarray, codes: np.ndarray, n_codes: int):
    """Mean, sample SD (NaN for one value) and count of ``values`` (R, S) per code ((R, K), (R, K), (K,))."""
    count = np.bincount(codes, minlength=n_codes).astype(float)
    one_hot = np.zeros((codes.size, n_codes))
    one_hot[np.arange(codes.size), codes] = 1.0
    mean = values @ one_hot / count
    sq = (values - mean[:, codes]) ** 2 @ one_hot
    with np.errstate(invalid="ignore", divide="ignore"):
        sd = np.sqrt(sq / (count - 1.0))
    sd[:, count < 2] = np.nan
    return mean, sd, count


@dataclass(frozen=True, eq=False)
class _Pooling:
    """Index arrays of the two-level means of :mod:`analysis.csf_fit` / :mod:`analysis.masking_fit`.

    Staircases -> participant x condition (over sessions) -> condition (over participants).
    """

    members: np.ndarray  # staircase indices of the task
    inner: np.ndarray  # (len(members),) participant x condition code
    n_inner: int
    outer: np.ndarray  # (n_inner,) condition code
    n_outer: int

    @classmethod
    def of(cls, design: Design, task: str) -> "_Pooling":
        members = np.flatnonzero(design.task == task)
        pc = pd.Series([f"{p}|{c}" for p, c in zip(design.participant[members], design.condition[members])])
        inner, inner_keys = pd.factorize(pc, sort=True)
        outer, _ = pd.factorize(pd.Series([k.split("|", 1)[1] for k in inner_keys]), sort=True)
        return cls(members, np.asarray(inner), len(inner_keys), np.asarray(outer), int(outer.max()) + 1)

    def pool(self, values: np.ndarray, quest_sd: np.ndarray):
        """Pooled means and SEs ((R, C) each) of per-staircase ``values`` (R, len(members)).

        The rule of :func:`analysis.csf_fit.csf_points` and :func:`~analysis.csf_fit.pooled_points`: the
        SE of a mean over sessions is ``sd / sqrt(n)``, or QUEST's posterior SD for one session; over
        participants, ``sd / sqrt(n)``, or the mean within-participant SE for one participant.
        """
        m1, sd1, n1 = _group_stats(values, self.inner, self.n_inner)
        q1, _, _ = _group_stats(quest_sd, self.inner, self.n_inner)
        se1 = np.where(n1 > 1, sd1 / np.sqrt(n1), q1)
        m2, sd2, n2 = _group_stats(m1, self.outer, self.n_outer)
        se_within, _, _ = _group_stats(se1, self.outer, self.n_outer)
        return m2, np.where(n2 > 1, sd2 / np.sqrt(n2), se_within)

    def mean_of(self, values: np.ndarray) -> np.ndarray:
        """Two-level mean of a per-staircase design quantity ((len(members),) -> (C,))."""
        m, _ = self.pool(values[None, :], np.zeros((1, values.size)))
        return m[0]


@dataclass(frozen=True, eq=False)
class Replicates:
    """The quantities of every simulated experiment (NaN where its fit failed).

    csf : (R, F) sensitivities at :attr:`frequency_cpd`; csf_band : (R, 41) at BAND_FREQUENCIES_CPD;
    csf_params : (R, 3) a, f0, p; peak_cpd, peak_sensitivity, gain, s, b, beta : (R,);
    masking_band : (R, 41) at BAND_MASK_NORM and masking_points : (R, 7) at MASK_NORM_POINTS, or None
    without masking data.
    se_log : dict of the delta-method SEs of the natural logs (:mod:`analysis.fit_se`) of ``csf`` (R, F),
    ``peak_sensitivity``, ``peak_cpd``, and with masking data ``gain`` (R,) and ``masking_points`` (R, 7)
    (the studentized interval of the coverage benchmark's comparison).
    """

    frequency_cpd: np.ndarray
    csf: np.ndarray
    csf_band: np.ndarray
    csf_params: np.ndarray
    peak_cpd: np.ndarray
    peak_sensitivity: np.ndarray
    gain: np.ndarray | None
    s: np.ndarray | None
    b: np.ndarray | None
    masking_band: np.ndarray | None
    masking_points: np.ndarray | None
    beta: np.ndarray
    se_log: dict


def _fit_rows(batch, scalar, n_rep: int):
    """Batch fit of every replicate, the scalar fit where the batch did not converge inside the box.

    ``batch() -> (params (R, 3), ok (R,))``; ``scalar(k) -> (3,) params`` or None (failed).
    """
    params, ok = batch()
    for k in np.flatnonzero(~ok):
        try:
            params[k] = scalar(k)
        except ValueError:
            params[k] = np.nan
    return params


def analyse(design: Design, runs, *, start: PerceptualModel, gamma: float, lapse: float, beta0: float,
            t0_groups: np.ndarray, with_masking: bool) -> Replicates:
    """Fit every simulated experiment of ``runs`` (:class:`analysis.simulate.SimulatedRuns`) as the data were.

    The fits are the data's estimators started at the data's fit (:mod:`analysis.batch_fit`, with
    :func:`~analysis.csf_fit.fit_csf` / :func:`~analysis.masking_fit.fit_masking` where the batch
    does not converge), the slope :func:`~analysis.slope_fit.fit_slope_replicates`.
    """
    n_rep = runs.log10_threshold.shape[0]
    est, est_sd = runs.log10_threshold, runs.log10_threshold_sd
    cp = _Pooling.of(design, "csf")
    freq = cp.mean_of(design.frequency_cpd[cp.members])
    order = np.argsort(freq)
    freq = freq[order]
    y, se = (v[:, order] for v in cp.pool(-est[:, cp.members], est_sd[:, cp.members]))

    def csf_scalar(k):
        c = fit_csf(freq, y[k], se[k], start=start.csf, multistart=False).csf
        return np.array([c.a, c.f0, c.p])

    p = _fit_rows(lambda: fit_csf_replicates(freq, y, se, start=start.csf), csf_scalar, n_rep)
    good = np.all(np.isfinite(p), axis=1)

    def csf_values(f):
        f = np.asarray(f, float)
        out = np.full((n_rep, f.size), np.nan)
        out[good] = csf_formula(f[None, :], p[good, 0:1], p[good, 1:2], p[good, 2:3])
        return out

    peaks = np.array([CSF(a=a, f0=f0, p=q).peak_cpd() if ok else np.nan for (a, f0, q), ok in zip(p, good)])
    out = dict(frequency_cpd=freq, csf=csf_values(freq), csf_band=csf_values(BAND_FREQUENCIES_CPD), csf_params=p,
               peak_cpd=peaks, peak_sensitivity=np.array([csf_values([pk])[k, 0] if ok else np.nan
                                                          for k, (pk, ok) in enumerate(zip(peaks, good))]),
               gain=None, s=None, b=None, masking_band=None, masking_points=None)
    se_log = _nan_where(csf_log_se(np.where(good[:, None], p, CSF_SAFE), freq, y, se, at_cpd=freq,
                                   peak_cpd=np.where(good, peaks, 1.0)), ~good)
    if with_masking:
        mp = _Pooling.of(design, "masking")
        m = mp.members
        sens = np.where(good[:, None], csf_values(design.frequency_cpd[m]), 1.0)  # (R, S_m)
        lmn, _ = mp.pool(np.log10(design.mask_contrast[m][None, :] * sens), est_sd[:, m])
        ltn, se_m = mp.pool(est[:, m] + np.log10(sens), est_sd[:, m])

        def masking_scalar(k):
            f = fit_masking(10 ** lmn[k], ltn[k], se_m[k], start=start.masking, multistart=False)
            return np.array([f.gain, f.masking.s, f.masking.b])

        q = _fit_rows(lambda: fit_masking_replicates(10**lmn, ltn, se_m, start=start.masking), masking_scalar, n_rep)
        q[~good] = np.nan
        ok = np.all(np.isfinite(q), axis=1)

        def masking_values(c):
            v = np.full((n_rep, c.size), np.nan)
            v[ok] = masking_formula(c[None, :], q[ok, 0:1], 1.0, q[ok, 1:2], q[ok, 2:3])
            return v

        out.update(gain=q[:, 0], s=q[:, 1], b=q[:, 2], masking_band=masking_values(BAND_MASK_NORM),
                   masking_points=masking_values(MASK_NORM_POINTS))
        m_se = masking_log_se(np.where(ok[:, None], q, 1.0), 10**lmn, ltn, se_m, at_mask_norm=MASK_NORM_POINTS)
        se_log.update(_nan_where({"gain": m_se["gain"], "masking_points": m_se["points"]}, ~ok))
    beta, _, _ = fit_slope_replicates(runs.x, runs.r, design.group[runs.staircase], gamma=gamma, lapse=lapse,
                                      beta0=beta0, t0=t0_groups)
    out["beta"] = beta
    return Replicates(**out, se_log=se_log)


def _nan_where(values: dict, bad: np.ndarray) -> dict:
    """``values`` with the rows of failed fits set to NaN."""
    out = {}
    for k, v in values.items():
        v = np.array(v, dtype=np.float64)
        v[bad] = np.nan
        out[k] = v
    return out


# ----------------------------------------------------------------------------- intervals


@dataclass(frozen=True, eq=False)
class Bootstrap:
    """Result of :func:`run`: the intervals, the replicates and how they were made."""

    intervals: dict
    replicates: Replicates
    beta: float | None
    beta_simulated: float | None
    info: dict


def run(design: Design, *, csf: CSF, masking: Masking | None, beta_ml: float | None, gamma: float, lapse: float,
        n_rep: int, rng: np.random.Generator) -> Bootstrap:
    """The parametric bootstrap of the whole experiment (module docstring).

    Parameters
    ----------
    design : Design
    csf, masking : the pooled fits (``masking`` None: no masking data, the masking part is skipped)
    beta_ml : float or None
        The slope's ML estimate (None: the slope was not fitted; the paper's 3.6 is simulated).
    gamma, lapse : float
        False-alarm and lapse rates of the simulated observers (and fixed in the replicates' slope fits).
    n_rep : int
        Replicates of the main pass (the pilot adds ``PILOT_FRACTION`` of them when the slope was fitted).
    rng : numpy.random.Generator
    """
    if int(n_rep) != n_rep or n_rep < 10:
        raise ValueError(f"n_rep={n_rep!r}: the bootstrap needs at least 10 replicates (0 turns it off)")
    fitted_masking = masking if masking is not None else Masking()
    model = PerceptualModel(csf=csf, masking=fitted_masking)
    truth = true_log10_thresholds(design, model)
    t0_groups = np.bincount(design.group, weights=truth) / np.bincount(design.group)
    beta_start = float(beta_ml) if beta_ml is not None else 3.6
    info = {"method": "parametric bootstrap of the whole experiment (analysis.bootstrap)", "replicates": int(n_rep)}

    def simulate(beta: float, n: int):
        return simulate_staircases(design.params, design.n_trials, design.methods, truth, beta=beta, gamma=gamma,
                                   lapse=lapse, rng=rng, n_rep=n)

    beta_sim = beta_start
    if beta_ml is not None:
        n_pilot = max(10, int(round(PILOT_FRACTION * n_rep)))
        pilot = simulate(beta_start, n_pilot)
        b, _, _ = fit_slope_replicates(pilot.x, pilot.r, design.group[pilot.staircase], gamma=gamma, lapse=lapse,
                                       beta0=beta_start, t0=t0_groups)
        ok = b[np.isfinite(b)]
        if ok.size:
            beta_sim = beta_start / float(np.exp(np.mean(np.log(ok / beta_start))))
        info.update(pilot_replicates=n_pilot, pilot_bias_ratio=beta_start / beta_sim)
    runs = simulate(beta_sim, int(n_rep))
    reps = analyse(design, runs, start=PerceptualModel(csf=csf, masking=fitted_masking), gamma=gamma, lapse=lapse,
                   beta0=beta_sim, t0_groups=t0_groups, with_masking=masking is not None)
    freq = reps.frequency_cpd
    peak = csf.peak_cpd()
    sens = np.asarray(csf(freq), float)
    iv = {
        "csf_sensitivity": {"frequency_cpd": freq.tolist(), "estimate": sens.tolist(),
                            **interval("csf_sensitivity", sens, sens, reps.csf)},
        "csf_peak_sensitivity": interval("csf_peak_sensitivity", float(csf(peak)), float(csf(peak)),
                                         reps.peak_sensitivity),
        "csf_peak_cpd": interval("csf_peak_cpd", peak, peak, reps.peak_cpd),
        "csf_a": _one_minus(interval("csf_a", 1.0 - csf.a, 1.0 - csf.a, 1.0 - reps.csf_params[:, 0])),
        "csf_f0": interval("csf_f0", csf.f0, csf.f0, reps.csf_params[:, 1]),
        "csf_p": interval("csf_p", csf.p, csf.p, reps.csf_params[:, 2]),
    }
    bands = {"csf": _band("csf_band", csf(BAND_FREQUENCIES_CPD), reps.csf_band)}
    if masking is not None:
        iv.update({f"masking_{k}": interval(f"masking_{k}", v, v, getattr(reps, k))
                   for k, v in (("gain", masking.gain), ("s", masking.s), ("b", masking.b))})
        bands["masking"] = _band("masking_band", masking(BAND_MASK_NORM), reps.masking_band)
        est = masking(MASK_NORM_POINTS)
        iv["masking_threshold_norm"] = {"mask_norm": MASK_NORM_POINTS.tolist(), "estimate": est.tolist(),
                                        **interval("masking_threshold_norm", est, est, reps.masking_points)}
    beta_corrected = None
    if beta_ml is not None:
        iv["beta"] = interval("beta", beta_ml, beta_sim, reps.beta)
        info.update(beta_simulated=beta_sim, beta_replicates_finite=int(iv["beta"]["n"]))
        # Fewer than 10 replicates whose slope fit stayed inside its bounds give no bias estimate (NaN): the
        # ML slope is then left uncorrected (``beta`` None), and analysis.fit says so.
        if math.isfinite(iv["beta"]["bias_log"]):
            beta_corrected = float(beta_ml * math.exp(-iv["beta"]["bias_log"]))
            info.update(bias_ratio=float(math.exp(iv["beta"]["bias_log"])))
    failed = int(np.sum(~np.isfinite(reps.csf).all(axis=1) | ~np.isfinite(reps.beta)
                        | (~np.isfinite(reps.gain) if reps.gain is not None else False)))
    info.update(replicates_failed=failed, bands=bands, interval=INTERVAL_METHODS)
    return Bootstrap(intervals=iv, replicates=reps, beta=beta_corrected, beta_simulated=beta_sim, info=info)


def _one_minus(interval: dict) -> dict:
    """An interval of ``1 - a`` turned into one of ``a`` (the bounds swap)."""
    out = dict(interval)
    out["lower"], out["upper"] = 1.0 - interval["upper"], 1.0 - interval["lower"]
    out["lower_mc_se"], out["upper_mc_se"] = interval["upper_mc_se"], interval["lower_mc_se"]
    return out


def interval(name: str, estimate, simulated, replicates) -> dict:
    """The 95 % interval of quantity ``name`` by its method in :data:`INTERVAL_METHODS`."""
    method = INTERVAL_METHODS[name]
    if method == "basic":
        return basic_interval(estimate, simulated, replicates)
    return percentile_interval(estimate, simulated, replicates)


def _band(name: str, estimate: np.ndarray, replicates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    iv = interval(name, estimate, estimate, replicates)
    return np.asarray(iv["lower"]), np.asarray(iv["upper"])
