"""A QUEST run with a stopping rule: a fixed number of trials and/or a target posterior SD."""

from __future__ import annotations

import math

from checks import integer, real
from quest.quest import Method, Quest, check_method


class QuestStaircase:
    """Drive a :class:`quest.Quest` until a stopping rule is met.

    Parameters
    ----------
    quest : Quest
        The staircase state; it may already hold trials (a resumed session): ``n_trials`` counts
        them too.
    n_trials : int or None
        Stop once the quest holds this many trials (>= 1).
    stop_sd : float or None, log10 units
        Stop once the posterior SD (QuestSd) is at most this (> 0).
    method : {"quantile", "mean", "mode"}
        Placement rule of :meth:`next_intensity`.

    Notes
    -----
    At least one of ``n_trials`` and ``stop_sd`` is required; with both, the run ends at whichever
    comes first.  ``stop_sd`` alone ends only when the posterior narrows, which it may never do
    (e.g. a threshold above ``max_intensity``: every trial is then at the bound and "no" answers
    stop being informative), so give ``n_trials`` as a cap in real sessions.

    Examples
    --------
    >>> q = Quest(-1.5, 0.5, p_threshold=0.63, beta=3.6, delta=0.01, gamma=0.02)
    >>> run = QuestStaircase(q, n_trials=20)
    >>> while not run.finished:
    ...     x = run.next_intensity()
    ...     _ = run.update(x, x > -1.6)
    >>> q.n_trials
    20
    """

    def __init__(
        self,
        quest: Quest,
        *,
        n_trials: int | None = None,
        stop_sd: float | None = None,
        method: Method = "quantile",
    ) -> None:
        if not isinstance(quest, Quest):
            raise TypeError(f"quest={quest!r}: must be a quest.Quest")
        if n_trials is None and stop_sd is None:
            raise ValueError(
                "n_trials=None, stop_sd=None: give n_trials and/or stop_sd, "
                "otherwise the staircase never stops"
            )
        n_trials = integer("n_trials", n_trials, lo=1, strict=True, allow_none=True)
        if stop_sd is not None:
            value = real("stop_sd", stop_sd)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"stop_sd={stop_sd!r}: must be finite and > 0 (or None)")
            stop_sd = value
        self._quest = quest
        self._n_trials = n_trials
        self._stop_sd = stop_sd
        self._method = check_method(method)

    @property
    def quest(self) -> Quest:
        """The staircase state."""
        return self._quest

    @property
    def n_trials(self) -> int | None:
        """The trial-count stopping rule."""
        return self._n_trials

    @property
    def stop_sd(self) -> float | None:
        """The posterior-SD stopping rule, log10 units."""
        return self._stop_sd

    @property
    def method(self) -> str:
        """The placement rule."""
        return self._method

    @property
    def finished(self) -> bool:
        """Whether a stopping rule is met."""
        if self._n_trials is not None and self._quest.n_trials >= self._n_trials:
            return True
        return self._stop_sd is not None and self._quest.sd() <= self._stop_sd

    def next_intensity(self) -> float:
        """The intensity to test next (log10); RuntimeError once :attr:`finished`."""
        self._check_running()
        return self._quest.next_intensity(self._method)

    def update(self, intensity: float, response) -> float:
        """Record one trial (see :meth:`quest.Quest.update`); RuntimeError once :attr:`finished`."""
        self._check_running()
        return self._quest.update(intensity, response)

    def _check_running(self) -> None:
        if self.finished:
            raise RuntimeError(
                f"the staircase is finished after {self._quest.n_trials} trials "
                f"(n_trials={self._n_trials!r}, stop_sd={self._stop_sd!r}, sd={self._quest.sd():.4g})"
            )
