"""QUEST accuracy and calibration on simulated Yes/No observers; QUEST+ slope recovery.

1. 1,000 simulated 20-trial QUEST runs (the paper's CSF sessions: 20 Yes/No trials per
   condition, beta = 3.6), quantile placement.  Observer: false-alarm rate 0.02, lapse 0.01.
   QUEST is given the observer's own psychometric function: gamma = 0.02, delta =
   lapse / (1 - gamma) (the two parameterisations then coincide, see quest/psychometric.py) and
   p_threshold = p_yes(T), so that QUEST's threshold is the observer's T.  True log10 thresholds
   are drawn uniformly over a CSF session's span; the experimenter's guess is off by a normal
   error; the prior SD is generous.  Targets: |bias of QuestMean| <= 0.05 log10 units, mean QuestSd
   within 25% of the observed SD of QuestMean - truth.
2. Joint threshold-and-slope recovery with QUEST+ (200 trials per simulated observer): median
   relative error of the posterior-mean beta <= 20%.

Run with ``python benchmarks/run.py quest``.  Seeded: the figures are reproducible.
"""

from __future__ import annotations

import time

import numpy as np

from quest import Quest, QuestPlus, QuestStaircase, SimulatedYesNoObserver, p_yes_at_threshold

BETA = 3.6
FALSE_ALARM = 0.02
LAPSE = 0.01
#: True log10 contrast thresholds of a CSF session: peak sensitivity ~47 (threshold ~0.02, -1.7)
#: down to ~0.1 (-1.0) at 16 cpd; a little margin below.
LOG_T_SPAN = (-2.3, -1.0)
N_RUNS = 1000
N_TRIALS = 20
SEED = 20161101


def quest_runs(*, t_guess_sd: float, guess_error_sd: float, rng: np.random.Generator) -> dict:
    """Simulate N_RUNS QUEST runs; return the errors and the final QuestSd of each."""
    p_threshold = p_yes_at_threshold(false_alarm_rate=FALSE_ALARM, lapse_rate=LAPSE)
    delta = LAPSE / (1 - FALSE_ALARM)
    errors, sds = np.empty(N_RUNS), np.empty(N_RUNS)
    for k in range(N_RUNS):
        log_t = rng.uniform(*LOG_T_SPAN)
        observer = SimulatedYesNoObserver(10**log_t, beta=BETA, gamma=FALSE_ALARM, lapse=LAPSE)
        quest = Quest(
            log_t + rng.normal(0.0, guess_error_sd),
            t_guess_sd,
            p_threshold=p_threshold,
            beta=BETA,
            delta=delta,
            gamma=FALSE_ALARM,
            max_intensity=0.0,  # contrast <= 1
        )
        run = QuestStaircase(quest, n_trials=N_TRIALS, method="quantile")
        while not run.finished:
            x = run.next_intensity()
            run.update(x, observer.respond(10**x, rng))
        errors[k] = quest.mean() - log_t
        sds[k] = quest.sd()
    return {"errors": errors, "sds": sds}


