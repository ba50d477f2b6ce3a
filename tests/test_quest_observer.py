"""quest.SimulatedYesNoObserver and the Yes/No Weibull it shares with QuestPlus and Quest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quest import Quest, SimulatedYesNoObserver, p_yes, p_yes_at_threshold


def test_p_yes_definition():
    obs = SimulatedYesNoObserver(0.02, beta=3.6, gamma=0.02, lapse=0.01)
    # gamma + (1 - gamma - lapse)(1 - exp(-(c/T)**beta)):
    assert obs.p_yes(0.0) == pytest.approx(0.02, abs=1e-16)  # c = 0: the false-alarm rate (1 - lapse - (1-gamma-lapse) rounds)
    assert obs.p_yes(0.02) == pytest.approx(0.02 + 0.97 * (1 - math.exp(-1)), rel=1e-15)  # c = T
    assert obs.p_yes(0.04) == pytest.approx(0.02 + 0.97 * (1 - math.exp(-(2**3.6))), rel=1e-15)
    assert obs.p_yes(10.0) == pytest.approx(0.99, abs=1e-15)  # 1 - lapse
    np.testing.assert_allclose(obs.p_yes([0.0, 0.02]), [0.02, 0.02 + 0.97 * (1 - math.exp(-1))])
    assert obs.log10_threshold == pytest.approx(math.log10(0.02))
    assert p_yes_at_threshold(false_alarm_rate=0.02, lapse_rate=0.01) == pytest.approx(0.02 + 0.97 * (1 - math.exp(-1)))


def test_respond_frequency_matches_p_yes(rng):
    # 20,000 Bernoulli draws: the SE of the frequency is sqrt(p(1-p)/n) = 0.0034 at p = 0.63.
    obs = SimulatedYesNoObserver(0.02, beta=3.6, gamma=0.02, lapse=0.01)
    answers = [obs.respond(0.02, rng) for _ in range(20_000)]
    assert all(type(a) is bool for a in answers)
    assert np.mean(answers) == pytest.approx(obs.p_yes(0.02), abs=4 * 0.0034)


def test_respond_uses_only_the_given_rng():
    obs = SimulatedYesNoObserver(0.02, beta=3.6, gamma=0.02, lapse=0.01)
    a = [obs.respond(0.02, np.random.default_rng(7)) for _ in range(5)]
    b = [obs.respond(0.02, np.random.default_rng(7)) for _ in range(5)]
    assert a == b
    g1, g2 = np.random.default_rng(3), np.random.default_rng(3)
    seq1 = [obs.respond(0.021, g1) for _ in range(50)]
    seq2 = [bool(g2.random() < obs.p_yes(0.021)) for _ in range(50)]  # one draw per answer
    assert seq1 == seq2


def test_observer_equals_quest_psychometric_function():
    # With QUEST's delta = lapse/(1 - gamma) and p_threshold = p_yes(T), QUEST's table is the
    # observer's function in log10 units (up to the table's threshold interpolation, ~1e-5).
    gamma, lapse, beta, log_t = 0.02, 0.01, 3.6, -1.7
    obs = SimulatedYesNoObserver(10**log_t, beta=beta, gamma=gamma, lapse=lapse)
    q = Quest(log_t, 1.0, p_threshold=p_yes_at_threshold(false_alarm_rate=gamma, lapse_rate=lapse),
              beta=beta, delta=lapse / (1 - gamma), gamma=gamma)
    x = np.linspace(-1.0, 1.0, 41)
    np.testing.assert_allclose(q.p_yes(x), obs.p_yes(10 ** (log_t + x)), atol=5e-5)
    np.testing.assert_allclose(
        p_yes(log_t + x, threshold=log_t, slope=beta, false_alarm_rate=gamma, lapse_rate=lapse),
        obs.p_yes(10 ** (log_t + x)),
        rtol=1e-12,
    )


def test_p_yes_rejects_unknown_scale():
    with pytest.raises(ValueError, match=r"scale='dB': must be one of 'log10', 'linear'"):
        p_yes(0.0, threshold=0.0, slope=1.0, false_alarm_rate=0.0, lapse_rate=0.0, scale="dB")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"threshold": 0.0}, r"threshold=0.0: must be > 0 \(a linear contrast\)"),
        ({"threshold": math.nan}, r"threshold=nan: must be finite"),
        ({"threshold": "0.1"}, r"threshold='0.1': must be a real number"),
        ({"beta": -3.6}, r"beta=-3.6: must be > 0"),
        ({"gamma": 1.0}, r"gamma=1.0: must be in \[0, 1\)"),
        ({"gamma": -0.1}, r"gamma=-0.1: must be in \[0, 1\)"),
        ({"lapse": 1.5}, r"lapse=1.5: must be in \[0, 1\)"),
        ({"gamma": 0.5, "lapse": 0.5}, r"gamma=0.5, lapse=0.5: gamma \+ lapse must be < 1"),
    ],
)
def test_validation(kwargs, match):
    args = {"threshold": 0.02, "beta": 3.6, "gamma": 0.02, "lapse": 0.01, **kwargs}
    with pytest.raises(ValueError, match=match):
        SimulatedYesNoObserver(args.pop("threshold"), **args)


def test_keyword_only():
    with pytest.raises(TypeError):
        SimulatedYesNoObserver(0.02, 3.6, 0.02, 0.01)  # type: ignore[misc]


def test_respond_errors(rng):
    obs = SimulatedYesNoObserver(0.02, beta=3.6, gamma=0.02, lapse=0.01)
    with pytest.raises(TypeError, match=r"rng=.*: must be a numpy.random.Generator"):
        obs.respond(0.02, np.random.RandomState(0))
    with pytest.raises(TypeError, match=r"rng=None: must be a numpy.random.Generator"):
        obs.respond(0.02, None)
    with pytest.raises(ValueError, match=r"contrast=-0.1: must be >= 0"):
        obs.respond(-0.1, rng)
    with pytest.raises(ValueError, match=r"contrast=nan: must be finite"):
        obs.respond(math.nan, rng)
    with pytest.raises(ValueError, match=r"contrast=.*: must be finite and >= 0"):
        obs.p_yes([0.1, -0.1])
