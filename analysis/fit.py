"""From a data folder of logs to the fitted perceptual model, with calibrated 95 % intervals.

Steps (paper §3.3):

1. read the logs (:mod:`analysis.logs`) and re-estimate every staircase's threshold by replaying
   QUEST from its trials (:mod:`analysis.thresholds`); dummy conditions are kept in the tables but
   left out of every fit;
2. CSF: per participant, mean log10 sensitivity per frequency over sessions, and the pooled mean
   over participants; Eq. (6) fitted to each (:mod:`analysis.csf_fit`);
3. masking: thresholds and mask contrasts normalised by the CSF at the stimulus frequency (the
   participant's own fit, or the pooled fit for the pooled data), Eq. (7) fitted
   (:mod:`analysis.masking_fit`).  The thresholds are the target pair's: the masking stimulus is
   built so that every other pair the displacement changes changes less (the logs'
   ``neighbour_contrast_ratio`` < 1, checked here and reported).  With masking at several
   frequencies (the preliminary check of §3.3.2, ``protocols/masking-frequencies.toml``) each
   condition is normalised by the CSF at its own frequency, Eq. (7) is also fitted per frequency,
   and an F test says whether the normalised curves agree (:mod:`analysis.masking_frequencies`);
4. β: one joint maximum-likelihood fit over all non-dummy trials of both tasks
   (:mod:`analysis.slope_fit`);
5. intervals: a parametric bootstrap of the whole experiment (:mod:`analysis.bootstrap`): every
   staircase re-run as it was against the fitted model, steps 1-4 repeated on each simulated
   experiment; basic 95 % intervals in log units for the CSF at each measured frequency and at its
   peak, the masking gain, β (whose ML bias it also corrects) and the other parameters, pointwise
   bands for both curves, and the Monte Carlo error of every bound.  Their coverage is measured by
   ``make coverage`` (``benchmarks/bench_coverage.py``).

The pooled fits are what ``params.toml`` holds (β bias-corrected).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from jnd.perception import Masking, PerceptualModel, Psychometric

from .csf_fit import CSFFit, csf_points, fit_csf, pooled_points
from .logs import Folder, LogError, read_folder
from .masking_fit import MaskingFit, fit_masking, masking_points, normalise_with, pooled_masking_points
from .masking_frequencies import MaskingFrequencies, compare_frequencies
from . import bootstrap as boot
from .defaults import DEFAULT_REPLICATES
from .slope_fit import SlopeFit, Staircase, fit_slope
from .thresholds import all_thresholds

#: Frequencies (cpd) and normalised mask contrasts at which the bands are evaluated.
BAND_FREQUENCIES_CPD = boot.BAND_FREQUENCIES_CPD
BAND_MASK_NORM = boot.BAND_MASK_NORM


@dataclass(frozen=True)
class FitOptions:
    """Options of :func:`fit_folder`.

    n_boot : simulated experiments of the parametric bootstrap (:mod:`analysis.bootstrap`), which
    gives every interval and the slope's bias correction; 0: no intervals, the raw ML slope with its
    profile-likelihood interval; otherwise at least 10 (the coverage benchmark measured the default,
    :data:`DEFAULT_REPLICATES`);
    seed : the generator's seed;
    fit_rates : also fit the false-alarm and lapse rates in the β fit (the bootstrap then holds them
    at the fitted values);
    skip_bad : analyse the usable files when some are not.
    """

    n_boot: int = DEFAULT_REPLICATES
    seed: int = 0
    fit_rates: bool = False
    skip_bad: bool = False

    def __post_init__(self) -> None:
        v = self.n_boot
        if isinstance(v, bool) or int(v) != v or v < 0 or 0 < v < 10:
            raise ValueError(f"n_boot={v!r}: must be 0 (no intervals) or a whole number >= 10")


@dataclass(frozen=True, eq=False)
class FitResult:
    """Everything :func:`fit_folder` found."""

    model: PerceptualModel
    csf: CSFFit
    csf_by_participant: dict
    masking: MaskingFit | None
    masking_by_participant: dict
    slope: SlopeFit | None
    slope_info: dict
    thresholds: pd.DataFrame
    csf_points: pd.DataFrame
    masking_points: pd.DataFrame
    bootstrap: boot.Bootstrap | None = None
    masking_pair: dict = field(default_factory=dict)
    folder: Folder | None = None
    warnings: tuple = ()
    #: Masking at several frequencies: the per-frequency fits and whether they agree (None otherwise).
    masking_frequencies: MaskingFrequencies | None = None

    def ci(self, name: str) -> tuple[float, float] | None:
        """95 % interval of a quantity (``csf_a``, ``csf_peak_sensitivity``, ``masking_gain``, ``beta``, ...)."""
        if self.bootstrap is None or name not in self.bootstrap.intervals:
            return None
        iv = self.bootstrap.intervals[name]
        return None if np.ndim(iv["lower"]) else (float(iv["lower"]), float(iv["upper"]))

    def band(self, name: str):
        """Pointwise 95 % band of ``"csf"`` (over :data:`BAND_FREQUENCIES_CPD`) or ``"masking"`` (over
        :data:`BAND_MASK_NORM`): (lower, upper) arrays, or None."""
        return None if self.bootstrap is None else self.bootstrap.info["bands"].get(name)

    def intervals_summary(self) -> dict:
        """The intervals as plain JSON/TOML values: ``ci95``, ``ci95_mc_se`` (scalars), ``csf_sensitivity`` (at
        each measured frequency), ``masking_threshold_norm`` (Eq. 7 at the paper's 7 normalised masks), ``bootstrap``."""
        if self.bootstrap is None:
            return {}
        iv = self.bootstrap.intervals
        scalars = {k: v for k, v in iv.items() if not np.ndim(v["lower"])}
        info = {k: v for k, v in self.bootstrap.info.items() if k != "bands"}
        return {
            "ci95": {k: [v["lower"], v["upper"]] for k, v in scalars.items()},
            "ci95_mc_se": {k: [v["lower_mc_se"], v["upper_mc_se"]] for k, v in scalars.items()},
            "csf_sensitivity": {k: iv["csf_sensitivity"][k] for k in ("frequency_cpd", "estimate", "lower", "upper",
                                                                      "lower_mc_se", "upper_mc_se")},
            **({"masking_threshold_norm": {k: iv["masking_threshold_norm"][k] for k in (
                "mask_norm", "estimate", "lower", "upper", "lower_mc_se", "upper_mc_se")}}
               if "masking_threshold_norm" in iv else {}),
            "bootstrap": info,
        }

    def summary(self) -> dict:
        m = self.model
        out = {
            "csf": {"a": m.csf.a, "f0": m.csf.f0, "p": m.csf.p, "peak_cpd": m.csf.peak_cpd(),
                    "peak_sensitivity": float(m.csf(m.csf.peak_cpd())), "rms_residual_log10": self.csf.rms_residual},
            "masking": {"k1": m.masking.k1, "k2": m.masking.k2, "s": m.masking.s, "b": m.masking.b,
                        "gain_k1_k2s": m.masking.gain, "threshold_pair": self.masking_pair},
            "psychometric": {"beta": m.psychometric.beta},
            "participants": sorted(self.csf_by_participant),
            "n_thresholds": int(len(self.thresholds)),
            "masking_fitted": self.masking is not None,
            "warnings": list(self.warnings),
        }
        if self.masking_frequencies is not None:
            out["masking_frequencies"] = self.masking_frequencies.to_dict()
        if self.slope is not None:
            info = {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.slope_info.items()}
            out["psychometric"].update(info, gamma=self.slope.gamma, lapse=self.slope.lapse,
                                       n_trials=self.slope.n_trials, n_thresholds=self.slope.n_groups)
        out.update(self.intervals_summary())
        return out


# ----------------------------------------------------------------------------- one fit


def _slope_data(folder: Folder, sessions: dict | None = None, *, with_staircases: bool = False):
    """Trials of every non-dummy Yes/No condition: (x, r, group) with groups per participant x task x condition.

    ``sessions``: optional {participant: [session labels, with repeats]} for a bootstrap replicate.
    With ``with_staircases`` also the :class:`~analysis.slope_fit.Staircase` list (how each was run).
    """
    xs, rs, keys, runs = [], [], [], []
    for log in folder.logs:
        if log.task not in ("csf", "masking"):
            continue
        reps = 1 if sessions is None else sessions.get(log.participant, []).count(log.session)
        if reps == 0:
            continue
        t = log.trials[~log.trials["dummy"].astype(bool)]
        for _ in range(reps):
            xs.append(t["intensity_used"].to_numpy(float))
            rs.append(t["response"].to_numpy(int))
            keys.extend(f"{log.participant}|{log.task}|{c}" for c in t["condition"])
        if with_staircases:
            q = log.sidecar.get("quest", {})
            kw = {k: q[k] for k in ("p_threshold", "beta", "delta", "gamma", "grain", "range", "min_intensity",
                                    "max_intensity") if q.get(k) is not None}
            for cond in log.sidecar.get("conditions", []):
                n = int((t["condition"] == cond.get("id")).sum())
                if n and not cond.get("dummy", False):
                    runs.append((f"{log.participant}|{log.task}|{cond['id']}", n, float(cond["t_guess"]),
                                 float(q["t_guess_sd"]), kw, str(q.get("method", "quantile"))))
    if not xs:
        return None
    codes, uniques = pd.factorize(pd.Series(keys))
    data = (np.concatenate(xs), np.concatenate(rs), codes)
    if not with_staircases:
        return data
    index = {k: i for i, k in enumerate(uniques)}
    staircases = [Staircase(index[k], n, tg, sd, kw, m) for k, n, tg, sd, kw, m in runs if k in index]
    return data, staircases


def _rates(folder: Folder) -> tuple[float, float]:
    """False-alarm and lapse rates the protocols' QUEST assumed: gamma, and lapse = delta * (1 - gamma).

    All logs must agree (one pair of rates is fixed for the joint fit); otherwise fit them instead.
    """
    rates = {}
    for log in folder.logs:
        q = log.sidecar.get("quest")
        if isinstance(q, dict) and "gamma" in q and "delta" in q:
            gamma = float(q["gamma"])
            rates[log.tsv] = (gamma, float(q["delta"]) * (1.0 - gamma))
    if not rates:
        raise LogError("no sidecar gives QUEST's gamma and delta, needed to fix the false-alarm and lapse rates")
    distinct = sorted(set(rates.values()))
    if len(distinct) > 1:
        first = next(iter(rates))
        other = next(p for p, r in rates.items() if r != rates[first])
        raise LogError(f"{other}: QUEST's false-alarm/lapse rates {rates[other]} differ from {first}'s {rates[first]}; "
                       "fit them instead (--fit-rates)")
    return distinct[0]


def _fit_pooled(thresholds: pd.DataFrame, *, start: PerceptualModel | None = None):
    """Pooled CSF and masking fits of a thresholds table."""
    cpts = csf_points(thresholds)
    if cpts.empty:
        raise LogError("no csf thresholds to fit (a CSF session with non-dummy conditions is needed)")
    pooled = pooled_points(cpts)
    if len(pooled) < 3:
        measured = ", ".join(f"{f:g}" for f in pooled["frequency_cpd"])
        raise LogError(f"only {len(pooled)} CSF frequencies have a threshold ({measured} cpd): the CSF's three "
                       "parameters need at least 3 (complete more CSF conditions)")
    csf = fit_csf(pooled["frequency_cpd"], pooled["log10_sensitivity"], pooled["se"],
                  start=start.csf if start else None)
    mpts = masking_points(thresholds, normalise_with(csf.csf))
    masking = None
    if len(mpts):
        mp = pooled_masking_points(mpts)
        if len(mp) >= 3:
            masking = fit_masking(mp["mask_norm"], mp["log10_threshold_norm"], mp["se"],
                                  start=start.masking if start else None)
    return cpts, csf, mpts, masking


def fit_folder(data_dir, options: FitOptions = FitOptions()) -> FitResult:
    """Fit CSF, masking and β to every log in ``data_dir`` (see the module docstring)."""
    folder = read_folder(data_dir, skip_bad=options.skip_bad, tasks=("csf", "masking"))
    if not folder.logs:
        raise LogError(f"{data_dir}: no usable csf or masking logs")
    return fit_logs(folder, options)


def fit_logs(folder: Folder, options: FitOptions = FitOptions()) -> FitResult:
    """:func:`fit_folder` on logs already read (:class:`analysis.logs.Folder`), e.g. simulated in memory."""
    thresholds = all_thresholds(folder.logs)
    cpts, csf, pooled_mpts, masking = _fit_pooled(thresholds)
    by_frequency = compare_frequencies(pooled_masking_points(pooled_mpts)) if len(pooled_mpts) else None

    # Per participant: own CSF, and own masking normalised by it.
    csf_by_p, masking_by_p = {}, {}
    for p, pts in cpts.groupby("participant"):
        if len(pts) >= 3:
            csf_by_p[p] = fit_csf(pts["frequency_cpd"], pts["log10_sensitivity"], pts["se"], start=csf.csf)
    own = masking_points(thresholds, lambda p: csf_by_p[p].csf if p in csf_by_p else csf.csf)
    for p, pts in own.groupby("participant"):
        if len(pts) >= 3:
            masking_by_p[p] = fit_masking(pts["mask_norm"], pts["log10_threshold_norm"], pts["se"])

    try:
        gamma, lapse = _rates(folder)
    except LogError:
        if not options.fit_rates:
            raise
        gamma, lapse = 0.02, 0.01  # only the starting values of the fitted rates
    slope = None
    slope_info = {}
    got = _slope_data(folder)
    if got is not None:
        slope = fit_slope(*got, gamma=gamma, lapse=lapse, fit_rates=options.fit_rates)
        slope_info = {"beta_ml": slope.beta, "beta_profile_ci95": slope.beta_ci, "beta": slope.beta,
                      "beta_ci95": slope.beta_ci}
    intervals = None
    if options.n_boot:
        intervals = boot.run(boot.design_of(folder, thresholds), csf=csf.csf, masking=masking.masking if masking else None,
                             beta_ml=slope.beta if slope else None, gamma=slope.gamma if slope else gamma,
                             lapse=slope.lapse if slope else lapse, n_rep=options.n_boot,
                             rng=np.random.default_rng(options.seed))
        if slope is not None and intervals.beta is not None:
            iv = intervals.intervals["beta"]
            slope_info.update(beta=intervals.beta, beta_ci95=(iv["lower"], iv["upper"]),
                              beta_ci95_mc_se=(iv["lower_mc_se"], iv["upper_mc_se"]),
                              bias_ratio=intervals.info["bias_ratio"], n_sim=int(options.n_boot))

    model = PerceptualModel(
        csf=csf.csf,
        masking=masking.masking if masking else Masking(),
        psychometric=Psychometric(slope_info["beta"]) if slope else Psychometric(),
    )
    # What the data did not determine: a section not fitted keeps the paper's values, and a
    # parameter fitted onto its search bound is not pinned down; both are reported.
    warnings = []
    if masking is None:
        warnings.append("masking not fitted (no masking data): [masking] holds the paper's values")
    if slope is None:
        warnings.append("slope not fitted (no trials): [psychometric] holds the paper's value")
    if csf.at_bound:
        warnings.append(f"CSF parameters {', '.join(csf.at_bound)} ended on their search bound (not determined by the data)")
    if masking is not None and masking.at_bound:
        warnings.append(f"masking parameters {', '.join(masking.at_bound)} ended on their search bound")
    if slope is not None and slope.at_bound:
        warnings.append(f"the slope ended on its search bound (beta = {slope.beta:.3g})")
    incomplete = [str(log.tsv) for log in folder.logs if not log.completed]
    if incomplete:
        warnings.append(f"{len(incomplete)} session(s) not completed are included (their logged trials are valid): "
                        + ", ".join(Path(p).name for p in incomplete))
    slope_info["fitted"] = slope is not None
    if slope is not None and intervals is not None and intervals.beta is None:
        warnings.append(f"slope bias not corrected: only {intervals.info['beta_replicates_finite']} of {options.n_boot} "
                        "simulated experiments gave a slope inside its search bounds (10 needed); [psychometric] holds "
                        "the maximum-likelihood beta with its profile-likelihood interval")
    if intervals is not None and intervals.info["replicates_failed"]:
        warnings.append(f"{intervals.info['replicates_failed']} of {options.n_boot} simulated experiments could not "
                        "be fitted; the intervals rest on the others")
    if by_frequency is not None and not by_frequency.agree:
        warnings.append(f"{by_frequency.verdict}: the pooled [masking] curve averages over them")
    pair = masking_threshold_pair(folder)
    if pair.get("trials_not_dominated"):
        warnings.append(f"{pair['trials_not_dominated']} masking trial(s) changed another face pair more than the target "
                        f"(neighbour_contrast_ratio up to {pair['neighbour_contrast_ratio_max']:.3g}): their answers may "
                        "belong to that pair")
    return FitResult(model=model, csf=csf, csf_by_participant=csf_by_p, masking=masking,
                     masking_by_participant=masking_by_p, slope=slope, slope_info=slope_info, thresholds=thresholds,
                     csf_points=cpts, masking_points=own, bootstrap=intervals, masking_pair=pair, folder=folder,
                     warnings=tuple(warnings), masking_frequencies=by_frequency)


def masking_threshold_pair(folder: Folder) -> dict:
    """Which face pair the masking thresholds belong to, from the logs' ``neighbour_contrast_ratio``.

    The target pair's, where every other pair the displacement changed changed less (ratio < 1 on
    every measured trial; :mod:`stimuli.masking`).  Logs without the column (written before it
    existed) cannot say.
    """
    ratios, n_logs = [], 0
    for log in folder.logs:
        if log.task != "masking":
            continue
        n_logs += 1
        t = log.trials[~log.trials["dummy"].astype(bool)]
        if "neighbour_contrast_ratio" in t:
            ratios.append(pd.to_numeric(t["neighbour_contrast_ratio"], errors="coerce").to_numpy(float))
    if not n_logs:
        return {}
    if len(ratios) < n_logs:
        return {"pair": "target pair (assumed: some logs predate neighbour_contrast_ratio)"}
    r = np.concatenate(ratios)
    r = r[np.isfinite(r)]
    if not r.size:
        return {"pair": "target pair (assumed: no neighbour_contrast_ratio values logged)"}
    bad = int(np.sum(r >= 1.0))
    return {"pair": "target pair" if not bad else "target pair, except where another pair changed more",
            "neighbour_contrast_ratio_max": float(r.max()), "trials_not_dominated": bad, "trials": int(r.size)}