def bench_quest() -> bool:
    rng = np.random.default_rng(SEED)
    t_guess_sd, guess_error_sd = 0.75, 0.5
    print(
        f"QUEST: {N_RUNS} runs x {N_TRIALS} Yes/No trials, quantile placement; observer beta={BETA}, "
        f"false alarms={FALSE_ALARM}, lapses={LAPSE}"
    )
    print(
        f"  true log10 T ~ U{LOG_T_SPAN}; t_guess = truth + N(0, {guess_error_sd}); "
        f"t_guess_sd = {t_guess_sd}; max_intensity = 0 (contrast 1)"
    )
    print(
        f"  QUEST: beta={BETA}, gamma={FALSE_ALARM}, delta=lapse/(1-gamma)={LAPSE / (1 - FALSE_ALARM):.5f}, "
        f"p_threshold=p_yes(T)={p_yes_at_threshold(false_alarm_rate=FALSE_ALARM, lapse_rate=LAPSE):.5f}"
    )
    start = time.perf_counter()
    res = quest_runs(t_guess_sd=t_guess_sd, guess_error_sd=guess_error_sd, rng=rng)
    elapsed = time.perf_counter() - start
    err, sds = res["errors"], res["sds"]
    bias, sd_obs, sd_mean = err.mean(), err.std(ddof=1), sds.mean()
    ratio = sd_mean / sd_obs
    ok_bias = abs(bias) <= 0.05
    ok_sd = abs(ratio - 1) <= 0.25
    print(f"  bias of QuestMean      {bias:+.4f} log10 (s.e. {sd_obs / np.sqrt(N_RUNS):.4f})   target |bias| <= 0.05: {'MET' if ok_bias else 'NOT MET'}")
    print(f"  SD of QuestMean-truth  {sd_obs:.4f} log10")
    print(f"  mean QuestSd           {sd_mean:.4f} log10 (ratio {ratio:.3f})   target within 25%: {'MET' if ok_sd else 'NOT MET'}")
    print(f"  RMS error {np.sqrt(np.mean(err**2)):.4f}; 95% of |error| <= {np.quantile(np.abs(err), 0.95):.4f}; {elapsed:.1f} s")
    # Sensitivity to the prior (same seed scheme): informative, not a target.
    print("  sensitivity (bias, SD, mean QuestSd) to the prior:")
    for sd_prior, sd_err in ((0.5, 0.5), (1.0, 0.5), (0.5, 0.25)):
        r = quest_runs(t_guess_sd=sd_prior, guess_error_sd=sd_err, rng=np.random.default_rng(SEED + 1))
        e = r["errors"]
        print(
            f"    t_guess_sd={sd_prior:<4} guess error sd={sd_err:<4}: bias {e.mean():+.4f}, "
            f"SD {e.std(ddof=1):.4f}, mean QuestSd {r['sds'].mean():.4f}"
        )
    return ok_bias and ok_sd


def bench_questplus() -> bool:
    rng = np.random.default_rng(SEED + 2)
    stimuli = np.linspace(-3.0, 0.0, 40)
    thresholds = np.linspace(-2.8, -0.5, 40)
    slopes = np.geomspace(1.0, 12.0, 20)
    lapses = np.array([0.0, 0.01, 0.02, 0.05])
    n_observers, n_trials = 12, 200
    print(
        f"QUEST+: {n_observers} observers x {n_trials} Yes/No trials; grids {stimuli.size} stimuli "
        f"[-3, 0] x {thresholds.size} thresholds [-2.8, -0.5] x {slopes.size} slopes geomspace(1, 12) "
        f"x lapses {lapses.tolist()}; false-alarm rate fixed at {FALSE_ALARM}; uniform prior"
    )
    rel_errors, start = [], time.perf_counter()
    for _ in range(n_observers):
        log_t = rng.uniform(*LOG_T_SPAN)
        observer = SimulatedYesNoObserver(10**log_t, beta=BETA, gamma=FALSE_ALARM, lapse=LAPSE)
        qp = QuestPlus(
            stimuli, thresholds=thresholds, slopes=slopes, false_alarm_rates=[FALSE_ALARM], lapse_rates=lapses
        )
        for _ in range(n_trials):
            x = qp.next_stimulus()
            qp.update(x, observer.respond(10**x, rng))
        est = qp.mean()
        rel_errors.append(abs(est.slope / BETA - 1))
        print(
            f"  log10 T {log_t:+.3f}: threshold {est.threshold:+.3f}, beta {est.slope:5.2f} "
            f"(+- {qp.sd().slope:.2f}), lapse {est.lapse_rate:.3f}"
        )
    med = float(np.median(rel_errors))
    ok = med <= 0.20
    print(
        f"  median relative error of beta {med:.1%} (max {max(rel_errors):.1%}); "
        f"{(time.perf_counter() - start) / n_observers:.2f} s per 200-trial run   target <= 20%: {'MET' if ok else 'NOT MET'}"
    )
    return ok


def main() -> None:
    ok1 = bench_quest()
    print()
    ok2 = bench_questplus()
    print(f"\nquest targets: {'all met' if ok1 and ok2 else 'NOT all met'}")


if __name__ == "__main__":
    main()
