"""Randomisation of a session: its seed, the Yes/No trial schedule, the rating order.

Reproducibility.  Everything random in a session comes from one key, the *randomisation key*::

    sha256("jndlab-session\\n{protocol_sha256}\\n{task}\\n{participant}\\n{session}")

combined with the user's ``seed`` (``--seed``, default 0) into ``numpy.random.SeedSequence``
entropy ``[key as a 128-bit integer, seed]``.  Independent streams are spawned from it by a fixed
stream number (:data:`STREAM_ORDER`, :data:`STREAM_OBSERVER`, ...) and, for per-trial draws, the
trial number: the simulated observer's answer to trial ``k`` uses its own generator
(:func:`trial_rng`), so it does not depend on how many trials ran in this process.  Rerunning the
same command (after a crash, or to check a result) therefore gives the same order and, for a
simulated observer, the same answers; a different participant, session, protocol file or seed gives
another order.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

# The key is part of a log's identity, which the analysis checks: its formula lives with the log format.
from analysis.log_format import randomisation_key  # noqa: F401  (re-exported: experiments.design.randomisation_key)

#: Stream numbers of :func:`rng_for`.
STREAM_ORDER = 0
STREAM_OBSERVER = 1
STREAM_RATER = 2
STREAM_DUMMIES = 3


def _entropy(key: str, seed: int) -> list[int]:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r}: must be a whole number >= 0")
    return [int(key[:32], 16), int(seed)]


def rng_for(key: str, seed: int, stream: int) -> np.random.Generator:
    """The generator of one stream of a session."""
    return np.random.default_rng(np.random.SeedSequence(_entropy(key, seed), spawn_key=(int(stream),)))


def trial_rng(key: str, seed: int, stream: int, trial: int) -> np.random.Generator:
    """The generator of one trial (1-based) of one stream: independent of every other trial's."""
    return np.random.default_rng(np.random.SeedSequence(_entropy(key, seed), spawn_key=(int(stream), int(trial))))


# --------------------------------------------------------------------------- Yes/No schedule


def yesno_schedule(condition_ids, dummies, n_trials, *, order: str, rng: np.random.Generator) -> list[str]:
    """The condition of every trial of a Yes/No session, in order.

    Parameters
    ----------
    condition_ids : sequence of str
        In protocol order.
    dummies : sequence of bool
        Which are dummy conditions: they come first, in protocol order, each as one block.
    n_trials : sequence of int
        Trials per condition.
    order : {"blocked", "interleaved"}
        ``blocked``: the other conditions' blocks in a random order; ``interleaved``: their trials
        in a random order (each condition keeps its own staircase).
    rng : numpy.random.Generator

    Returns
    -------
    list of str
        ``sum(n_trials)`` condition ids.
    """
    ids, dum, n = list(condition_ids), list(dummies), list(n_trials)
    schedule: list[str] = []
    for cid, d, k in zip(ids, dum, n):
        if d:
            schedule += [cid] * k
    rest = [(cid, k) for cid, d, k in zip(ids, dum, n) if not d]
    if order == "blocked":
        for j in rng.permutation(len(rest)):
            cid, k = rest[int(j)]
            schedule += [cid] * k
    elif order == "interleaved":
        pool = [cid for cid, k in rest for _ in range(k)]
        schedule += [pool[int(j)] for j in rng.permutation(len(pool))]
    else:
        raise ValueError(f"order={order!r}: must be 'blocked' or 'interleaved'")
    return schedule


# --------------------------------------------------------------------------- rating order


def _feasible(counts: Counter, prev) -> bool:
    """Whether the items counted can be ordered with no two neighbours equal and the first != ``prev``.

    With ``n`` items, an arrangement without equal neighbours exists iff the largest count is at most
    ``ceil(n / 2)``; a forbidden first value matters only when it has exactly ``ceil(n / 2)`` items
    and ``n`` is odd (it must then take every even position, the first included).
    """
    n = sum(counts.values())
    if n == 0:
        return True
    top = (n + 1) // 2
    if max(counts.values()) > top:
        return False
    return not (n % 2 == 1 and prev is not None and counts.get(prev, 0) == top)


