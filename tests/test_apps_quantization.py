"""Quantization (jnd.quantization, paper §6.2) and the score S (jnd.score, Eq. 19)."""

from __future__ import annotations

import numpy as np
import pytest

from jnd.mesh import Mesh, load_mesh
from jnd.profiler import Profiler
from jnd.quantization import quantization_sweep, quantize, quantize_vertices
from jnd.score import jnd_score


def test_quantize_vertices_hand_example():
    # 2 bits over [0, 3] on x: levels 0, 1, 2, 3 (both ends included); y over [0, 6]: 0, 2, 4, 6.
    v = np.array([[0.0, 0.0, 5.0], [0.4, 2.9, 5.0], [1.6, 6.0, 5.0], [3.0, 4.99, 5.0]])
    q = quantize_vertices(v, 2)
    np.testing.assert_array_equal(q[:, 0], [0, 0, 2, 3])
    np.testing.assert_array_equal(q[:, 1], [0, 2, 6, 4])
    np.testing.assert_array_equal(q[:, 2], 5.0)  # zero extent: unchanged


def test_quantization_error_is_at_most_half_a_step(rng):
    v = rng.normal(size=(5000, 3)) * [1.0, 10.0, 0.1]
    for bits in (4, 8, 12):
        q = quantize_vertices(v, bits)
        step = (v.max(0) - v.min(0)) / (2**bits - 1)
        assert np.all(np.abs(q - v) <= step / 2 * (1 + 1e-9))
        # at most 2**bits distinct values per axis
        assert all(np.unique(q[:, a]).size <= 2**bits for a in range(3))


def test_bits_are_validated():
    with pytest.raises(ValueError, match=r"bits=0: must be an integer in \[1, 30\]"):
        quantize_vertices(np.zeros((3, 3)), 0)
    with pytest.raises(ValueError, match=r"bits=31"):
        quantize_vertices(np.zeros((3, 3)), 31)


def test_score_hand_values(mesh_path):
    # Eq. (19): moving every other vertex by exactly its JND in a direction, and the rest not at
    # all, gives S = (number moved * 1 + rest * 0) / n.
    mesh = load_mesh(mesh_path("cow.obj"))
    prof = Profiler(mesh)
    normals = prof.topology.to_file_order(prof.topology.vertex_normals)
    jnd = prof.thresholds(direction="normal", light="independent").jnd
    disp = normals * jnd[:, None]
    disp[1::2] = 0
    r = jnd_score(prof, disp)
    moved = np.arange(mesh.n_vertices) % 2 == 0
    assert r.n_vertices == mesh.n_vertices and r.n_moved == moved.sum()
    np.testing.assert_allclose(r.ratio[moved], 1.0, rtol=1e-9)
    np.testing.assert_array_equal(r.ratio[~moved], 0.0)
    assert r.score == pytest.approx(moved.sum() / mesh.n_vertices, rel=1e-9)
    # Twice the displacement along the same directions: every JND stays, S doubles.
    assert jnd_score(prof, 2 * disp).score == pytest.approx(2 * r.score, rel=1e-9)


def test_score_uses_the_signed_direction(mesh_path):
    mesh = load_mesh(mesh_path("cow.obj"))
    prof = Profiler(mesh)
    normals = prof.topology.to_file_order(prof.topology.vertex_normals)
    out = jnd_score(prof, 1e-3 * normals)
    inward = jnd_score(prof, -1e-3 * normals)
    np.testing.assert_allclose(out.jnd, prof.thresholds(direction=normals, light="independent").jnd, rtol=1e-12)
    np.testing.assert_allclose(inward.jnd, prof.thresholds(direction=-normals, light="independent").jnd, rtol=1e-12)
    assert out.score != inward.score


def test_quantize_mesh_keeps_faces(mesh_path):
    mesh = load_mesh(mesh_path("cow.obj"))
    q = quantize(mesh, 10)
    np.testing.assert_array_equal(q.faces, mesh.faces)
    assert isinstance(q, Mesh) and not np.array_equal(q.vertices, mesh.vertices)


def test_bimba_sweep_is_monotone_with_an_optimal_level(mesh_path):
    """Acceptance (bimba.off): monotone S over 6-16 bpc; S < 1 at the optimum, >= 1 one bit less."""
    sweep = quantization_sweep(load_mesh(mesh_path("bimba.off")))
    assert sweep.bits == tuple(range(6, 17)) and sweep.monotone
    i = sweep.bits.index(sweep.optimal_bits)
    assert sweep.scores[i] < 1 <= sweep.scores[i - 1]
    # Each extra bit halves the error, so S about halves (measured ratio 0.49-0.51).
    ratios = np.array(sweep.scores[1:]) / np.array(sweep.scores[:-1])
    assert np.all((ratios > 0.4) & (ratios < 0.6))
    # Regression value, not a derived one: 11 bpc (S = 0.663; 1.357 at 10) as measured when the sweep was
    # written (commit c14c785); the property that matters is asserted above.  The paper's Fig. 17 gives
    # 10 bpc for its Bimba under its own (unstated) camera; ours frames the model at one diagonal, 60 deg.
    assert sweep.optimal_bits == 11


@pytest.mark.parametrize("name", ["horse.ply", "nefertiti.obj"])
def test_large_meshes_optimal_level(mesh_path, name):
    """Acceptance (horse.ply, nefertiti.obj), around the optimum only to keep the test short."""
    sweep = quantization_sweep(load_mesh(mesh_path(name)), bits=range(10, 14))
    assert sweep.monotone
    assert sweep.optimal_bits is not None and sweep.optimal_bits > 10
    i = sweep.bits.index(sweep.optimal_bits)
    assert sweep.scores[i] < 1 <= sweep.scores[i - 1]
