"""Randomisation: reproducible per participant, session and protocol; dummy first; the rating order never repeats a reference."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from experiments.design import (STREAM_ORDER, order_without_neighbours, randomisation_key, rating_schedule, rng_for,
                                trial_rng, yesno_schedule)

IDS = ["d", "a", "b", "c"]
DUMMY = [True, False, False, False]


def test_blocked_schedule_dummy_first_blocks_shuffled():
    orders = set()
    for seed in range(40):
        s = yesno_schedule(IDS, DUMMY, [2, 3, 3, 3], order="blocked", rng=np.random.default_rng(seed))
        assert s[:2] == ["d", "d"] and len(s) == 11 and Counter(s) == {"d": 2, "a": 3, "b": 3, "c": 3}
        blocks = [s[k] for k in range(2, 11, 3)]
        assert all(s[2 + 3 * j: 5 + 3 * j] == [b] * 3 for j, b in enumerate(blocks))
        orders.add(tuple(blocks))
    assert len(orders) == 6  # every block order occurs


def test_interleaved_schedule():
    s = yesno_schedule(IDS, DUMMY, [2, 3, 3, 3], order="interleaved", rng=np.random.default_rng(1))
    assert s[:2] == ["d", "d"] and Counter(s[2:]) == {"a": 3, "b": 3, "c": 3}
    assert s[2:] != ["a"] * 3 + ["b"] * 3 + ["c"] * 3


def test_randomisation_key_depends_on_everything_it_should():
    base = dict(protocol_sha256="ab" * 32, task="csf", participant="p01", session=1)
    key = randomisation_key(**base)
    assert key == randomisation_key(**base)
    for change in ({"participant": "p02"}, {"session": 2}, {"task": "masking"}, {"protocol_sha256": "cd" * 32}):
        assert randomisation_key(**{**base, **change}) != key
    a = rng_for(key, 0, STREAM_ORDER).random(4)
    assert np.array_equal(a, rng_for(key, 0, STREAM_ORDER).random(4))
    assert not np.array_equal(a, rng_for(key, 1, STREAM_ORDER).random(4))
    assert not np.array_equal(a, rng_for(key, 0, STREAM_ORDER + 1).random(4))
    assert trial_rng(key, 0, 1, 5).random() == trial_rng(key, 0, 1, 5).random() != trial_rng(key, 0, 1, 6).random()
    with pytest.raises(ValueError, match=r"seed=-1: must be a whole number >= 0"):
        rng_for(key, -1, 0)


def _no_neighbours(groups, order, prev=None):
    seq = ([prev] if prev is not None else []) + [groups[i] for i in order]
    return all(a != b for a, b in zip(seq, seq[1:]))


@pytest.mark.parametrize("counts", [(12, 12, 12, 12, 12), (3, 3), (4, 3), (5, 1, 1, 1, 1), (6, 5), (2, 2, 1), (1,)])
def test_order_without_neighbours_over_many_seeds(counts):
    groups = [f"ref{g}" for g, n in enumerate(counts) for _ in range(n)]
    firsts = Counter()
    for seed in range(300):
        order = order_without_neighbours(groups, rng=np.random.default_rng(seed))
        assert sorted(order) == list(range(len(groups)))
        assert _no_neighbours(groups, order)
        firsts[order[0]] += 1
    if counts == (12, 12, 12, 12, 12):
        assert len(firsts) > 40  # the order is random, not a fixed round-robin


def test_order_respects_the_previous_group():
    groups = ["a", "a", "b"]  # a b a is the only order; with prev = a it is impossible
    assert [groups[i] for i in order_without_neighbours(groups, rng=np.random.default_rng(0))] == ["a", "b", "a"]
    with pytest.raises(ValueError, match=r"2 of 3 stimuli derive from 'a'"):
        order_without_neighbours(groups, rng=np.random.default_rng(0), prev="a")
    with pytest.raises(ValueError, match=r"3 of 4 stimuli derive from 'a'"):
        order_without_neighbours(["a", "a", "a", "b"], rng=np.random.default_rng(0))


class _Entry:
    def __init__(self, ref):
        self.reference_path = Path(ref)


@pytest.mark.parametrize("counts, lights", [((12, 12, 12, 12, 12), ("front",)), ((3, 2, 2), ("front", "top-left")),
                                            ((2, 2), ("front",)), ((5, 4), ("front",))])
def test_rating_schedule_never_shows_a_reference_twice_in_a_row(counts, lights):
    entries = [_Entry(f"m{g}.ply") for g, n in enumerate(counts) for _ in range(n)]
    n_dummy = min(5, len(entries) * len(lights))
    for seed in range(300):
        sched = rating_schedule(entries, lights, n_dummy, rng=np.random.default_rng(seed))
        refs = [str(entries[i].reference_path) for i, _, _ in sched]
        assert all(a != b for a, b in zip(refs, refs[1:])), (seed, refs)
        assert [d for _, _, d in sched] == [True] * n_dummy + [False] * (len(entries) * len(lights))
        assert Counter((i, light) for i, light, d in sched if not d) == {(i, light): 1 for i in range(len(entries))
                                                                          for light in lights}
        dummies = [(i, light) for i, light, d in sched if d]
        assert len(set(dummies)) == n_dummy  # drawn without replacement
