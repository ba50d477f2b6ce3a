"""quest.Quest and quest.QuestStaircase: updates, clamping, bounds, long runs, replay, records, errors."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from quest import (
    Quest,
    QuestParams,
    QuestRangeWarning,
    QuestStaircase,
    SimulatedYesNoObserver,
    p_yes_at_threshold,
)
from quest.params import MAX_DIM

GAMMA, LAPSE, BETA = 0.02, 0.01, 3.6
PARAMS = dict(
    p_threshold=p_yes_at_threshold(false_alarm_rate=GAMMA, lapse_rate=LAPSE),
    beta=BETA,
    delta=LAPSE / (1 - GAMMA),
    gamma=GAMMA,
)


def make_quest(t_guess: float = -1.5, t_guess_sd: float = 0.75, **overrides) -> Quest:
    return Quest(t_guess, t_guess_sd, **{**PARAMS, **overrides})


def observer(log_t: float) -> SimulatedYesNoObserver:
    return SimulatedYesNoObserver(10**log_t, beta=BETA, gamma=GAMMA, lapse=LAPSE)


def run(quest: Quest, obs: SimulatedYesNoObserver, n: int, rng, method: str = "quantile") -> Quest:
    for _ in range(n):
        x = quest.next_intensity(method)
        quest.update(x, obs.respond(10**x, rng))
    return quest


# ------------------------------------------------------------------------------ update
def test_update_records_and_normalises(rng):
    q = make_quest()
    used = q.update(-1.4, True)
    assert used == -1.4
    q.update(-1.6, 0)
    q.update(np.float64(-1.5), np.bool_(False))
    q.update(-1, np.int64(1))
    assert q.trials == [(-1.4, 1), (-1.6, 0), (-1.5, 0), (-1.0, 1)]
    assert all(type(x) is float and type(r) is int for x, r in q.trials)
    assert q.n_trials == 4
    assert q.pdf.sum() == pytest.approx(1.0, abs=1e-14)


def test_trials_and_pdf_are_copies():
    q = make_quest()
    q.update(-1.5, 1)
    q.trials.append((0.0, 1))
    q.pdf[:] = 0
    assert q.n_trials == 1 and q.pdf.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("response", [2, -1, 0.5, 1.0, "1", "yes", None, [1]])
def test_update_rejects_bad_response(response):
    q = make_quest()
    with pytest.raises(ValueError, match=r"response=.*: must be 0, 1, True or False"):
        q.update(-1.5, response)
    assert q.n_trials == 0


@pytest.mark.parametrize("intensity", ["a", None, True, 1j])
def test_update_rejects_non_real_intensity(intensity):
    with pytest.raises(ValueError, match=r"intensity=.*: must be a real number"):
        make_quest().update(intensity, 1)


def test_update_rejects_nan_intensity():
    q = make_quest()
    with pytest.raises(ValueError, match=r"intensity=nan: must not be NaN"):
        q.update(math.nan, 1)
    assert q.n_trials == 0


def test_impossible_answer_is_an_error_and_leaves_state():
    # delta = gamma = 0 and a steep function: "yes" far below every candidate has probability
    # exactly 0 (1 - exp(-1e-25) == 0 in doubles); the prior's support is t_guess +- 0.03.
    q = Quest(0.0, 1e-3, p_threshold=0.5, beta=10.0, delta=0.0, gamma=0.0)
    before = q.pdf
    with pytest.raises(ValueError, match=r"response=1 at intensity=-2.5 has probability 0"):
        q.update(-2.5, 1)
    np.testing.assert_array_equal(q.pdf, before)
    assert q.n_trials == 0


# ------------------------------------------------------------------------------ off-grid intensities
def test_off_grid_intensity_is_clamped_with_warning_and_recorded():
    q, ref = make_quest(t_guess=-1.5), make_quest(t_guess=-1.5)
    with pytest.warns(QuestRangeWarning, match=r"intensity=3.0 is off the QUEST grid \[-4, 1\]"):
        used = q.update(3.0, 1)
    assert used == pytest.approx(1.0, abs=1e-12)  # t_guess + range/2
    assert q.trials == [(used, 1)]
    ref.update(used, 1)  # the recorded value needs no clamping: same pdf, no warning
    np.testing.assert_array_equal(q.pdf, ref.pdf)


@pytest.mark.parametrize(("intensity", "end"), [(-math.inf, -4.0), (math.inf, 1.0), (-1e300, -4.0), (1e300, 1.0)])
def test_infinite_and_huge_intensities_clamp(intensity, end):
    q = make_quest(t_guess=-1.5)
    with pytest.warns(QuestRangeWarning):
        used = q.update(intensity, 0)
    assert used == pytest.approx(end, abs=1e-12)


def test_intensity_within_half_a_grain_of_the_end_is_not_clamped():
    # t_guess + 2.504 rounds to the last grid step (250): on the grid, no warning (filterwarnings = error).
    q = make_quest(t_guess=0.0)
    assert q.update(2.504, 1) == 2.504


# ------------------------------------------------------------------------------ placement
def test_next_intensity_methods():
    q = make_quest()
    q.update(-1.2, 0)
    q.update(-1.9, 1)
    assert q.next_intensity() == q.quantile() == q.quantile(q.quantile_order)
    assert q.next_intensity("quantile") == q.quantile()
    assert q.next_intensity("mean") == q.mean()
    assert q.next_intensity("mode") == q.mode()


@pytest.mark.parametrize("method", ["median", "Quantile", None, 1])
def test_next_intensity_rejects_unknown_method(method):
    with pytest.raises(ValueError, match=r"method=.*: must be one of 'quantile', 'mean', 'mode'"):
        make_quest().next_intensity(method)


def test_hardware_bounds_clamp_the_suggestion_only():
    q = make_quest(t_guess=0.5, t_guess_sd=0.3, max_intensity=0.0)
    assert q.quantile() > 0.0
    assert q.next_intensity() == 0.0
    assert q.next_intensity("mean") == 0.0
    lo = make_quest(t_guess=-3.0, t_guess_sd=0.3, min_intensity=-2.0)
    assert lo.next_intensity() == -2.0
    assert lo.mean() == pytest.approx(-3.0)  # the estimate itself is not clamped
    both = make_quest(t_guess=-1.5, min_intensity=-1.6, max_intensity=-1.4)
    assert -1.6 <= both.next_intensity() <= -1.4


@pytest.mark.parametrize("q_", [-0.1, 1.1, math.nan])
def test_quantile_rejects_order_outside_unit_interval(q_):
    with pytest.raises(ValueError, match=r"q=.*: must be in \[0, 1\]"):
        make_quest().quantile(q_)


def test_quantile_rejects_non_number():
    with pytest.raises(ValueError, match=r"q='0.5': must be a real number"):
        make_quest().quantile("0.5")


@pytest.mark.parametrize(
    ("lo", "hi", "match"),
    [
        (-0.1, 0.9, r"lo=-0.1: must be in \[0, 1\]"),
        (0.1, 1.5, r"hi=1.5: must be in \[0, 1\]"),
        (0.9, 0.1, r"lo=0.9: must be <= hi=0.1"),
        ("a", 0.5, r"lo='a': must be a real number"),
    ],
)
def test_interval_errors(lo, hi, match):
    with pytest.raises(ValueError, match=match):
        make_quest().interval(lo, hi)


def test_interval_is_ordered_and_brackets_mean(rng):
    q = run(make_quest(), observer(-1.7), 30, rng)
    lo, hi = q.interval(0.025, 0.975)
    assert lo < q.mean() < hi
    assert hi - lo == pytest.approx(4 * q.sd(), rel=0.3)  # near-normal posterior: +-1.96 SD


def test_pdf_at_rejects_nan():
    with pytest.raises(ValueError, match=r"t=nan: must not be NaN"):
        make_quest().pdf_at(math.nan)


# ------------------------------------------------------------------------------ long runs, extremes
def test_2000_trial_run_is_finite_and_converges(rng):
    truth = -1.7
    q = run(make_quest(), observer(truth), 2000, rng)
    assert q.n_trials == 2000
    assert np.all(np.isfinite(q.pdf)) and q.pdf.sum() == pytest.approx(1.0, abs=1e-12)
    # Fisher information per trial at threshold is ~40 log10**-2 (beta ln10 / e)**2 / (p(1-p)),
    # so after 2000 trials the SD is ~0.004; allow generous slack.
    assert q.sd() < 0.01
    assert abs(q.mean() - truth) < 0.03


@pytest.mark.parametrize("method", ["mean", "mode"])
def test_2000_trial_runs_other_placements(rng, method):
    q = run(make_quest(), observer(-1.2), 2000, rng, method=method)
    assert abs(q.mean() - -1.2) < 0.03
    assert math.isfinite(q.sd())


@pytest.mark.parametrize(
    ("grain", "range_", "t_guess_sd"),
    [
        (1e-4, 10.0, 0.75),  # 100,000 grid steps
        (1.0, 2.0, 0.75),  # three grid points
        (0.5, 0.1, 0.75),  # range below one grain: dim = 2
        (0.01, 100.0, 0.75),  # very wide grid (10**(beta*x) overflows in the table: handled)
        (0.01, 0.2, 0.75),  # narrow grid missing the truth (truth at -1.7, grid -1.6..-1.4)
        (0.01, None, 1e-3),  # collapsed prior (pdf underflows off +-4 steps)
        (0.01, None, 100.0),  # flat prior
        (0.3, 3.0, 0.75),  # coarse
    ],
)
def test_extreme_grids_run_without_warnings(rng, grain, range_, t_guess_sd):
    # Suggested intensities always lie on the grid, so no QuestRangeWarning is intended here
    # (filterwarnings = error turns any warning into a failure).
    n = 2000
    q = run(make_quest(t_guess=-1.5, t_guess_sd=t_guess_sd, grain=grain, range=range_), observer(-1.7), n, rng)
    assert q.n_trials == n
    assert np.all(np.isfinite(q.pdf)) and q.pdf.sum() == pytest.approx(1.0, abs=1e-12)
    grid = q.intensities
    for value in (q.mean(), q.mode(), q.quantile(), *q.interval(0.05, 0.95)):
        assert grid[0] - 1e-12 <= value <= grid[-1] + 1e-12
    assert 0 <= q.sd() <= (grid[-1] - grid[0]) / 2 + 1e-12


def test_extreme_grid_warns_only_for_off_grid_trials(rng):
    q = make_quest(t_guess=-1.5, range=0.2)  # grid -1.6 .. -1.4
    obs = observer(-1.7)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for k in range(200):
            x = q.next_intensity() if k % 2 else -2.0  # every other trial far off the grid
            q.update(x, obs.respond(10**x, rng))
    assert len(caught) == 100
    assert all(issubclass(w.category, QuestRangeWarning) for w in caught)
    assert all(x >= -1.6 - 1e-12 for x, _ in q.trials)


# ------------------------------------------------------------------------------ replay and records
def test_replay_equals_live_bitwise(rng):
    live = make_quest()
    obs = observer(-1.8)
    for k in range(300):
        x = live.next_intensity() if k != 150 else 5.0
        if k == 150:
            with pytest.warns(QuestRangeWarning):
                live.update(x, obs.respond(10**x, rng))
        else:
            live.update(x, obs.respond(10**x, rng))
    replayed = Quest.replay(live.trials, **live.params.to_dict())  # no warning: recorded values are on the grid
    assert replayed == live
    np.testing.assert_array_equal(replayed.pdf, live.pdf)
    assert replayed.pdf.tobytes() == live.pdf.tobytes()
    assert replayed.trials == live.trials
    assert replayed.next_intensity() == live.next_intensity()


def test_to_dict_from_dict_round_trip_through_json(rng):
    live = run(make_quest(min_intensity=-3.0, max_intensity=0.0, range=4.0), observer(-1.6), 60, rng)
    data = json.loads(json.dumps(live.to_dict()))
    assert data["schema_version"] == 1
    assert data["type"] == "quest.Quest"
    restored = Quest.from_dict(data)
    assert restored == live
    assert restored.params == live.params
    assert restored.pdf.tobytes() == live.pdf.tobytes()
    # Resuming continues identically.
    x = live.next_intensity()
    assert restored.next_intensity() == x
    live.update(x, 1)
    restored.update(x, 1)
    assert restored == live


def test_from_params_and_equality():
    p = QuestParams(-1.0, 0.5, p_threshold=0.63, beta=3.6, delta=0.01, gamma=0.02)
    a, b = Quest.from_params(p), Quest(-1.0, 0.5, p_threshold=0.63, beta=3.6, delta=0.01, gamma=0.02)
    assert a == b
    b.update(-1.0, 1)
    assert a != b
    assert a != "quest"
    assert "n_trials=1" in repr(b)


def test_recompute_with_trials_normalises_and_matches_replay(rng):
    # PsychoPy's port fails to recompute with normalisation once trials exist; ours replays.
    q = run(make_quest(), observer(-1.7), 100, rng)
    same = q.recompute()
    assert same == q
    shallow = q.recompute(beta=2.0)
    assert shallow.params.beta == 2.0 and shallow.n_trials == 100
    assert shallow.pdf.sum() == pytest.approx(1.0, abs=1e-12)
    assert shallow == Quest.replay(q.trials, **{**q.params.to_dict(), "beta": 2.0})
    assert shallow.sd() > q.sd()  # a shallower function makes each answer less informative
    with pytest.raises(ValueError, match=r"beta=-1.0: must be > 0"):
        q.recompute(beta=-1.0)


def test_from_params_rejects_other_types():
    with pytest.raises(TypeError, match=r"params=.*: must be a quest.QuestParams"):
        Quest.from_params({"t_guess": 0})


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(schema_version=2), r"schema_version=2: must be 1"),
        (lambda d: d.pop("schema_version"), r"schema_version=None: must be 1"),
        (lambda d: d.update(type="quest.QuestPlus"), r"type='quest.QuestPlus': must be 'quest.Quest'"),
        (lambda d: d.update(extra=1), r"keys=.*: must be exactly"),
        (lambda d: d.update(params=[1, 2]), r"params=\[1, 2\]: must be a dict"),
        (lambda d: d.update(trials=None), r"trials=None: must be a list of \[intensity, response\] pairs"),
        (lambda d: d["params"].update(slope=3.0), r"params: .*slope"),
        (lambda d: d["params"].update(beta=0.0), r"beta=0.0: must be > 0"),
        (lambda d: d.update(trials=[[-1.0, 1], [-1.0]]), r"trials\[1\]=\[-1.0\]: must be an \(intensity, response\) pair"),
        (lambda d: d.update(trials=[[-1.0, 2]]), r"response=2: must be 0, 1, True or False"),
    ],
)
def test_from_dict_errors(mutate, match):
    data = make_quest().to_dict()
    mutate(data)
    with pytest.raises(ValueError, match=match):
        Quest.from_dict(data)


def test_from_dict_rejects_non_dict():
    with pytest.raises(ValueError, match=r"data=\[\]: must be a dict written by Quest.to_dict"):
        Quest.from_dict([])


def test_replay_rejects_malformed_trial():
    with pytest.raises(ValueError, match=r"trials\[0\]=5: must be an \(intensity, response\) pair"):
        Quest.replay([5], -1.0, 0.5, **PARAMS)


# ------------------------------------------------------------------------------ parameter validation
GOOD = dict(t_guess=-1.0, t_guess_sd=0.5, p_threshold=0.63, beta=3.6, delta=0.01, gamma=0.02)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"t_guess": math.nan}, r"t_guess=nan: must be finite"),
        ({"t_guess": math.inf}, r"t_guess=inf: must be finite"),
        ({"t_guess": "0"}, r"t_guess='0': must be a real number"),
        ({"t_guess": True}, r"t_guess=True: must be a real number"),
        ({"t_guess_sd": 0.0}, r"t_guess_sd=0.0: must be > 0"),
        ({"t_guess_sd": -1.0}, r"t_guess_sd=-1.0: must be > 0"),
        ({"beta": 0.0}, r"beta=0.0: must be > 0"),
        ({"beta": None}, r"beta=None: must be a real number"),
        ({"delta": -0.1}, r"delta=-0.1: must be in \[0, 1\)"),
        ({"delta": 1.0}, r"delta=1.0: must be in \[0, 1\)"),
        ({"gamma": -0.01}, r"gamma=-0.01: must be in \[0, 1\)"),
        ({"gamma": 1.0}, r"gamma=1.0: must be in \[0, 1\)"),
        ({"p_threshold": 0.0}, r"p_threshold=0.0: must be in \(0, 1\)"),
        ({"p_threshold": 1.0}, r"p_threshold=1.0: must be in \(0, 1\)"),
        ({"gamma": 0.7}, r"gamma=0.7: must be < p_threshold=0.63"),
        ({"gamma": 0.63}, r"gamma=0.63: must be < p_threshold=0.63"),
        ({"grain": 0.0}, r"grain=0.0: must be > 0"),
        ({"grain": -0.01}, r"grain=-0.01: must be > 0"),
        ({"range": 0.0}, r"range=0.0: must be > 0"),
        ({"range": math.inf}, r"range=inf: must be finite"),
        ({"range": 1e5}, rf"range=100000.0, grain=0.01: .* must be at most {MAX_DIM}"),
        ({"min_intensity": math.nan}, r"min_intensity=nan: must be finite"),
        ({"max_intensity": "1"}, r"max_intensity='1': must be a real number"),
        ({"min_intensity": 0.0, "max_intensity": -1.0}, r"min_intensity=0.0: must be <= max_intensity=-1.0"),
        # Upper asymptote delta*gamma + 1 - delta = 0.51 < 0.63.
        ({"delta": 0.5}, r"p_threshold=0.63: must lie inside the psychometric function's range"),
        # Grain 10: table x in {-20, -10, 0, 10, 20}, values (gamma, gamma, 0.6262, ~1, ~1); the
        # strictly monotonic part (first point of each step) is {gamma, 0.6262}: 0.9 is never reached.
        ({"grain": 10.0, "range": 20.0, "p_threshold": 0.9}, r"p_threshold=0.9: the tabulated psychometric function never reaches it"),
    ],
)
def test_params_validation(changes, match):
    with pytest.raises(ValueError, match=match):
        Quest(**{**GOOD, **changes})


def test_params_validation_flat_table():
    # grain 1e-20: the whole table spans +-5e-18 log10 units, 10**(3.6*x) == 1.0 everywhere, so
    # the table is constant; p_threshold equal to that constant passes the range check only.
    from quest import weibull_log10

    flat = float(weibull_log10(0.0, beta=3.6, delta=0.01, gamma=0.02))
    with pytest.raises(ValueError, match=r"grain=1e-20, beta=3.6: the tabulated psychometric function has only 0"):
        Quest(**{**GOOD, "grain": 1e-20, "p_threshold": flat})


def test_params_are_frozen_and_coerced():
    p = QuestParams(-1, 1, p_threshold=0.63, beta=4, delta=0, gamma=0.02, grain=0.01, range=5)
    assert isinstance(p.t_guess, float) and isinstance(p.range, float)
    with pytest.raises(AttributeError):
        p.beta = 2.0  # type: ignore[misc]


# ------------------------------------------------------------------------------ staircase
def test_staircase_stops_at_n_trials(rng):
    q = make_quest()
    stair = QuestStaircase(q, n_trials=20)
    obs = observer(-1.7)
    while not stair.finished:
        x = stair.next_intensity()
        stair.update(x, obs.respond(10**x, rng))
    assert q.n_trials == 20
    with pytest.raises(RuntimeError, match=r"the staircase is finished after 20 trials"):
        stair.next_intensity()
    with pytest.raises(RuntimeError, match=r"finished"):
        stair.update(-1.5, 1)


def test_staircase_stops_at_sd(rng):
    q = make_quest()
    stair = QuestStaircase(q, stop_sd=0.05, method="mean")
    obs = observer(-1.7)
    for _ in range(1000):  # a bound for the test itself
        if stair.finished:
            break
        x = stair.next_intensity()
        assert x == q.mean()
        stair.update(x, obs.respond(10**x, rng))
    assert stair.finished and q.sd() <= 0.05
    assert q.n_trials < 100


def test_staircase_cap_ends_unattainable_sd(rng):
    # Threshold above the hardware maximum: every trial at the bound, "no" answers stop informing,
    # the SD stays large; n_trials caps the run.
    q = make_quest(t_guess=-1.0, max_intensity=-1.5)
    stair = QuestStaircase(q, n_trials=200, stop_sd=0.01)
    obs = observer(-0.5)
    while not stair.finished:
        x = stair.next_intensity()
        assert x == -1.5
        stair.update(x, obs.respond(10**x, rng))
    assert q.n_trials == 200 and q.sd() > 0.01


def test_staircase_counts_resumed_trials(rng):
    q = run(make_quest(), observer(-1.7), 15, rng)
    stair = QuestStaircase(Quest.from_dict(q.to_dict()), n_trials=20)
    assert not stair.finished
    for _ in range(5):
        stair.update(stair.next_intensity(), 1)
    assert stair.finished and stair.quest.n_trials == 20


def test_staircase_properties():
    stair = QuestStaircase(make_quest(), n_trials=5, stop_sd=0.1, method="mode")
    assert (stair.n_trials, stair.stop_sd, stair.method) == (5, 0.1, "mode")
    assert stair.next_intensity() == stair.quest.mode()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({}, r"n_trials=None, stop_sd=None: give n_trials and/or stop_sd"),
        ({"n_trials": 0}, r"n_trials=0: must be an integer >= 1"),
        ({"n_trials": 2.0}, r"n_trials=2.0: must be an integer >= 1"),
        ({"n_trials": True}, r"n_trials=True: must be an integer >= 1"),
        ({"stop_sd": 0.0}, r"stop_sd=0.0: must be finite and > 0"),
        ({"stop_sd": math.nan}, r"stop_sd=nan: must be finite and > 0"),
        ({"stop_sd": math.inf}, r"stop_sd=inf: must be finite and > 0"),
        ({"stop_sd": "0.1"}, r"stop_sd='0.1': must be a real number"),
        ({"n_trials": 20, "method": "best"}, r"method='best': must be one of"),
    ],
)
def test_staircase_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        QuestStaircase(make_quest(), **kwargs)


def test_staircase_rejects_non_quest():
    with pytest.raises(TypeError, match=r"quest=None: must be a quest.Quest"):
        QuestStaircase(None, n_trials=20)
