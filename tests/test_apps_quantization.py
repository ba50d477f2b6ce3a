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
    # Regression value, not a derived one: 11 bpc (S = 0.663; 1.357 at 10) when the sweep was written (commit
    # c14c785), S = 0.674; 1.375 at 10 since the light band's default moved; the property that matters is asserted
    # above.  The paper's Fig. 17 gives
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


# --------------------------------------------------------------------------- Google Draco (issue 12, item 3)


def _draco_grid_mesh(bits: int) -> Mesh:
    """Two tetrahedra sharing one vertex (non-manifold there), a second copy of a vertex at the same position
    and an unreferenced vertex, all on Draco's grid at ``bits`` (range = largest extent = 2**bits - 1, origin 0:
    one step per unit, so Draco's decoding is exact)."""
    top = 2.0**bits - 1
    v = np.array([[0, 0, 0], [top, 0, 0], [0, 40, 0], [0, 0, 30],  # tetrahedron 1
                  [top, 40, 30], [top - 50, 40, 30], [top, 0, 30],  # tetrahedron 2 shares vertex 1
                  [0, 40, 0],                                         # a copy of vertex 2
                  [7, 7, 7]], dtype=float)                            # unreferenced
    f = [[0, 2, 1], [0, 1, 3], [0, 3, 7], [1, 2, 3],
         [1, 4, 5], [1, 6, 4], [1, 5, 6], [4, 6, 5]]
    return Mesh(v, f, "grid tetrahedra")


def test_draco_matching_handles_reordered_merged_and_dropped_vertices():
    import DracoPy

    from jnd.quantization import draco_decoded_positions, draco_encode

    mesh = _draco_grid_mesh(8)
    data = draco_encode(mesh, 8)
    shipped = DracoPy.decode(data)
    # The shipped (edgebreaker) decoding does not keep the input's vertex list: the test exercises the matching.
    pts = np.asarray(shipped.points, dtype=float)
    assert pts.shape[0] != mesh.n_vertices or not np.array_equal(pts, mesh.vertices)
    got = draco_decoded_positions(mesh, data, 8)
    # On Draco's grid every decoded position is exactly the input's (a wrong match would move a vertex).
    np.testing.assert_array_equal(got, mesh.vertices)


def test_draco_matching_of_a_real_mesh_stays_within_half_a_step(mesh_path):
    from jnd.quantization import draco_decoded_positions, draco_encode

    mesh = load_mesh(mesh_path("cow.obj"))  # its non-manifold vertex is split by Draco (2904 vertices decoded)
    for bits in (7, 11):
        got = draco_decoded_positions(mesh, draco_encode(mesh, bits), bits)
        # Draco's grid: one cube, edge = the largest extent, 2**bits - 1 steps (its documented default).
        step = np.max(np.ptp(mesh.vertices, axis=0)) / (2**bits - 1)
        err = np.abs(got - mesh.vertices).max()
        assert 0 < err <= step / 2 * (1 + 1e-5) + 1e-6 * np.abs(mesh.vertices).max()


def test_draco_matching_refuses_a_foreign_decoding(mesh_path):
    from jnd.quantization import DracoMatchError, draco_decoded_positions, draco_encode

    mesh = load_mesh(mesh_path("cow.obj"))
    with pytest.raises(DracoMatchError, match=r"does not hold the same vertex positions"):
        draco_decoded_positions(mesh, draco_encode(mesh, 9), 10)


def test_quantize_refuses_a_mesh_without_face_pairs():
    from jnd.quantization import quantization_sweep

    with pytest.raises(ValueError, match=r"has no face pairs"):
        quantization_sweep(Mesh([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], "one triangle"), bits=[8])
