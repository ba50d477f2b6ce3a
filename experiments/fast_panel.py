"""A simulated panel's Yes/No sessions without building or drawing a stimulus: the coverage benchmark's fast path.

:func:`experiments.session.simulate_panel` runs every trial through the real runner: the stimulus
is built (``stimuli.csf`` / ``stimuli.masking``), rendered offscreen, answered by the simulated
observer and logged (about 40 ms a trial on 2 cores).  Measuring how often the fit's intervals
cover the truth needs hundreds of panels; :func:`fast_panel` runs the same sessions in memory:

- the same conditions (:func:`experiments.yesno.plan_conditions`; masking: the mask contrasts from
  the participant's own CSF sessions, as ``csf_threshold_source = "participant"``, or the model's;
  the same :meth:`~experiments.yesno.StimulusFactory.preflight` bounds), the same schedule
  (:func:`experiments.design.yesno_schedule` with the session's key and seed), the same QUEST per
  condition, placement and snapping to QUEST's grid (:func:`experiments.yesno.snap_to_grid`);
- the same observer draw per trial (:func:`experiments.design.trial_rng`, stream
  ``STREAM_OBSERVER``, one uniform) against Eq. (11) of the *commanded* contrast, frequency and mask.

How it differs from the real runner, precisely: the real observer answers the stimulus the
builder achieved, whose contrast and frequency differ from the commanded ones by less than 1e-9
relative (the builders' bisection; ``tests/test_stimuli_*.py``), and a masking trial is answered
with the JND model's pooled visibility, which equals the target pair's Eq. (11) to 1e-13 relative
because the target pair dominates (``tests/test_sessions_observer.py``).  QUEST is updated with the
log10 of the commanded contrast, which lies on its grid like the achieved one (the same grid step).
So the trials are the same unless a uniform draw falls within about 1e-9 of the answer's
probability: ``tests/test_sessions_fast_panel.py`` runs real and fast panels and finds every
intensity equal to 1e-9 and every answer equal.  No stimulus metadata (displacement, light, pair
ratios) and no timestamps are produced: the logs hold the columns the analysis reads.

The logs come back as :class:`analysis.logs.SessionLog` objects in an :class:`analysis.logs.Folder`
(nothing written), for :func:`analysis.fit.fit_logs`.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.logs import Folder, SessionLog
from jnd.perception import PerceptualModel
from quest import Quest, QuestRangeWarning

from .csf_threshold import model_csf_threshold
from .design import STREAM_OBSERVER, STREAM_ORDER, randomisation_key, rng_for, trial_rng, yesno_schedule
from .ids import check_participant
from .observers import SimulatedObserver
from .protocol import CsfProtocol, MaskingProtocol, load_protocol
from .yesno import StimulusFactory, csf_threshold_metadata, masking_csf_thresholds, plan_conditions, snap_to_grid


def _csf_threshold_of(csf_sessions: list[dict], frequency_cpd: float) -> dict:
    """``participant_csf_threshold``'s rule on in-memory staircases: mean over sessions, interpolated in log f."""
    if not csf_sessions:
        raise ValueError("the masking protocol needs the participant's CSF sessions first (csf_threshold_source = "
                         "'participant')")
    per_freq: dict[float, list[float]] = {}
    for session in csf_sessions:
        for f, t in session.items():
            per_freq.setdefault(f, []).append(t)
    freqs = np.array(sorted(per_freq))
    log_t = np.array([float(np.mean(per_freq[f])) for f in freqs])
    f = float(frequency_cpd)
    if not freqs[0] <= f <= freqs[-1]:
        raise ValueError(f"frequency_cpd={f!r}: outside the participant's measured CSF frequencies")
    value = float(np.interp(np.log10(f), np.log10(freqs), log_t))
    return {"value": 10.0**value, "log10_value": value, "frequency_cpd": f, "source": "participant"}


