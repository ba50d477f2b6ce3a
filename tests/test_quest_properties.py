"""Hypothesis properties of quest: invariants that hold for any answers, grids and priors."""

from __future__ import annotations

import math
import warnings
from decimal import ROUND_HALF_UP, Decimal

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from quest import Quest, QuestPlus, QuestRangeWarning
from quest.grid import matlab_round

FAST = settings(max_examples=100, deadline=None, derandomize=True)  # deterministic, as every test here

trials_st = st.lists(
    st.tuples(st.floats(-6.0, 3.0, allow_nan=False), st.booleans()), min_size=0, max_size=60
)
quest_st = st.fixed_dictionaries(
    {
        "t_guess": st.floats(-3.0, 0.0),
        "t_guess_sd": st.floats(0.05, 3.0),
        "beta": st.floats(1.0, 8.0),
        "delta": st.floats(0.001, 0.1),
        "gamma": st.floats(0.0, 0.3),
        "grain": st.sampled_from([0.005, 0.01, 0.05, 0.2]),
        "range": st.sampled_from([None, 1.0, 3.0, 6.0]),
    }
)


def build(params: dict, trials) -> Quest:
    q = Quest(params["t_guess"], params["t_guess_sd"], p_threshold=0.5 * (params["gamma"] + 1), beta=params["beta"],
              delta=params["delta"], gamma=params["gamma"], grain=params["grain"], range=params["range"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuestRangeWarning)  # off-grid trials are part of the input space
        for x, r in trials:
            q.update(x, r)
    return q


@FAST
@given(quest_st, trials_st)
def test_posterior_is_a_distribution_and_estimates_lie_on_the_grid(params, trials):
    q = build(params, trials)
    pdf, grid = q.pdf, q.intensities
    assert np.all(pdf >= 0) and math.isclose(pdf.sum(), 1.0, abs_tol=1e-12)
    lo, hi = grid[0] - 1e-9, grid[-1] + 1e-9
    assert lo <= q.mean() <= hi
    assert lo <= q.mode() <= hi
    assert 0 <= q.sd() <= (grid[-1] - grid[0]) / 2 + 1e-9
    qs = [q.quantile(p) for p in (0.0, 0.1, 0.5, q.quantile_order, 0.9, 1.0)]
    assert all(lo <= v <= hi for v in qs)
    a, b = q.interval(0.05, 0.95)
    assert a <= b
    ordered = [q.quantile(p) for p in (0.0, 0.1, 0.5, 0.9, 1.0)]
    assert all(u <= v + 1e-12 for u, v in zip(ordered, ordered[1:]))
    # Recorded intensities are on the grid: within half a grain of it (they round onto it).
    half = q.params.grain / 2
    assert all(lo - half <= x <= hi + half for x, _ in q.trials)


@FAST
@given(quest_st, trials_st)
def test_replay_reproduces_the_state_exactly(params, trials):
    q = build(params, trials)
    again = Quest.replay(q.trials, **q.params.to_dict())  # recorded values need no clamping: no warning
    assert again == q
    assert again.pdf.tobytes() == q.pdf.tobytes()
    assert Quest.from_dict(q.to_dict()) == q


@FAST
@given(st.lists(st.tuples(st.integers(0, 7), st.booleans()), max_size=25), st.floats(0.0, 0.1), st.floats(0.0, 0.1))
def test_questplus_posterior_is_a_distribution(answers, fa, lapse):
    stimuli = np.linspace(-3, 0, 8)
    qp = QuestPlus(stimuli, thresholds=np.linspace(-2.5, -0.5, 9), slopes=[1.5, 3.0, 6.0],
                   false_alarm_rates=[fa, fa + 0.05], lapse_rates=[lapse])
    for k, r in answers:
        qp.update(stimuli[k], r)
    post = qp.posterior
    assert np.all(post >= 0) and math.isclose(post.sum(), 1.0, abs_tol=1e-12)
    assert -2.5 - 1e-12 <= qp.mean().threshold <= -0.5 + 1e-12
    assert qp.next_stimulus() in stimuli
    assert np.all(qp.expected_entropies() >= -1e-12)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.floats(-1e6, 1e6, allow_nan=False) | st.integers(-10**6, 10**6).map(lambda n: n + 0.5))
def test_matlab_round_is_half_away_from_zero(value):
    # MATLAB's round on the exact binary value: ROUND_HALF_UP in decimal rounds ties away from zero.
    expected = int(Decimal(value).quantize(Decimal(1), rounding=ROUND_HALF_UP))
    assert matlab_round(value) == expected
