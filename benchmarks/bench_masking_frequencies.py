"""Error rates of the masking-frequencies agreement test (analysis/masking_frequencies.py) on simulated panels.

Each panel: simulated observers run every session of ``protocols/csf.toml`` and
``protocols/masking-frequencies.toml`` (:mod:`experiments.fast_panel`: the real runner's
conditions, schedules, QUEST and observer draws, no rendering), then the pooled CSF and masking
points of ``jndlab fit`` and the F test of one common normalised curve against one per frequency.
Two truths: the paper's model (the curves are the same by construction: the fraction of panels
where the test says they differ is its false-positive rate, target 5 %), and a model whose masking
gain is ``--gain-ratio`` times larger at 4 cpd (the fraction that says they differ is the power).
Printed with Clopper-Pearson 95 % intervals.  Run on request (``python benchmarks/run.py
masking_frequencies``).  Measured (the paper's model only, the same code run as a script): 40 panels
of 5 observers x 4 sessions, 1 said "differ" (2.5 %, 95 % 0.1-13 %), median p 0.57; 1,226 s on the
2-core machine at load 5-9.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
PROTOCOLS = [REPO / "protocols" / "csf.toml", REPO / "protocols" / "masking-frequencies.toml"]


def _gain_at_4_cpd(ratio: float):
    from jnd.perception import Masking, PerceptualModel

    @dataclasses.dataclass(frozen=True)
    class GainAt4(PerceptualModel):
        masking_at: Masking = dataclasses.field(default_factory=lambda: Masking(k1=ratio * 0.0078))

        def threshold(self, contrast, f_cpd):
            f = np.asarray(f_cpd, dtype=np.float64)
            other = PerceptualModel(csf=self.csf, masking=self.masking_at, psychometric=self.psychometric)
            return np.where(np.abs(f - 4.0) < 0.005, other.threshold(contrast, f),
                            PerceptualModel.threshold(self, contrast, f))

    return GainAt4()


def p_value(seed: int, *, participants: int, sessions: int, model=None) -> float:
    from analysis.fit import _fit_pooled
    from analysis.masking_fit import pooled_masking_points
    from analysis.masking_frequencies import compare_frequencies
    from analysis.thresholds import all_thresholds
    from experiments.fast_panel import fast_panel

    folder = fast_panel(PROTOCOLS, participants=participants, sessions=sessions, seed=seed, model=model)
    _, _, points, _ = _fit_pooled(all_thresholds(folder.logs))
    return compare_frequencies(pooled_masking_points(points)).p_value


def main(argv=None) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_coverage import clopper_pearson

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--panels", type=int, default=40)
    p.add_argument("--participants", type=int, default=5)
    p.add_argument("--sessions", type=int, default=4)
    p.add_argument("--gain-ratio", type=float, default=1.5, help="masking gain at 4 cpd over the paper's (power)")
    args = p.parse_args([] if argv is None else argv)
    for name, model in (("paper's model (same curves)", None),
                        (f"gain x{args.gain_ratio:g} at 4 cpd", _gain_at_4_cpd(args.gain_ratio))):
        start = time.perf_counter()
        ps = np.array([p_value(1000 + k, participants=args.participants, sessions=args.sessions, model=model)
                       for k in range(args.panels)])
        n = int(np.sum(ps <= 0.05))
        lo, hi = clopper_pearson(n, ps.size)
        print(f"{name}: {args.panels} panels of {args.participants} x {args.sessions} sessions, 'differ' (p <= 0.05) in "
              f"{n} ({n / ps.size:.1%}, 95 % [{lo:.1%}, {hi:.1%}]); median p {np.median(ps):.3g}; "
              f"{time.perf_counter() - start:.0f} s", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
