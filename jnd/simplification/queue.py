"""A binary min-heap of candidate edges keyed by cost, with lazy deletion (compiled).

An entry is ``(key, slot, version)``: ``slot = 3 * face + k`` names the edge by its canonical
half-edge (:mod:`.state`).  Pushing an edge again bumps ``slot_version[slot]``, which retires every
older entry of it: they are dropped when they come to the top.  The heap is compacted (retired
entries removed) when it fills up; it then holds at most one entry per edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._numba import numba


@dataclass(eq=False)
class EdgeQueue:
    """Heap arrays (``QUEUE`` in the compiled functions' signatures).

    Attributes
    ----------
    keys : (H,) float64
    slots : (H,) int64
    versions : (H,) int64
    size : (1,) int64
    slot_version : (3 m,) int64
        Version of the latest entry of each slot's edge.
    push_mark : (3 m,) int64
        Used to push an edge once per batch of pushes.
    queued : (3 m,) bool
        The slot's latest entry is still in the heap.
    """

    keys: np.ndarray
    slots: np.ndarray
    versions: np.ndarray
    size: np.ndarray
    slot_version: np.ndarray
    push_mark: np.ndarray
    queued: np.ndarray

    @classmethod
    def for_faces(cls, n_faces: int) -> "EdgeQueue":
        cap = 3 * n_faces + 64
        return cls(keys=np.empty(cap), slots=np.empty(cap, dtype=np.int64), versions=np.empty(cap, dtype=np.int64),
                   size=np.zeros(1, dtype=np.int64), slot_version=np.zeros(3 * n_faces, dtype=np.int64),
                   push_mark=np.full(3 * n_faces, -1, dtype=np.int64), queued=np.zeros(3 * n_faces, dtype=bool))

    def arrays(self) -> tuple:
        return (self.keys, self.slots, self.versions, self.size, self.slot_version, self.push_mark, self.queued)


@numba.njit(cache=True)
def _sift_up(keys, slots, versions, i):
    while i > 0:
        parent = (i - 1) // 2
        if keys[parent] <= keys[i]:
            break
        keys[parent], keys[i] = keys[i], keys[parent]
        slots[parent], slots[i] = slots[i], slots[parent]
        versions[parent], versions[i] = versions[i], versions[parent]
        i = parent


@numba.njit(cache=True)
def _sift_down(keys, slots, versions, i, n):
    while True:
        left = 2 * i + 1
        if left >= n:
            break
        j = left
        if left + 1 < n and keys[left + 1] < keys[left]:
            j = left + 1
        if keys[i] <= keys[j]:
            break
        keys[i], keys[j] = keys[j], keys[i]
        slots[i], slots[j] = slots[j], slots[i]
        versions[i], versions[j] = versions[j], versions[i]
        i = j


@numba.njit(cache=True)
def compact(keys, slots, versions, size, slot_version, face_alive):
    """Drop retired entries and entries of dead faces, then restore the heap order."""
    w = 0
    for i in range(size[0]):
        s = slots[i]
        if versions[i] == slot_version[s] and face_alive[s // 3]:
            keys[w] = keys[i]
            slots[w] = s
            versions[w] = versions[i]
            w += 1
    size[0] = w
    for i in range(w // 2 - 1, -1, -1):
        _sift_down(keys, slots, versions, i, w)


@numba.njit(cache=True)
def push(keys, slots, versions, size, slot_version, queued, face_alive, key, slot):
    """Queue ``slot``'s edge at ``key``, retiring its older entries."""
    if size[0] == keys.shape[0]:
        compact(keys, slots, versions, size, slot_version, face_alive)
    slot_version[slot] += 1
    queued[slot] = True
    i = size[0]
    keys[i] = key
    slots[i] = slot
    versions[i] = slot_version[slot]
    size[0] = i + 1
    _sift_up(keys, slots, versions, i)


@numba.njit(cache=True)
def pop(keys, slots, versions, size, slot_version, queued):
    """Remove the smallest entry; returns ``(key, slot, version)`` (the heap must not be empty)."""
    key = keys[0]
    slot = slots[0]
    version = versions[0]
    n = size[0] - 1
    size[0] = n
    if n > 0:
        keys[0] = keys[n]
        slots[0] = slots[n]
        versions[0] = versions[n]
        _sift_down(keys, slots, versions, 0, n)
    if version == slot_version[slot]:
        queued[slot] = False
    return key, slot, version
