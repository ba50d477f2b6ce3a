"""Observer screening as ITU-R BT.500 specifies it (BT.500-13 (2012), Annex 2 §2.3.1, "Screening of the observers").

For every presentation ``j`` (a stimulus under a light; a repeated rating of it by the same
participant is a presentation of its own, BT.500's repetition index ``r``), over the ``N``
participants who rated it:

- mean ``u_j``, standard deviation ``S_j = sqrt(sum (u_ij - u_j)**2 / (N - 1))`` (§2.2.1);
- kurtosis ``beta2_j = m4 / m2**2`` with ``m_x = sum (u_ij - u_j)**x / N``; the scores count as
  normally distributed when ``2 <= beta2_j <= 4``;
- the limits are ``u_j +- 2 S_j`` (normal) or ``u_j +- sqrt(20) S_j`` (not normal); a score
  ``>=`` the upper limit adds one to the participant's ``P``, a score ``<=`` the lower one to ``Q``.

A participant is rejected when ``(P + Q) / n > 0.05`` (``n``: the presentations they rated) **and**
``|P - Q| / (P + Q) < 0.3``: they are often far from the others, on both sides (inconsistent, not
merely biased; a constant bias is what per-participant z-scoring removes).

Our choices, where BT.500 is silent: a presentation on which everyone agrees (``S_j = 0``) flags
nobody (taken literally, ``u >= u_j + 0`` would flag everyone); a presentation rated by fewer than
3 participants flags nobody (no spread to compare with).  With ``N`` raters no score can lie more
than ``(N - 1) / sqrt(N)`` standard deviations from the mean, so with fewer than 6 participants the
test cannot reject anyone (BT.500 asks for at least 15 observers), and with fewer than 22 no score
reaches the ``sqrt(20) S_j`` limit of a presentation judged not normal (4.36 SD at most with 21): such
presentations flag nobody then.  The report says both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

#: BT.500's thresholds.
NORMAL_KURTOSIS = (2.0, 4.0)
OUTSIDE_FRACTION = 0.05
SYMMETRY = 0.3
MIN_PARTICIPANTS_TO_REJECT = 6
#: Fewest raters of a presentation for a score to reach sqrt(20) SD from the mean: (N - 1) / sqrt(N) >= sqrt(20).
MIN_PARTICIPANTS_NOT_NORMAL = 22


@dataclass(frozen=True)
class ParticipantScreening:
    """BT.500's counts for one participant and the verdict."""

    participant: str
    n_presentations: int
    p: int
    q: int
    kept: bool
    reason: str

    @property
    def outside_fraction(self) -> float:
        return (self.p + self.q) / self.n_presentations if self.n_presentations else 0.0

    @property
    def asymmetry(self) -> float | None:
        """``|P - Q| / (P + Q)``; None when ``P + Q = 0``."""
        return abs(self.p - self.q) / (self.p + self.q) if self.p + self.q else None

    def to_dict(self) -> dict:
        return {"participant": self.participant, "kept": self.kept, "n_presentations": self.n_presentations,
                "P": self.p, "Q": self.q, "outside_fraction": self.outside_fraction, "asymmetry": self.asymmetry,
                "reason": self.reason}


@dataclass(frozen=True)
class Screening:
    """The screening of a study: per participant, and what it could detect."""

    method: str
    participants: tuple[ParticipantScreening, ...]
    n_presentations: int
    n_non_normal: int
    note: str = ""

    @property
    def kept(self) -> list[str]:
        return [p.participant for p in self.participants if p.kept]

    @property
    def rejected(self) -> list[str]:
        return [p.participant for p in self.participants if not p.kept]

    def to_dict(self) -> dict:
        return {"method": self.method, "n_presentations": self.n_presentations,
                "n_presentations_not_normal": self.n_non_normal, "kept": self.kept, "rejected": self.rejected,
                "note": self.note, "participants": [p.to_dict() for p in self.participants]}


def presentation_matrix(table: pd.DataFrame, column: str = "rating") -> tuple[np.ndarray, list[str]]:
    """Scores as a (presentations, participants) float array, NaN where a participant did not rate it.

    A presentation is ``(stimulus, light, r)`` with ``r`` the participant's ``r``-th rating of that
    stimulus under that light, in session and trial order.
    """
    t = table.sort_values(["participant", "session", "trial"], kind="stable")
    rep = t.groupby(["participant", "stimulus", "light"]).cumcount()
    wide = t.assign(repeat=rep.to_numpy()).pivot_table(index=["stimulus", "light", "repeat"], columns="participant",
                                                       values=column, aggfunc="first")
    return wide.to_numpy(dtype=float), [str(c) for c in wide.columns]


