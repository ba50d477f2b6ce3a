"""Golden values from Psychtoolbox itself: QuestCreate/QuestQuantile/QuestUpdate/QuestMean/QuestSd/
QuestMode and QuestBetaAnalysis (its QuestBetaAnalysis1 core), Psychtoolbox-3 Quest folder, run under
GNU Octave 7.3.0 on the same deterministic answer rule as below, numbers printed with %.17g.

Answer rule (no random numbers, so both sides see the same answers): at trial k (0-based) the next
intensity is the default quantile (QuestQuantile(q)); the answer is ``x > truth`` except on every
7th trial (k % 7 == 0), where it is ``x > truth + 0.05``.

The Octave script, for the record (the Quest*.m files are Psychtoolbox's, not part of this repo)::

    q=QuestCreate(tGuess,tGuessSd,pThreshold,beta,delta,gamma,grain[,range]);
    for k=0:n-1
      x=QuestQuantile(q);
      if mod(k,7), r = x > truth; else, r = x > truth + 0.05; end
      q=QuestUpdate(q,x,r);
    end
    QuestMean(q), QuestSd(q), QuestMode(q), QuestQuantile(q,[0.1 0.5 0.9])
"""

from __future__ import annotations

import pytest

from quest import Quest, beta_analysis

CASES = {
    # The paper's 20-trial Yes/No run: false alarms 0.02, delta = 0.01/0.98, p_threshold = p_yes(T).
    "yes-no-20": dict(
        quest=(-1.5, 0.75, dict(p_threshold=0.63316, beta=3.6, delta=0.0102, gamma=0.02, grain=0.01)),
        truth=-1.72,
        n=20,
        quantile_order=0.506015874873467,
        x_threshold=1.7920026675502413e-07,
        placements=[
            -1.4936992426333668, -1.9453331048742948, -1.6450836308402605, -1.7550630257914108,
            -1.6539045731344919, -1.701053993311334, -1.7359627121495926, -1.6926024466394187,
            -1.6533155718278736, -1.6747826835340698, -1.6923620406989566, -1.7075281373966655,
            -1.7211314457327036, -1.701547964449897, -1.7127808580279289, -1.6958481099680678,
            -1.7058164777483389, -1.7148980249274819, -1.7229272540062472, -1.7103331134503938,
        ],
        mean=-1.7118710200729803,
        sd=0.039101753071594393,
        mode=-1.72,
        quantiles=(-1.7660941953505218, -1.7182382535073231, -1.6658903480632299),
        beta=(8.0007317611659907, -1.7100438081501546, 0.010995244580761317, 4.1667826288558585),
    ),
    # 2AFC with Psychtoolbox's usual settings, range 5.
    "2afc-80": dict(
        quest=(-1.0, 2.0, dict(p_threshold=0.82, beta=3.5, delta=0.01, gamma=0.5, grain=0.01, range=5.0)),
        truth=-1.31,
        n=80,
        quantile_order=0.58979246721529532,
        x_threshold=0.0048435434738648185,
        placements=[
            -0.64766114716638845, -1.1065884903256704, -1.4745114052340735, -0.58112106731074809,
            -0.83140090799607114, -0.98213089606120363, -1.0821746240541079, -1.1518794830654411,
        ],
        mean=-1.3035820158519007,
        sd=0.03039870564058381,
        mode=-1.3100000000000001,
        quantiles=(-1.3465078021035461, -1.3100865150030927, -1.2691998289048514),
        beta=(7.389776608133352, -1.2933429604749445, 0.0097395679763663569, 4.0355428445508741),
    ),
    # Coarse grid (grain 0.2, range 3: 16 steps), shallow function, high false-alarm rate.
    "coarse-40": dict(
        quest=(0.0, 1.0, dict(p_threshold=0.5, beta=2.0, delta=0.02, gamma=0.1, grain=0.2, range=3.0)),
        truth=0.43,
        n=40,
        quantile_order=0.52857154204056156,
        x_threshold=-0.11761579274517626,
        placements=[
            -0.034726991252742062, 0.5305783097346215, 0.20352418089415522, 0.36264275915234873,
            0.52392755446953876, 0.36486129953440349, 0.44901697509924082, 0.34901537231901902,
        ],
        mean=0.49436119704577636,
        sd=0.10326758489035336,
        mode=0.40000000000000002,
        quantiles=(0.23727235359777488, 0.38636342929077816, 0.55964503161812129),
        beta=(14.170153297464646, 0.43077976818213692, 0.010664894149106484, 2.0983702330520639),
    ),
}

TOL = dict(rel=1e-12, abs=1e-13)


@pytest.mark.parametrize("name", sorted(CASES))
def test_same_numbers_as_psychtoolbox(name):
    c = CASES[name]
    t_guess, t_guess_sd, params = c["quest"]
    q = Quest(t_guess, t_guess_sd, **params)
    assert q.quantile_order == pytest.approx(c["quantile_order"], **TOL)
    assert q.x_threshold == pytest.approx(c["x_threshold"], rel=1e-9, abs=1e-15)
    placed = []
    for k in range(c["n"]):
        x = q.next_intensity()
        placed.append(x)
        q.update(x, x > c["truth"] if k % 7 else x > c["truth"] + 0.05)
    assert placed[: len(c["placements"])] == pytest.approx(c["placements"], **TOL)
    assert q.mean() == pytest.approx(c["mean"], **TOL)
    assert q.sd() == pytest.approx(c["sd"], **TOL)
    assert q.mode() == pytest.approx(c["mode"], **TOL)
    assert (q.quantile(0.1), q.quantile(0.5), q.quantile(0.9)) == pytest.approx(c["quantiles"], **TOL)
    res = beta_analysis(q)
    beta, threshold, threshold_sd, beta_sd = c["beta"]
    assert res.beta == pytest.approx(beta, **TOL)
    assert res.threshold == pytest.approx(threshold, **TOL)
    assert res.threshold_sd == pytest.approx(threshold_sd, rel=1e-10)
    assert res.beta_sd == pytest.approx(beta_sd, rel=1e-10)
