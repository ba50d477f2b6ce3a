"""Displacement directions for the JND: the vertex normal, the tangent plane, a field, or random.

- ``normal``: the area-weighted vertex normal (:mod:`jnd.topology`).
- ``tangent``: the least tolerant of ``K`` evenly spaced directions in the tangent plane,
  ``cos(2 pi k / K) t1 + sin(2 pi k / K) t2`` for ``k = 0..K-1``, with ``t1`` towards the vertex's
  reference neighbour projected on the tangent plane.  ``K = 8`` by default: directions 45 deg apart,
  both signs of every axis included (a displacement and its opposite need not be equally visible).
- a field: one direction per vertex of the input file (normalised here).
- ``random``: a uniformly distributed unit direction per input-file vertex from a seeded generator,
  as the paper's random-direction noise uses (§5.1).
"""

from __future__ import annotations

import numpy as np

from .errors import JndlabError
from .lighting import tangent_frames
from .topology import Topology

DEFAULT_N_TANGENT = 8


def random_directions(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) unit vectors uniformly distributed on the sphere (normalised Gaussian triples)."""
    v = rng.standard_normal((int(n), 3))
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    while np.any(norm == 0):  # probability zero, but never divide by it
        bad = norm[:, 0] == 0
        v[bad] = rng.standard_normal((int(bad.sum()), 3))
        norm = np.linalg.norm(v, axis=1, keepdims=True)
    return v / norm


def vertex_frames(topology: Topology) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per merged vertex ``(normal, t1, t2)``, each (nu, 3); ``t1`` points to the reference neighbour."""
    normals = topology.vertex_normals
    missing = np.linalg.norm(normals, axis=1) == 0
    if np.any(missing):  # a copy only then (otherwise the topology's normals, which are not changed here)
        normals = normals.copy()
        normals[missing] = (0.0, 0.0, 1.0)  # vertices of degenerate faces only: they affect no pair anyway
    ref = topology.reference_neighbour
    towards = np.where((ref >= 0)[:, None], topology.positions[np.maximum(ref, 0)] - topology.positions, 0.0)
    t1, t2 = tangent_frames(normals, towards)
    return normals, t1, t2


def tangent_directions(topology: Topology, n_tangent: int = DEFAULT_N_TANGENT) -> np.ndarray:
    """(nu, K, 3) evenly spaced tangent directions per merged vertex."""
    if int(n_tangent) != n_tangent or n_tangent < 1:
        raise ValueError(f"n_tangent={n_tangent!r}: must be a positive integer")
    _, t1, t2 = vertex_frames(topology)
    ang = 2.0 * np.pi * np.arange(int(n_tangent)) / int(n_tangent)
    return np.cos(ang)[None, :, None] * t1[:, None, :] + np.sin(ang)[None, :, None] * t2[:, None, :]


def field_directions(topology: Topology, field, *, source: str = "direction field") -> np.ndarray:
    """(nu, 1, 3) unit directions from a per-file-vertex field (n_file, 3).

    Merged copies of a vertex take the direction of their first copy in the file.
    """
    f = np.asarray(field, dtype=np.float64)
    n_file = topology.file_to_merged.shape[0]
    if f.shape != (n_file, 3):
        raise JndlabError(f"{source}: expected shape ({n_file}, 3), one direction per mesh vertex, got {f.shape}")
    first = np.full(topology.n_vertices, -1, dtype=np.int64)
    ids = np.flatnonzero(topology.file_to_merged >= 0)
    # the first file vertex of each merged vertex: assign in reverse so the lowest index wins
    first[topology.file_to_merged[ids[::-1]]] = ids[::-1]
    g = f[first]
    with np.errstate(over="ignore"):
        norm = np.linalg.norm(g, axis=1)
    big = ((norm == 0) | np.isinf(norm)) & np.isfinite(g).all(axis=1) & (g != 0).any(axis=1)
    if np.any(big):  # finite, non-zero, but the squares overflow or underflow: scaled by the largest component
        g = g.copy()
        g[big] /= np.max(np.abs(g[big]), axis=1, keepdims=True)
        norm[big] = np.linalg.norm(g[big], axis=1)
    bad = ~np.isfinite(norm) | (norm == 0)
    if np.any(bad):
        k = int(first[np.flatnonzero(bad)[0]])
        raise JndlabError(f"{source}: {int(bad.sum())} directions are zero or not finite (first at vertex {k}: {f[k].tolist()})")
    return (g / norm[:, None])[:, None, :]
