"""Coverage of ``jndlab fit``'s 95 % intervals, measured on simulated panels (``make coverage``).

Each panel: simulated observers with known parameters run every session of ``protocols/csf.toml``
and ``protocols/masking.toml`` (the same protocols, QUEST, schedules and observer draws as the real
runner; :mod:`experiments.fast_panel`, which builds and draws no stimulus: how it differs from the
real runner is in its docstring and measured by ``tests/test_sessions_fast_panel.py``), then the fit
with its default intervals (:func:`analysis.fit.fit_logs`, ``--bootstrap`` 400 simulated
experiments; :mod:`analysis.bootstrap`).  Per quantity -- the CSF at each of the 8 frequencies and
at its peak (sensitivity and frequency), the masking gain ``k1 k2^s``, the masking curve (Eq. 7) at
the paper's 7 normalised mask contrasts, the slope -- the fraction of
panels whose interval covers the truth, with its Clopper-Pearson 95 % interval, the median
relative width of the intervals and the median Monte Carlo error of their bounds.  Target 93-97 %.

Run: ``make coverage`` (100 panels of 5 observers x 4 sessions -- the paper's design, and the demo's --
with the paper's parameters, in 2 processes),
or ``python benchmarks/bench_coverage.py --panels N --participants P --sessions S --truth
paper|shifted --processes K --replicates B``.  ``make bench`` lists it but does not run it
(``python benchmarks/run.py coverage`` does).  Under load the time scales with the load average,
which is printed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PROTOCOLS = [REPO / "protocols" / "csf.toml", REPO / "protocols" / "masking.toml"]
TARGET = (0.93, 0.97)


def _truths():
    from jnd.perception import CSF, Masking, PerceptualModel, Psychometric

    return {
        "paper": PerceptualModel(),
        # tests/test_analysis_recovery.py's second truth: a CSF peaking near 3 cpd, other masking, beta 2.5.
        "shifted": PerceptualModel(csf=CSF(a=-15.13, f0=0.0105, p=0.53),
                                   masking=Masking(k1=0.006, k2=88.29, s=1.0, b=3.0), psychometric=Psychometric(2.5)),
    }


def one_panel(job) -> dict:
    """Simulate panel ``k``, fit it, and say which intervals cover the truth."""
    k, truth_name, participants, sessions, replicates = job
    from analysis.fit import FitOptions, fit_logs
    from experiments.fast_panel import fast_panel

    truth = _truths()[truth_name]
    start = time.perf_counter()
    folder = fast_panel(PROTOCOLS, participants=participants, sessions=sessions, seed=10_000 + k, model=truth)
    res = fit_logs(folder, FitOptions(n_boot=replicates, seed=k))
    iv = res.bootstrap.intervals
    cs = iv["csf_sensitivity"]
    f = np.array(cs["frequency_cpd"])
    peak = truth.csf.peak_cpd()
    true_values = {**{f"csf at {fk:g} cpd": float(truth.csf(fk)) for fk in f},
                   "csf peak sensitivity": float(truth.csf(peak)), "csf peak frequency": peak,
                   "masking gain k1*k2^s": truth.masking.gain, "beta": truth.psychometric.beta}
    bounds = {**{f"csf at {fk:g} cpd": (cs["lower"][j], cs["upper"][j], cs["lower_mc_se"][j], cs["upper_mc_se"][j])
                 for j, fk in enumerate(f)}}
    mt = iv["masking_threshold_norm"]
    for j, c in enumerate(mt["mask_norm"]):
        name = f"masking at c~ = {c:.2f}"
        true_values[name] = float(truth.masking(c))
        bounds[name] = (mt["lower"][j], mt["upper"][j], mt["lower_mc_se"][j], mt["upper_mc_se"][j])
    for name, key in (("csf peak sensitivity", "csf_peak_sensitivity"), ("csf peak frequency", "csf_peak_cpd"),
                      ("masking gain k1*k2^s", "masking_gain"), ("beta", "beta")):
        b = iv[key]
        bounds[name] = (b["lower"], b["upper"], b["lower_mc_se"], b["upper_mc_se"])
    out = {}
    for name, (lo, hi, se_lo, se_hi) in bounds.items():
        t = true_values[name]
        out[name] = {"covered": bool(lo <= t <= hi), "width": (hi - lo) / t, "mc_se": max(se_lo, se_hi) / t,
                     "below": bool(t < lo), "above": bool(t > hi)}
    # The same replicates read by every interval method (the comparison that chose analysis.bootstrap.INTERVAL_METHODS).
    from analysis.fit_se import csf_log_se, masking_log_se
    from analysis.intervals import basic_interval, percentile_interval, studentized_interval

    reps, m = res.bootstrap.replicates, res.model
    c_se = csf_log_se([[m.csf.a, m.csf.f0, m.csf.p]], res.csf.frequency_cpd, res.csf.log10_sensitivity[None],
                      res.csf.se[None], at_cpd=f, peak_cpd=[m.csf.peak_cpd()])
    m_se = masking_log_se([[m.masking.gain, m.masking.s, m.masking.b]], res.masking.mask_norm[None],
                          res.masking.log10_threshold_norm[None], res.masking.se[None],
                          at_mask_norm=np.array(mt["mask_norm"]))
    # name: (estimate, simulated value, replicates, SE of the estimate's log, SEs of the replicates' logs)
    readings = {**{f"csf at {fk:g} cpd": (float(m.csf(fk)), float(m.csf(fk)), reps.csf[:, j], c_se["csf"][0, j],
                                         reps.se_log["csf"][:, j]) for j, fk in enumerate(f)},
               **{f"masking at c~ = {c:.2f}": (float(m.masking(c)), float(m.masking(c)), reps.masking_points[:, j],
                                               m_se["points"][0, j], reps.se_log["masking_points"][:, j])
                  for j, c in enumerate(mt["mask_norm"])},
               "csf peak sensitivity": (float(m.csf(m.csf.peak_cpd())),) * 2 + (
                   reps.peak_sensitivity, c_se["peak_sensitivity"][0], reps.se_log["peak_sensitivity"]),
               "csf peak frequency": (m.csf.peak_cpd(),) * 2 + (reps.peak_cpd, c_se["peak_cpd"][0],
                                                                reps.se_log["peak_cpd"]),
               "masking gain k1*k2^s": (m.masking.gain,) * 2 + (reps.gain, m_se["gain"][0], reps.se_log["gain"]),
               "beta": (res.slope.beta, res.bootstrap.beta_simulated, reps.beta, np.nan, None)}
    for name, (est, sim, rep, se, rep_se) in readings.items():
        t = true_values[name]
        ivs = {"basic": basic_interval(est, sim, rep), "percentile": percentile_interval(est, sim, rep),
               "bc": percentile_interval(est, sim, rep, bias_corrected=True)}
        if rep_se is not None:
            ivs["studentized"] = studentized_interval(est, se, sim, rep, rep_se)
        for method, one in ivs.items():
            out[name][method] = bool(one["lower"] <= t <= one["upper"])
    return {"panel": k, "quantities": out, "seconds": time.perf_counter() - start,
            "beta_estimate": res.model.psychometric.beta}


def clopper_pearson(covered: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval of a proportion ``covered / n``."""
    from scipy.stats import beta

    a = (1 - level) / 2
    lo = 0.0 if covered == 0 else float(beta.ppf(a, covered, n - covered + 1))
    hi = 1.0 if covered == n else float(beta.ppf(1 - a, covered + 1, n - covered))
    return lo, hi