def bt500_counts(scores: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """``P``, ``Q`` and the number of rated presentations per participant (module docstring).

    Parameters
    ----------
    scores : (n_presentations, n_participants) float
        NaN where a participant did not rate a presentation.

    Returns
    -------
    p, q, n_rated : (n_participants,) int
    n_non_normal : int
        Presentations whose kurtosis is outside [2, 4] (limits at sqrt(20) S).
    """
    u = np.asarray(scores, dtype=float)
    rated = np.isfinite(u)
    n = rated.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nansum(u, axis=1) / n
        dev = np.where(rated, u - mean[:, None], 0.0)
        m2 = (dev**2).sum(axis=1) / n
        m4 = (dev**4).sum(axis=1) / n
        s = np.sqrt((dev**2).sum(axis=1) / (n - 1))
        beta2 = m4 / m2**2
    usable = (n >= 3) & (s > 0)
    normal = (beta2 >= NORMAL_KURTOSIS[0]) & (beta2 <= NORMAL_KURTOSIS[1])
    k = np.where(normal, 2.0, math.sqrt(20.0))
    with np.errstate(invalid="ignore"):
        above = rated & usable[:, None] & (u >= (mean + k * s)[:, None])
        below = rated & usable[:, None] & (u <= (mean - k * s)[:, None])
    return above.sum(axis=0), below.sum(axis=0), rated.sum(axis=0), int((usable & ~normal).sum())


def bt500_screening(table: pd.DataFrame) -> Screening:
    """Screen the participants of a rating table (columns ``participant``, ``session``, ``trial``,
    ``stimulus``, ``light``, ``rating``) by BT.500's beta2 test (module docstring)."""
    scores, names = presentation_matrix(table)
    p, q, n_rated, n_non_normal = bt500_counts(scores)
    out = []
    for name, pi, qi, ni in zip(names, p.tolist(), q.tolist(), n_rated.tolist()):
        frac = (pi + qi) / ni if ni else 0.0
        sym = abs(pi - qi) / (pi + qi) if pi + qi else None
        where = f"{pi + qi} of {ni} ratings ({100 * frac:.1f} %) beyond the limits (P={pi}, Q={qi})"
        if frac > OUTSIDE_FRACTION and sym is not None and sym < SYMMETRY:
            kept, reason = False, f"rejected: {where}, above 5 % and on both sides (|P-Q|/(P+Q) = {sym:.2f} < 0.3)"
        elif frac > OUTSIDE_FRACTION:
            kept, reason = True, (f"kept: {where}, above 5 % but one-sided (|P-Q|/(P+Q) = {sym:.2f} >= 0.3: "
                                  "a consistent bias, not inconsistency)")
        else:
            kept, reason = True, f"kept: {where}, not above 5 %"
        out.append(ParticipantScreening(name, ni, pi, qi, kept, reason))
    n_max = int(np.isfinite(scores).sum(axis=1).max()) if scores.size else 0
    note = ""
    if n_max < MIN_PARTICIPANTS_TO_REJECT:
        note = (f"with at most {n_max} participants per presentation no rating can lie 2 SD from the mean: "
                f"the screening cannot reject anyone below {MIN_PARTICIPANTS_TO_REJECT} (BT.500 asks for >= 15)")
    elif n_non_normal and n_max < MIN_PARTICIPANTS_NOT_NORMAL:
        note = (f"{n_non_normal} presentations are not normal (beta2 outside 2-4); their limit, sqrt(20) SD, cannot be "
                f"reached with at most {n_max} participants per presentation (it needs {MIN_PARTICIPANTS_NOT_NORMAL}): "
                "they flag nobody")
    return Screening("ITU-R BT.500 beta2", tuple(out), int(scores.shape[0]), n_non_normal, note)


def no_screening(table: pd.DataFrame) -> Screening:
    """Every participant kept (``--screening none``)."""
    names = sorted(table["participant"].unique())
    counts = table.groupby("participant").size()
    return Screening("none", tuple(ParticipantScreening(n, int(counts[n]), 0, 0, True, "kept: no screening")
                                   for n in names), 0, 0, "screening turned off (--screening none)")
