"""FMPD local roughness (jnd.roughness): hand-derived values and invariants."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from jnd.mesh import Mesh, load_mesh
from jnd.roughness import COT_CLAMP, cotangent_weights, gaussian_curvature, local_roughness, local_roughness_merged
from jnd.topology import build_topology


def hexagon_fan() -> Mesh:
    """Six equilateral triangles around vertex 0 in the plane; the rim vertices are on the boundary."""
    ang = np.arange(6) * np.pi / 3
    v = np.vstack([[0.0, 0.0, 0.0], np.stack([np.cos(ang), np.sin(ang), np.zeros(6)], 1)])
    f = [[0, 1 + i, 1 + (i + 1) % 6] for i in range(6)]
    return Mesh(v, f, "hexagon")


def test_hexagon_fan_hand_values():
    topo = build_topology(hexagon_fan())
    k = gaussian_curvature(topo)
    # Centre: 2 pi - 6 * 60 deg = 0.  Rim (boundary): pi - 2 * 60 deg = pi / 3.
    np.testing.assert_allclose(k, [0.0] + [np.pi / 3] * 6, atol=1e-12)
    i, j, w = cotangent_weights(topo)
    spoke = (i == 0)
    # Spokes: two opposite 60 deg angles, cot(60)/2 each -> 1/sqrt(3); rim edges: one -> 1/(2 sqrt(3)).
    np.testing.assert_allclose(w[spoke], 1 / np.sqrt(3), rtol=1e-12)
    np.testing.assert_allclose(w[~spoke], 1 / (2 * np.sqrt(3)), rtol=1e-12)
    lr = local_roughness_merged(topo)
    # Centre: |0 - mean(pi/3)| = pi/3.  Rim: |pi/3 - (w_spoke*0 + 2 w_rim*pi/3)/(w_spoke + 2 w_rim)| = pi/6.
    np.testing.assert_allclose(lr, [np.pi / 3] + [np.pi / 6] * 6, rtol=1e-12)


def test_icosahedron_is_uniformly_curved_and_smooth():
    ico = trimesh.creation.icosahedron()
    topo = build_topology(Mesh(ico.vertices, ico.faces))
    # Five equilateral faces per vertex: K = 2 pi - 5 pi/3 = pi/3 everywhere, so no roughness.
    np.testing.assert_allclose(gaussian_curvature(topo), np.pi / 3, rtol=1e-12)
    np.testing.assert_allclose(local_roughness_merged(topo), 0.0, atol=1e-12)


def test_gauss_bonnet_on_a_closed_mesh(mesh_path):
    # Sum of angle deficits = 2 pi chi; bimba.off is a closed genus-0 surface (chi = 2).
    topo = build_topology(load_mesh(mesh_path("bimba.off")))
    assert gaussian_curvature(topo).sum() == pytest.approx(4 * np.pi, rel=1e-9)


def test_obtuse_angles_get_the_lower_clamp():
    # A triangle with a 170 deg angle at vertex 2: cot < 0, so the opposite edge (0, 1) gets 0.001.
    v = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0.0, np.tan(np.deg2rad(5.0)), 0]])
    topo = build_topology(Mesh(v, [[0, 1, 2]]))
    i, j, w = cotangent_weights(topo)
    assert w[(i == 0) & (j == 1)][0] == COT_CLAMP[0]


def test_rough_bump_is_rougher_than_flat(rng):
    n = 12
    xs = np.linspace(0, 1, n + 1)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    v = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    idx = np.arange(v.shape[0]).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    centre = idx[n // 2, n // 2]
    v[centre, 2] = 0.05
    lr = local_roughness(Mesh(v, f))
    ring = np.unique(f[np.any(f == centre, axis=1)])
    far = idx[3, 3]  # two rings away from the bump and from the border
    assert lr[centre] > 0 and np.all(lr[ring] > 0)
    assert lr[far] == pytest.approx(0.0, abs=1e-12)


def test_unreferenced_vertices_are_nan():
    m = hexagon_fan()
    extra = Mesh(np.vstack([m.vertices, [[5.0, 5.0, 5.0]]]), m.faces)
    lr = local_roughness(extra)
    assert np.isnan(lr[-1]) and np.all(np.isfinite(lr[:-1]))