def report(results: list[dict], *, truth: str, participants: int, sessions: int, replicates: int,
           seconds: float, processes: int) -> str:
    n = len(results)
    names = list(results[0]["quantities"])
    lines = [f"coverage of 95 % intervals: {n} panels of {participants} simulated observers x {sessions} sessions of "
             f"csf.toml and masking.toml, truth '{truth}', {replicates} simulated experiments per fit",
             f"{'quantity':24s} {'covered':>9s} {'coverage':>9s} {'binomial 95 %':>16s} {'miss lo/hi':>10s} "
             f"{'width':>7s} {'MC err':>7s}  target {100 * TARGET[0]:.0f}-{100 * TARGET[1]:.0f} %"]
    for name in names:
        q = [r["quantities"][name] for r in results]
        c = sum(x["covered"] for x in q)
        lo, hi = clopper_pearson(c, n)
        below, above = sum(x["below"] for x in q), sum(x["above"] for x in q)
        verdict = "PASS" if TARGET[0] <= c / n <= TARGET[1] else ("PASS (interval)" if lo <= TARGET[1] and hi >= TARGET[0]
                                                                  else "FAIL")
        lines.append(f"{name:24s} {c:4d}/{n:<4d} {100 * c / n:8.1f}% [{100 * lo:5.1f}, {100 * hi:5.1f}] % "
                     f"{below:4d}/{above:<4d} {100 * np.median([x['width'] for x in q]):6.1f}% "
                     f"{100 * np.median([x['mc_se'] for x in q]):6.2f}%  {verdict}")
    from analysis.bootstrap import INTERVAL_METHODS

    lines.append("reported intervals (analysis.bootstrap.INTERVAL_METHODS): percentile for " + ", ".join(
        k for k, v in INTERVAL_METHODS.items() if v == "percentile") + "; basic for the others")
    lines.append("the same replicates read by each method, coverage %: basic / percentile / bias-corrected "
                 "percentile (BC) / studentized (bootstrap-t, delta-method SEs; - where not defined)")

    def pct(name, method):
        q = [r["quantities"][name].get(method) for r in results]
        return "-" if any(v is None for v in q) else f"{100 * np.mean(q):.0f}"

    for name in names:
        lines.append(f"  {name:24s} " + " / ".join(pct(name, m) for m in ("basic", "percentile", "bc", "studentized")))
    load = os.getloadavg()
    lines.append("width: median (upper - lower) / truth; MC err: median Monte Carlo SE of the farther bound / truth; "
                 "miss lo/hi: truth below / above the interval")
    lines.append(f"{n} panels in {seconds:.0f} s with {processes} processes ({seconds / n:.1f} s a panel; "
                 f"median {np.median([r['seconds'] for r in results]):.1f} s of CPU each), load average "
                 f"{load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    return "\n".join(lines)


def run(*, panels: int, participants: int, sessions: int, truth: str, processes: int, replicates: int,
        first: int = 0, json_path: str | None = None) -> str:
    jobs = [(first + k, truth, participants, sessions, replicates) for k in range(panels)]
    start = time.perf_counter()
    # Each panel's result is appended to the JSON-lines file as it arrives (a long run can be watched or read after
    # a crash: ``--report-only FILE``).
    sink = open(json_path, "a") if json_path else None
    results = []

    def arrived(r):
        results.append(r)
        if sink:
            import json

            sink.write(json.dumps(r) + "\n")
            sink.flush()
        if len(results) % 10 == 0:
            print(f"  {len(results)}/{len(jobs)} panels, {time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)

    try:
        if processes == 1:
            for j in jobs:
                arrived(one_panel(j))
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn")) as pool:
                for r in pool.map(one_panel, jobs):
                    arrived(r)
    finally:
        if sink:
            sink.close()
    return report(results, truth=truth, participants=participants, sessions=sessions, replicates=replicates,
                  seconds=time.perf_counter() - start, processes=processes)


def main(argv=None) -> None:
    from analysis.defaults import DEFAULT_REPLICATES

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--panels", type=int, default=100)
    p.add_argument("--participants", type=int, default=5)
    p.add_argument("--sessions", type=int, default=4)
    p.add_argument("--truth", choices=("paper", "shifted"), default="paper")
    p.add_argument("--processes", type=int, default=2)
    p.add_argument("--replicates", type=int, default=DEFAULT_REPLICATES)
    p.add_argument("--first", type=int, default=0, help="index of the first panel (its seeds)")
    p.add_argument("--json", default=None, help="also append every panel's result to this JSON-lines file")
    p.add_argument("--report-only", default=None, metavar="FILE",
                   help="print the report of the panels already in this JSON-lines file, and run none")
    args = p.parse_args([] if argv is None else argv)  # benchmarks/run.py calls main() with the defaults
    if args.report_only:
        import json

        results = [json.loads(line) for line in Path(args.report_only).read_text().splitlines() if line.strip()]
        print(report(results, truth=args.truth, participants=args.participants, sessions=args.sessions,
                     replicates=args.replicates, seconds=sum(r["seconds"] for r in results) / max(1, args.processes),
                     processes=args.processes))
        return
    print(run(panels=args.panels, participants=args.participants, sessions=args.sessions, truth=args.truth,
              processes=args.processes, replicates=args.replicates, first=args.first, json_path=args.json), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
