"""ITU-R BT.500 observer screening (analysis/ratings/screening.py)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from analysis.ratings.power import StudyDesign, method_shift, simulate_ratings, simulated_table
from analysis.ratings.screening import bt500_counts, bt500_screening, presentation_matrix
from experiments.observers import SimulatedRater


def table_of(matrix) -> pd.DataFrame:
    """Rows = presentations (stimulus k under the front light), columns = participants."""
    rows = []
    for k, scores in enumerate(matrix):
        for j, u in enumerate(scores):
            rows.append({"participant": f"o{j + 1:02d}", "session": "1", "trial": k + 1, "stimulus": f"s{k}",
                         "light": "front", "rating": u})
    return pd.DataFrame(rows)


def bt500_by_the_text(matrix):
    """BT.500-13 Annex 2 §2.3.1 written out as its pseudo-code, one presentation and observer at a time."""
    n_obs = len(matrix[0])
    p, q = [0] * n_obs, [0] * n_obs
    for scores in matrix:
        n = len(scores)
        mean = sum(scores) / n
        s = math.sqrt(sum((u - mean) ** 2 for u in scores) / (n - 1))
        m2 = sum((u - mean) ** 2 for u in scores) / n
        m4 = sum((u - mean) ** 4 for u in scores) / n
        if s == 0:
            continue
        k = 2.0 if 2 <= m4 / m2**2 <= 4 else math.sqrt(20)
        for i, u in enumerate(scores):
            if u >= mean + k * s:
                p[i] += 1
            if u <= mean - k * s:
                q[i] += 1
    return p, q


# Presentation 1, ten observers: mean 2.6; squared deviations 3*0.36 + 4*0.16 + 2*1.96 + 6.76 = 12.4, so
# S = sqrt(12.4 / 9) = 1.1738; m2 = 1.24, m4 = (3*0.1296 + 4*0.0256 + 2*3.8416 + 45.6976) / 10 = 5.3872,
# beta2 = 5.3872 / 1.24**2 = 3.504 (normal): limits 2.6 -+ 2 * 1.1738 = 0.252 and 4.948; observer 10's 0 is
# below (Q).  Presentation 2 is its mirror (5 - u): observer 10's 5 is above 2.4 + 2.348 = 4.748 (P).
# Presentation 3: everyone agrees (S = 0) -> nobody flagged.
HAND = [[2, 2, 2, 3, 3, 3, 3, 4, 4, 0],
        [3, 3, 3, 2, 2, 2, 2, 1, 1, 5],
        [3] * 10]


def test_counts_by_hand_and_by_the_text():
    p, q, n, non_normal = bt500_counts(np.array(HAND, dtype=float))
    assert p.tolist() == [0] * 9 + [1] and q.tolist() == [0] * 9 + [1]
    assert n.tolist() == [3] * 10 and non_normal == 0
    assert (p.tolist(), q.tolist()) == bt500_by_the_text(HAND)


def test_verdict_follows_the_two_ratios():
    s = bt500_screening(table_of(HAND))
    by = {p.participant: p for p in s.participants}
    # observer 10: (P + Q) / 3 = 0.67 > 0.05 and |P - Q| / (P + Q) = 0 < 0.3 -> rejected
    assert not by["o10"].kept and "both sides" in by["o10"].reason
    assert s.rejected == ["o10"] and len(s.kept) == 9
    assert by["o10"].outside_fraction == pytest.approx(2 / 3) and by["o10"].asymmetry == 0.0


def test_random_matrices_match_the_text():
    rng = np.random.default_rng(5)
    for _ in range(30):
        m = np.clip(np.round(rng.normal(2.5, 1.0, size=(8, 12)) + rng.normal(0, 1, size=(1, 12))), 0, 5)
        p, q, _, _ = bt500_counts(m)
        assert (p.tolist(), q.tolist()) == bt500_by_the_text(m.tolist())


def panel(n_participants, seed):
    rater = SimulatedRater()
    rows, y = simulate_ratings(StudyDesign.paper(n_references=3), n_participants, n_studies=1,
                               expected_rating=rater.expected_rating, noise_sd=0.5, shift=method_shift(0.5),
                               participant_sd=0.3, reference_sd=0.2, rng=np.random.default_rng(seed))
    return simulated_table(rows, y[0])


def test_planted_inconsistent_rater_is_rejected_and_normal_ones_kept():
    t = panel(12, seed=1)
    outlier = t["participant"] == "s007"
    # s007 rates at random, ignoring the stimulus: far from the panel, on both sides
    t.loc[outlier, "rating"] = np.random.default_rng(2).integers(0, 6, outlier.sum())
    s = bt500_screening(t)
    assert s.rejected == ["s007"]
    assert "s001" in s.kept and len(s.kept) == 11


def test_consistent_bias_is_kept():
    t = panel(12, seed=3)
    biased = t["participant"] == "s004"
    t.loc[biased, "rating"] = np.minimum(t.loc[biased, "rating"] + 2, 5)  # always two points higher
    s = bt500_screening(t)
    assert "s004" in s.kept and s.rejected == []
    p = next(p for p in s.participants if p.participant == "s004")
    assert p.p > p.q  # one-sided if flagged at all


def test_few_participants_note_and_repeats_are_presentations():
    t = table_of(HAND[:2])
    t = t[t["participant"].isin(["o01", "o02", "o03"])]
    assert "cannot reject" in bt500_screening(t).note
    t2 = pd.concat([t, t.assign(session="2", trial=t["trial"] + 10)])  # the same stimulus rated again
    m, names = presentation_matrix(t2)
    assert m.shape == (4, 3) and names == ["o01", "o02", "o03"]


def test_presentations_not_normal_flag_nobody_below_22_participants_and_the_note_says_so():
    """With N raters no score lies more than (N - 1) / sqrt(N) sample SDs from the mean (Samuelson): 4.36 at 21,
    4.477 at 22, against the sqrt(20) = 4.472 limit of a presentation whose kurtosis is outside [2, 4]."""
    for n, flagged in ((21, 0), (22, 1)):
        one_outlier = [[0] * (n - 1) + [5]]  # kurtosis n - 2 + 1/(n - 1): far above 4, not normal
        p, q, _, non_normal = bt500_counts(np.array(one_outlier, dtype=float))
        assert non_normal == 1 and int(p.sum()) == flagged and int(q.sum()) == 0
    matrix = [[0] * 20 + [5], HAND[0] + [2] * 11]
    non_normal = bt500_counts(np.array(matrix, dtype=float))[3]
    note = bt500_screening(table_of(matrix)).note
    assert non_normal >= 1 and note == (f"{non_normal} presentations are not normal (beta2 outside 2-4); their limit, "
                                        "sqrt(20) SD, cannot be reached with at most 21 participants per presentation "
                                        "(it needs 22): they flag nobody")