def order_without_neighbours(groups, *, rng: np.random.Generator, prev=None) -> list[int]:
    """A random order of ``range(len(groups))`` in which no two consecutive items share a group.

    Parameters
    ----------
    groups : sequence of hashable
        The group of each item (here: the reference mesh each stimulus derives from).
    rng : numpy.random.Generator
    prev : hashable, optional
        Group of the item shown just before (the first item must differ from it).

    Returns
    -------
    list of int
        Indices into ``groups``.  At each step one item is drawn uniformly among those whose group
        differs from the previous one *and* leaves the rest orderable (:func:`_feasible`), so the
        draw never reaches a dead end.

    Raises
    ------
    ValueError
        If no such order exists (one group holds more than half of the items).
    """
    groups = list(groups)
    counts = Counter(groups)
    if not _feasible(counts, prev):
        g, c = counts.most_common(1)[0]
        raise ValueError(f"{c} of {len(groups)} stimuli derive from {g!r}: no order exists in which two stimuli "
                         "of the same reference never follow each other (at most half of them may share one)")
    remaining = list(range(len(groups)))
    out = []
    last = prev
    while remaining:
        candidates = []
        for i in remaining:
            g = groups[i]
            if g == last:
                continue
            counts[g] -= 1
            ok = _feasible(+counts, g)
            counts[g] += 1
            if ok:
                candidates.append(i)
        i = candidates[int(rng.integers(len(candidates)))]
        out.append(i)
        remaining.remove(i)
        counts[groups[i]] -= 1
        last = groups[i]
    return out


def rating_schedule(entries, lights, n_dummy: int, *, rng: np.random.Generator) -> list[tuple[int, str, bool]]:
    """The trials of a rating session: ``(entry index, light, dummy)`` in order.

    ``n_dummy`` dummy trials first (drawn from the ``len(entries) * len(lights)`` measured trials
    without replacement), then every entry under every light (:func:`order_without_neighbours`).
    No two consecutive trials share a reference mesh, across the dummy/measured boundary too.
    """
    trials = [(i, light) for i in range(len(entries)) for light in lights]
    groups = [str(entries[i].reference_path) for i, _ in trials]
    if n_dummy > len(trials):
        raise ValueError(f"n_dummy_trials={n_dummy}: the session has only {len(trials)} stimuli to draw dummies from")
    main = order_without_neighbours(groups, rng=rng)
    # The dummies are drawn backwards from the first measured trial: each differs in reference from
    # the one after it, so no look-ahead is needed.
    dummies: list[int] = []
    following = groups[main[0]] if main else None
    pool = list(range(len(trials)))
    for _ in range(n_dummy):
        candidates = [j for j in pool if groups[j] != following]
        if not candidates:
            raise ValueError(f"n_dummy_trials={n_dummy}: no dummy trials can be drawn without two consecutive "
                             "stimuli of the same reference (the stimulus list has too few references)")
        j = candidates[int(rng.integers(len(candidates)))]
        dummies.insert(0, j)
        pool.remove(j)
        following = groups[j]
    out = [(trials[j][0], trials[j][1], True) for j in dummies]
    out += [(trials[j][0], trials[j][1], False) for j in main]
    return out


def check_rating_feasible(protocol) -> None:
    """ValueError if some session of ``protocol`` cannot be ordered (one reference holds over half the list)."""
    counts = Counter(str(e.reference_path) for e in protocol.entries)
    n = len(protocol.entries)
    g, c = counts.most_common(1)[0]
    if c > (n + 1) // 2 or (n > 1 and len(counts) < 2):
        raise ValueError(f"stimulus list: {c} of {n} stimuli derive from {g!r}; two stimuli of the same reference "
                         "would have to follow each other (at most half of them may share one)")
    if protocol.session.n_dummy_trials > n * len(protocol.session.lights_of(1)):
        raise ValueError(f"session.n_dummy_trials={protocol.session.n_dummy_trials}: more than the {n} stimuli to "
                         "draw them from")
