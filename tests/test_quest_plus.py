"""quest.QuestPlus against the questplus package (test-only reference), and its own contract."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import questplus  # the reference (pyproject's test extra); a missing reference is a failure, not a skip

from quest import PARAMETERS, QuestPlus, SimulatedYesNoObserver, p_yes

GAMMA, LAPSE, BETA = 0.02, 0.01, 3.6


def reference(stimuli, thresholds, slopes, fas, lapses, *, prior=None, scale="log10"):
    """questplus.QuestPlus on the same domains (outcome 'Yes' first: its likelihood is p_yes)."""
    ref_prior = None
    if prior is not None:
        names = {"threshold": "threshold", "slope": "slope", "false_alarm_rate": "lower_asymptote", "lapse_rate": "lapse_rate"}
        ref_prior = {names[k]: v for k, v in prior.items()}
    return questplus.QuestPlus(
        stim_domain=dict(intensity=stimuli),
        param_domain=dict(threshold=thresholds, slope=slopes, lower_asymptote=fas, lapse_rate=lapses),
        outcome_domain=dict(response=["Yes", "No"]),
        prior=ref_prior,
        func="weibull",
        stim_scale=scale,
    )


CASES = {
    # threshold x slope x lapse, false alarms fixed; uniform prior; log10 contrast
    "log10-uniform": dict(
        stimuli=np.linspace(-3.0, 0.0, 31),
        thresholds=np.linspace(-2.5, -0.5, 21),
        slopes=np.geomspace(1.0, 10.0, 9),
        fas=[GAMMA],
        lapses=[0.0, 0.01, 0.03],
        prior=None,
        scale="log10",
        truth=-1.6,
    ),
    # all four free, a Gaussian prior on threshold and a log-normal-ish one on slope
    "log10-prior-four-free": dict(
        stimuli=np.linspace(-2.5, -0.5, 21),
        thresholds=np.linspace(-2.2, -0.8, 15),
        slopes=np.array([1.5, 2.5, 3.5, 5.0, 7.0]),
        fas=[0.0, 0.02, 0.05],
        lapses=[0.0, 0.02],
        prior={
            "threshold": np.exp(-0.5 * ((np.linspace(-2.2, -0.8, 15) + 1.5) / 0.4) ** 2),
            "slope": np.array([0.5, 1.0, 2.0, 1.0, 0.5]),
        },
        scale="log10",
        truth=-1.3,
    ),
    # linear contrast
    "linear": dict(
        stimuli=np.geomspace(0.002, 0.5, 25),
        thresholds=np.geomspace(0.005, 0.2, 17),
        slopes=np.array([1.0, 2.0, 3.0, 4.0, 6.0]),
        fas=[GAMMA],
        lapses=[0.0, 0.01, 0.04],
        prior={"lapse_rate": [3.0, 2.0, 1.0]},
        scale="linear",
        truth=math.log10(0.03),
    ),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_agrees_with_questplus_trial_by_trial(name, rng):
    c = CASES[name]
    ref = reference(c["stimuli"], c["thresholds"], c["slopes"], c["fas"], c["lapses"], prior=c["prior"], scale=c["scale"])
    ours = QuestPlus(
        c["stimuli"],
        thresholds=c["thresholds"],
        slopes=c["slopes"],
        false_alarm_rates=c["fas"],
        lapse_rates=c["lapses"],
        prior=c["prior"],
        scale=c["scale"],
    )
    np.testing.assert_allclose(ours.prior, ref.prior.values, rtol=1e-13, atol=0)
    obs = SimulatedYesNoObserver(10 ** c["truth"], beta=BETA, gamma=GAMMA, lapse=LAPSE)
    for trial in range(40):
        x_ref = ref.next_stim["intensity"]
        x = ours.next_stimulus()
        assert x == x_ref, f"trial {trial}: next stimulus {x} != questplus {x_ref}"
        contrast = 10**x if c["scale"] == "log10" else x
        answer = obs.respond(contrast, rng)
        ref.update(stim=dict(intensity=x_ref), outcome=dict(response="Yes" if answer else "No"))
        ours.update(x, answer)
        est, ref_est = ours.mean(), ref.param_estimate
        assert est.threshold == pytest.approx(ref_est["threshold"], abs=1e-6)
        assert est.slope == pytest.approx(ref_est["slope"], abs=1e-6)
        assert est.false_alarm_rate == pytest.approx(ref_est["lower_asymptote"], abs=1e-6)
        assert est.lapse_rate == pytest.approx(ref_est["lapse_rate"], abs=1e-6)
    np.testing.assert_allclose(ours.posterior, ref.posterior.values, rtol=1e-9, atol=1e-15)
    for ours_name, ref_name in zip(PARAMETERS, ("threshold", "slope", "lower_asymptote", "lapse_rate")):
        np.testing.assert_allclose(ours.marginal(ours_name), ref.marginal_posterior[ref_name], rtol=1e-9, atol=1e-15)


def test_agrees_with_questplus_on_a_fixed_answer_sequence():
    # Not the placed stimuli: an arbitrary (stimulus, answer) sequence; posteriors and the stimulus
    # each would place next must still agree.
    stimuli = np.linspace(-3.0, 0.0, 16)
    thresholds, slopes = np.linspace(-2.5, -0.5, 11), np.array([2.0, 3.5, 6.0])
    ref = reference(stimuli, thresholds, slopes, [0.02], [0.0, 0.02])
    ours = QuestPlus(stimuli, thresholds=thresholds, slopes=slopes, false_alarm_rates=[0.02], lapse_rates=[0.0, 0.02])
    sequence = [(0, 0), (15, 1), (7, 0), (9, 1), (8, 1), (8, 0), (6, 0), (10, 1), (3, 1), (12, 0)]
    for k, answer in sequence:
        ref.update(stim=dict(intensity=stimuli[k]), outcome=dict(response="Yes" if answer else "No"))
        ours.update(stimuli[k], answer)
        assert ours.next_stimulus() == ref.next_stim["intensity"]
        assert ours.mean().threshold == pytest.approx(ref.param_estimate["threshold"], abs=1e-6)
        assert ours.mean().slope == pytest.approx(ref.param_estimate["slope"], abs=1e-6)


def test_psychometric_function_is_questplus_weibull():
    from questplus.psychometric_function import weibull

    x = np.linspace(-3, 0, 7)
    for scale, xs, t in (("log10", x, -1.5), ("linear", 10**x, 10**-1.5)):
        ref = weibull(intensity=xs, threshold=t, slope=3.6, lower_asymptote=0.02, lapse_rate=0.01, scale=scale).values.squeeze()
        ours = p_yes(xs, threshold=t, slope=3.6, false_alarm_rate=0.02, lapse_rate=0.01, scale=scale)
        np.testing.assert_array_equal(ours, ref)
    # and the form gamma + (1 - gamma - lapse)(1 - exp(-(c/T)**beta)) at c = T:
    assert p_yes(0.1, threshold=0.1, slope=3.6, false_alarm_rate=0.02, lapse_rate=0.01, scale="linear") == pytest.approx(
        0.02 + 0.97 * (1 - math.exp(-1))
    )


def test_200_trials_on_the_40x40x20x4_grid_recover_the_threshold(rng):
    # The size: 40 stimuli x 40 thresholds x 20 slopes x 4 lapse rates, 200 trials (their time is
    # benchmarks/bench_quest.py's, not a test's).
    qp = QuestPlus(
        np.linspace(-3, 0, 40),
        thresholds=np.linspace(-2.8, -0.5, 40),
        slopes=np.geomspace(1, 12, 20),
        false_alarm_rates=[GAMMA],
        lapse_rates=[0.0, 0.01, 0.02, 0.05],
    )
    obs = SimulatedYesNoObserver(10**-1.5, beta=BETA, gamma=GAMMA, lapse=LAPSE)
    for _ in range(200):
        x = qp.next_stimulus()
        qp.update(x, obs.respond(10**x, rng))
    assert qp.posterior.sum() == pytest.approx(1.0)
    assert abs(qp.mean().threshold - -1.5) < 0.1


# ------------------------------------------------------------------------------ own contract
def small(**kw) -> QuestPlus:
    args = dict(thresholds=[-2.0, -1.5, -1.0], slopes=[2.0, 4.0], false_alarm_rates=[0.02], lapse_rates=[0.0, 0.02])
    args.update(kw)
    return QuestPlus(kw.pop("stimuli", [-2.5, -2.0, -1.5, -1.0, -0.5]), **{k: v for k, v in args.items() if k != "stimuli"})


def test_hand_computed_posterior():
    # Uniform prior over T in {-2, -1.5, -1}, beta in {2, 4}, gamma 0.02, lapse 0: after "yes" at
    # x = -1.5 the posterior is p_yes(-1.5 | T, beta) normalised, with
    # p_yes = 1 - 0.98 exp(-10**(beta (x - T))): T = -1.5 gives 1 - 0.98/e for both betas.
    qp = small(lapse_rates=[0.0])
    qp.update(-1.5, True)
    like = np.array([[1 - 0.98 * math.exp(-(10 ** (b * (-1.5 - t))))] for t in (-2.0, -1.5, -1.0) for b in (2.0, 4.0)]).reshape(3, 2)
    np.testing.assert_allclose(qp.posterior[:, :, 0, 0], like / like.sum(), rtol=1e-13)
    assert like[1, 0] == pytest.approx(1 - 0.98 / math.e)
    assert qp.mean().threshold == pytest.approx(float(np.sum(like.sum(axis=1) * [-2.0, -1.5, -1.0]) / like.sum()), rel=1e-13)
    assert qp.trials == [(-1.5, 1)] and qp.n_trials == 1


def test_mode_sd_marginal_and_grids():
    qp = small()
    for x, r in [(-1.5, 1), (-2.0, 0), (-1.0, 1), (-1.5, 0)]:
        qp.update(x, r)
    post = qp.posterior
    idx = np.unravel_index(np.argmax(post), post.shape)
    assert qp.mode().threshold == qp.grid("threshold")[idx[0]]
    assert qp.mode().slope == qp.grid("slope")[idx[1]]
    m = qp.marginal("slope")
    assert m.sum() == pytest.approx(1.0)
    mu = float(np.sum(m * [2.0, 4.0]))
    assert qp.sd().slope == pytest.approx(math.sqrt(float(np.sum(m * ([2.0, 4.0] - np.array(mu)) ** 2))))
    assert qp.sd().false_alarm_rate == 0.0  # fixed
    assert qp.scale == "log10" and qp.stimuli.size == 5
    assert "n_trials=4" in repr(qp)


def test_array_prior_and_entropies():
    prior = np.ones((3, 2, 1, 2))
    prior[0] = 0.0  # rule out T = -2
    qp = small(prior=prior)
    assert qp.marginal("threshold")[0] == 0.0
    h = qp.expected_entropies()
    assert h.shape == (5,) and np.all(np.isfinite(h))
    assert np.all(h <= np.log(8) + 1e-12)  # 8 parameter points with mass: at most log 8 nats
    assert qp.next_stimulus() == qp.stimuli[int(np.argmin(h))]


def test_replay_and_json_round_trip(rng):
    qp = small(prior={"threshold": [1.0, 2.0, 1.0]})
    obs = SimulatedYesNoObserver(10**-1.4, beta=BETA, gamma=GAMMA, lapse=LAPSE)
    for _ in range(25):
        x = qp.next_stimulus()
        qp.update(x, obs.respond(10**x, rng))
    data = json.loads(json.dumps(qp.to_dict()))
    assert data["schema_version"] == 1 and data["type"] == "quest.QuestPlus"
    back = QuestPlus.from_dict(data)
    assert back == qp
    assert back.posterior.tobytes() == qp.posterior.tobytes()
    assert back.next_stimulus() == qp.next_stimulus()
    again = QuestPlus.replay(qp.trials, [-2.5, -2.0, -1.5, -1.0, -0.5], thresholds=[-2.0, -1.5, -1.0], slopes=[2.0, 4.0],
                             false_alarm_rates=[0.02], lapse_rates=[0.0, 0.02], prior={"threshold": [1.0, 2.0, 1.0]})
    assert again == qp
    assert qp != small()
    assert qp != "x"


def test_update_accepts_rounded_stimulus():
    qp = small()
    qp.update(-1.5 + 1e-14, 1)  # a value read back from a log, within 1e-12
    assert qp.trials == [(-1.5, 1)]


@pytest.mark.parametrize(
    ("stimulus", "response", "match"),
    [
        (-1.7, 1, r"stimulus=-1.7: must be one of the stimulus grid's values"),
        (math.nan, 1, r"stimulus=nan: must be a real number on the stimulus grid"),
        (True, 1, r"stimulus=True: must be a real number on the stimulus grid"),
        ("-1.5", 1, r"stimulus='-1.5': must be a real number"),
        (-1.5, 2, r"response=2: must be 0, 1, True or False"),
        (-1.5, "No", r"response='No': must be 0, 1, True or False"),
    ],
)
def test_update_errors(stimulus, response, match):
    qp = small()
    with pytest.raises(ValueError, match=match):
        qp.update(stimulus, response)
    assert qp.n_trials == 0


def test_impossible_answer_is_an_error_and_leaves_state():
    # gamma = lapse = 0 and a stimulus far above every threshold: "no" has probability 0.
    qp = QuestPlus([-1.0, 3.0], thresholds=[-1.0, -0.5], slopes=[4.0], false_alarm_rates=[0.0], lapse_rates=[0.0])
    before = qp.posterior
    with pytest.raises(ValueError, match=r"response=0 at stimulus=3.0 has probability 0 under every parameter point"):
        qp.update(3.0, 0)
    np.testing.assert_array_equal(qp.posterior, before)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"scale": "dB"}, r"scale='dB': must be one of 'log10', 'linear'"),
        ({"stimuli": []}, r"stimuli=\[\]: must be a non-empty 1-D sequence"),
        ({"stimuli": [[1.0, 2.0]]}, r"stimuli=.*: must be a non-empty 1-D sequence"),
        ({"stimuli": [1.0, math.inf]}, r"stimuli=.*: must be finite"),
        ({"stimuli": [1.0, 1.0]}, r"stimuli=.*: must not contain duplicates"),
        ({"stimuli": ["a"]}, r"stimuli=\['a'\]: must be a 1-D sequence of real numbers"),
        ({"stimuli": [-1.0, 0.5], "scale": "linear", "thresholds": [0.1]}, r"stimuli=.*: must be >= 0 with scale='linear'"),
        ({"scale": "linear", "stimuli": [0.1], "thresholds": [0.0, 0.1]}, r"thresholds=.*: must be > 0"),
        ({"slopes": [0.0, 2.0]}, r"slopes=.*: must be > 0"),
        ({"false_alarm_rates": [1.0]}, r"false_alarm_rates=.*: must be in \[0, 1\)"),
        ({"lapse_rates": [-0.1]}, r"lapse_rates=.*: must be in \[0, 1\)"),
        ({"false_alarm_rates": [0.6], "lapse_rates": [0.5]}, r"max false-alarm rate \+ max lapse rate must be < 1"),
        ({"prior": {"beta": [1, 2]}}, r"prior keys \['beta'\]: must be among"),
        ({"prior": {"slope": [1.0]}}, r"prior\['slope'\]: shape \(1,\) must be \(2,\)"),
        ({"prior": {"slope": [1.0, -1.0]}}, r"prior\['slope'\]=.*: must be finite and >= 0"),
        ({"prior": {"slope": ["a", "b"]}}, r"prior\['slope'\]=.*: must be real numbers"),
        ({"prior": np.ones((3, 2))}, r"prior: shape \(3, 2\) must be \(3, 2, 1, 2\)"),
        ({"prior": -np.ones((3, 2, 1, 2))}, r"prior: weights must be finite and >= 0"),
        ({"prior": np.zeros((3, 2, 1, 2))}, r"prior: weights must not all be 0"),
        ({"prior": "flat"}, r"prior='flat': must be None, a dict or an array"),
    ],
)
def test_constructor_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        small(**kwargs)


def test_name_validation():
    qp = small()
    with pytest.raises(ValueError, match=r"name='beta': must be one of 'threshold', 'slope'"):
        qp.marginal("beta")
    with pytest.raises(ValueError, match=r"name='gamma': must be one of"):
        qp.grid("gamma")


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(schema_version=0), r"schema_version=0: must be 1"),
        (lambda d: d.update(type="quest.Quest"), r"type='quest.Quest': must be 'quest.QuestPlus'"),
        (lambda d: d.pop("trials"), r"keys=.*: must be exactly"),
        (lambda d: d["settings"].update(bogus=1), r"settings: .*bogus"),
        (lambda d: d.update(settings=[]), r"settings=\[\]: must be a dict"),
        (lambda d: d.update(trials="none"), r"trials='none': must be a list of \[stimulus, response\] pairs"),
        (lambda d: d.update(trials=[[-1.5]]), r"trials\[0\]=\[-1.5\]: must be a \(stimulus, response\) pair"),
    ],
)
def test_from_dict_errors(mutate, match):
    data = small().to_dict()
    mutate(data)
    with pytest.raises(ValueError, match=match):
        QuestPlus.from_dict(data)


def test_from_dict_rejects_non_dict():
    with pytest.raises(ValueError, match=r"data=None: must be a dict written by QuestPlus.to_dict"):
        QuestPlus.from_dict(None)