def run_session_fast(protocol, *, participant: str, session: int, seed: int, observer: SimulatedObserver,
                     csf_thresholds: dict | None = None, preflight_cache: dict | None = None):
    """One Yes/No session in memory (module docstring).

    ``csf_thresholds``: masking, ``{frequency_cpd: threshold}`` (:func:`experiments.yesno.plan_conditions`).
    ``preflight_cache``: a dict reused across sessions: the preflight of the same conditions (a pure
    function of them) is then built once.

    Returns
    -------
    log : analysis.logs.SessionLog
    thresholds : dict
        CSF sessions: ``{commanded frequency: log10 T}`` of each measured condition (QuestMean -
        x_threshold), what a later masking session's mask contrasts are scaled by.
    """
    p = protocol
    key = randomisation_key(protocol_sha256=p.sha256, task=p.task, participant=participant, session=session)
    plans = plan_conditions(p, csf_thresholds=csf_thresholds)
    schedule = yesno_schedule([c.id for c in plans], [c.dummy for c in plans], [c.n_trials for c in plans],
                              order=p.session.order, rng=rng_for(key, seed, STREAM_ORDER))
    factory = StimulusFactory(p, p.display.display(), viewport_px=p.simulation.viewport_px,
                              compact=p.simulation.compact)
    if isinstance(p, MaskingProtocol):  # builds each condition once, at its largest contrast
        cache = {} if preflight_cache is None else preflight_cache
        key_plans = (p.source, tuple(plans))
        if key_plans not in cache:
            cache[key_plans] = factory.preflight(plans, adjust=True)
        plans = cache[key_plans]
    by_id = {c.id: c for c in plans}
    quests = {c.id: Quest.from_params(c.quest_params(p.quest)) for c in plans}
    snap = p.simulation.snap_to_grid
    rows = []
    for k, cid in enumerate(schedule, start=1):
        plan, q = by_id[cid], quests[cid]
        x_cmd = q.next_intensity(p.quest.method)
        c_cmd = 10.0 ** (snap_to_grid(x_cmd, q) if snap else x_cmd)
        mask = plan.mask_contrast if plan.mask_contrast is not None else 0.0
        yes = observer.respond(c_cmd, mask_contrast=mask, frequency_cpd=plan.frequency_cpd,
                               rng=trial_rng(key, seed, STREAM_OBSERVER, k))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QuestRangeWarning)
            used = q.update(math.log10(c_cmd), int(yes))
        rows.append((k, cid, int(plan.dummy), plan.frequency_cpd, plan.mask_contrast, c_cmd, used, int(yes)))
    trials = pd.DataFrame(rows, columns=["trial", "condition", "dummy", "frequency_cpd", "mask_contrast",
                                         "contrast_achieved", "intensity_used", "response"])
    trials["dummy"] = trials["dummy"].astype(bool)
    trials["response"] = trials["response"].astype(bool)
    trials["mask_contrast"] = pd.to_numeric(trials["mask_contrast"], errors="coerce")
    sidecar = {"schema_version": 1, "task": p.task, "participant": participant, "session": session,
               "completed": True, "state": "completed", "n_trials_logged": len(rows), "seed": seed,
               "randomisation_key": key, "quest": p.quest.to_dict(), "conditions": [c.to_dict() for c in plans],
               "observer": observer.to_dict(), "fast_panel": True}
    sidecar.update(csf_threshold_metadata(csf_thresholds))
    name = f"sub-{participant}_ses-{session}_task-{p.task}_beh.tsv"
    log = SessionLog(tsv=Path(f"<fast panel>/sub-{participant}/ses-{session}/{name}"), participant=participant,
                     session=str(session), task=p.task, sidecar=sidecar, trials=trials)
    thresholds = {}
    if isinstance(p, CsfProtocol):
        thresholds = {c.frequency_cpd: quests[c.id].mean() - quests[c.id].x_threshold for c in plans if not c.dummy}
    return log, thresholds


def fast_panel(protocols, *, participants=5, sessions: int | None = None, seed: int = 0,
               model: PerceptualModel | None = None) -> Folder:
    """Every session of a simulated panel, in memory, as :func:`experiments.session.simulate_panel` runs them.

    Parameters
    ----------
    protocols : sequence of paths or loaded Yes/No protocols
        Run in this order for each participant (csf before masking).
    participants : int or sequence of str
        ``n`` gives ``sim01 .. simNN`` (as ``simulate_panel``).
    sessions : int, optional
        Sessions per participant (default: each protocol's ``sessions_per_participant``).
    seed : int
    model : PerceptualModel, optional
        The simulated observers' model (default: the paper's); false-alarm and lapse rates are each
        protocol's ``[simulation]`` ones.

    Returns
    -------
    analysis.logs.Folder
    """
    model = model or PerceptualModel()
    loaded = [p if isinstance(p, (CsfProtocol, MaskingProtocol)) else load_protocol(p) for p in protocols]
    if isinstance(participants, (int, np.integer)) and not isinstance(participants, bool):
        width = max(2, len(str(int(participants))))
        participants = [f"sim{k:0{width}d}" for k in range(1, int(participants) + 1)]
    logs = []
    preflight_cache: dict = {}
    for participant in (check_participant(p) for p in participants):
        csf_sessions: dict[str, list[dict]] = {}  # task -> per session {frequency: log10 T}
        for protocol in loaded:
            sim = protocol.simulation
            observer = SimulatedObserver(model, false_alarm_rate=sim.false_alarm_rate, lapse_rate=sim.lapse_rate)
            n = protocol.session.sessions_per_participant if sessions is None else int(sessions)
            for s in range(1, n + 1):
                threshold = None
                if isinstance(protocol, MaskingProtocol):
                    st = protocol.stimulus
                    own = csf_sessions.get(st.csf_task, [])
                    threshold = masking_csf_thresholds(protocol, (lambda f: _csf_threshold_of(own, f))
                                                       if st.csf_threshold_source == "participant" else
                                                       (lambda f: model_csf_threshold(model, f)))
                log, thresholds = run_session_fast(protocol, participant=participant, session=s, seed=seed,
                                                   observer=observer, csf_thresholds=threshold,
                                                   preflight_cache=preflight_cache)
                logs.append(log)
                if isinstance(protocol, CsfProtocol):
                    csf_sessions.setdefault(protocol.task, []).append(thresholds)
    return Folder(tuple(logs))
