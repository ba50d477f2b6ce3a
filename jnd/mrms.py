"""Surface-to-surface distances: exact closest points on a triangle mesh, surface sampling, and MRMS.

MRMS (DESIGN.md, after Metro and MESH) is the larger of the two one-sided RMS surface-to-surface
distances, here relative to a bounding-box diagonal::

    RMS(A -> B) = sqrt( (1 / area(A)) * integral over p in A of dist(p, B)**2 dA )
    MRMS(A, B)  = max(RMS(A -> B), RMS(B -> A)) / diagonal

Choices made here (the paper only cites the measure):

- The integral is estimated by *stratified* area sampling: face ``f`` receives
  ``floor(N * area_f / area) `` samples plus one more with probability equal to the fractional part
  (so the expected count is proportional to its area and the estimator is unbiased).  Inside a
  face the samples follow the R2 low-discrepancy sequence from a random offset drawn for that face
  (a randomised quasi-Monte Carlo rule: each sample is uniform on the face), mapped to the triangle
  by the area-preserving ``sqrt`` map.  A face's random numbers do not depend on the other faces'
  counts, so the estimate changes smoothly with the geometry (needed to fit a noise level to a
  target MRMS).  The standard error reported assumes independent samples,
  ``se(mean d**2) = std(d**2) / sqrt(N)``, propagated to the RMS by the delta method
  (``se(RMS) = se(mean d**2) / (2 RMS)``); stratification and the low-discrepancy rule only lower
  the true error, so the figure is conservative.
- ``dist(p, B)`` is the exact Euclidean distance to the closest point of the closest triangle of B
  (Ericson, *Real-Time Collision Detection*, §5.1.5), found through a sparse uniform grid: every
  triangle is registered in each grid cell its bounding box overlaps, and a query visits cells in
  growing Chebyshev shells around its own cell until the best distance found is no larger than the
  distance to the cells not visited yet.  The result is the exact minimum over all triangles, not an
  approximation from the nearest vertices or centroids.
- The diagonal is that of the bounding box of both meshes together, so that MRMS is symmetric in
  its arguments; for two meshes that differ by small displacements it equals either one's diagonal
  to within the displacement.
- Each mesh is sampled with a generator seeded by ``seed`` alone (not by its position in the call),
  so ``mrms(A, B)`` and ``mrms(B, A)`` use the same samples and are equal exactly.
- For ``mrms(A, A)`` every sample lies on A, and the distance is zero up to floating-point
  rounding of the sample positions (about 1e-16 of the coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .mesh import Mesh

#: Default number of surface samples per mesh.
DEFAULT_SAMPLES = 200_000


# --------------------------------------------------------------------------- closest point on a triangle


@numba.njit(cache=True, inline="always")
def _closest_on_segment(px, py, pz, ax, ay, az, bx, by, bz):
    ux, uy, uz = bx - ax, by - ay, bz - az
    den = ux * ux + uy * uy + uz * uz
    t = 0.0
    if den > 0.0:
        t = ((px - ax) * ux + (py - ay) * uy + (pz - az) * uz) / den
        t = min(max(t, 0.0), 1.0)
    return ax + t * ux, ay + t * uy, az + t * uz


@numba.njit(cache=True)
def _closest_on_triangle(px, py, pz, a, b, c):
    """Closest point of triangle (a, b, c) to p (Ericson 2005, §5.1.5); segments for degenerate triangles."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = px - a[0], py - a[1], pz - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return a[0], a[1], a[2]
    bpx, bpy, bpz = px - b[0], py - b[1], pz - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return b[0], b[1], b[2]
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0 and d1 - d3 > 0.0:
        v = d1 / (d1 - d3)
        return a[0] + v * abx, a[1] + v * aby, a[2] + v * abz
    cpx, cpy, cpz = px - c[0], py - c[1], pz - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return c[0], c[1], c[2]
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0 and d2 - d6 > 0.0:
        w = d2 / (d2 - d6)
        return a[0] + w * acx, a[1] + w * acy, a[2] + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0 and (d4 - d3) + (d5 - d6) > 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])
    den = va + vb + vc
    if den > 0.0:
        v = vb / den
        w = vc / den
        return a[0] + abx * v + acx * w, a[1] + aby * v + acy * w, a[2] + abz * v + acz * w
    # Degenerate (zero-area) triangle: the closest of its three edges.
    best = np.inf
    qx, qy, qz = a[0], a[1], a[2]
    for e in range(3):
        if e == 0:
            sx, sy, sz = _closest_on_segment(px, py, pz, a[0], a[1], a[2], b[0], b[1], b[2])
        elif e == 1:
            sx, sy, sz = _closest_on_segment(px, py, pz, b[0], b[1], b[2], c[0], c[1], c[2])
        else:
            sx, sy, sz = _closest_on_segment(px, py, pz, c[0], c[1], c[2], a[0], a[1], a[2])
        d = (px - sx) ** 2 + (py - sy) ** 2 + (pz - sz) ** 2
        if d < best:
            best = d
            qx, qy, qz = sx, sy, sz
    return qx, qy, qz


# --------------------------------------------------------------------------- sparse uniform grid


@numba.njit(cache=True)
def _fill_cells(ilo, ihi, dims, offsets, out_key, out_tri):
    m = ilo.shape[0]
    for f in range(m):
        k = offsets[f]
        for iz in range(ilo[f, 2], ihi[f, 2] + 1):
            for iy in range(ilo[f, 1], ihi[f, 1] + 1):
                for ix in range(ilo[f, 0], ihi[f, 0] + 1):
                    out_key[k] = ix + dims[0] * (iy + dims[1] * iz)
                    out_tri[k] = f
                    k += 1


@numba.njit(cache=True, inline="always")
def _find(keys, key):
    lo = 0
    hi = keys.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    if lo < keys.shape[0] and keys[lo] == key:
        return lo
    return -1


@numba.njit(cache=True, inline="always")
def _visit_cell(ix, iy, iz, dims, keys, starts, tris, tri_xyz, px, py, pz, state):
    key = ix + dims[0] * (iy + dims[1] * iz)
    slot = _find(keys, key)
    if slot < 0:
        return
    for s in range(starts[slot], starts[slot + 1]):
        f = tris[s]
        qx, qy, qz = _closest_on_triangle(px, py, pz, tri_xyz[f, 0], tri_xyz[f, 1], tri_xyz[f, 2])
        d = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
        if d < state[0]:
            state[0] = d
            state[1] = f
            state[2] = qx
            state[3] = qy
            state[4] = qz


@numba.njit(parallel=True, cache=True)
def _query(points, tri_xyz, origin, h, dims, keys, starts, tris):
    n = points.shape[0]
    dist2 = np.empty(n)
    face = np.empty(n, dtype=np.int64)
    closest = np.empty((n, 3))
    for i in numba.prange(n):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        c = np.empty(3, dtype=np.int64)
        c[0] = int(np.floor((px - origin[0]) / h))
        c[1] = int(np.floor((py - origin[1]) / h))
        c[2] = int(np.floor((pz - origin[2]) / h))
        # First shell that can hold a cell of the grid.
        k = 0
        for a in range(3):
            k = max(k, -c[a], c[a] - (dims[a] - 1))
        state = np.empty(5)
        state[0] = np.inf
        state[1] = -1.0
        state[2] = px
        state[3] = py
        state[4] = pz
        while True:
            x0, x1 = max(c[0] - k, 0), min(c[0] + k, dims[0] - 1)
            y0, y1 = max(c[1] - k, 0), min(c[1] + k, dims[1] - 1)
            z0, z1 = max(c[2] - k, 0), min(c[2] + k, dims[2] - 1)
            for ix in range(x0, x1 + 1):
                edge_x = ix == c[0] - k or ix == c[0] + k
                for iy in range(y0, y1 + 1):
                    if edge_x or iy == c[1] - k or iy == c[1] + k:
                        for iz in range(z0, z1 + 1):
                            _visit_cell(ix, iy, iz, dims, keys, starts, tris, tri_xyz, px, py, pz, state)
                    else:
                        if c[2] - k >= 0 and c[2] - k < dims[2]:
                            _visit_cell(ix, iy, c[2] - k, dims, keys, starts, tris, tri_xyz, px, py, pz, state)
                        if k > 0 and c[2] + k >= 0 and c[2] + k < dims[2]:
                            _visit_cell(ix, iy, c[2] + k, dims, keys, starts, tris, tri_xyz, px, py, pz, state)
            # Every triangle not visited lies wholly in cells outside the block visited so far.
            margin = np.inf
            pp = (px, py, pz)
            for a in range(3):
                lo_a = origin[a] + (c[a] - k) * h
                hi_a = origin[a] + (c[a] + k + 1) * h
                margin = min(margin, pp[a] - lo_a, hi_a - pp[a])
            covered = (c[0] - k <= 0 and c[0] + k >= dims[0] - 1 and c[1] - k <= 0 and c[1] + k >= dims[1] - 1
                       and c[2] - k <= 0 and c[2] + k >= dims[2] - 1)
            if covered or (margin > 0.0 and state[0] <= margin * margin):
                break
            k += 1
        dist2[i] = state[0]
        face[i] = int(state[1])
        closest[i, 0] = state[2]
        closest[i, 1] = state[3]
        closest[i, 2] = state[4]
    return dist2, face, closest


@dataclass(frozen=True, eq=False)
class SurfaceIndex:
    """A triangle mesh prepared for exact closest-point queries (build with :func:`surface_index`).

    Attributes
    ----------
    triangles : (m, 3, 3) float64, model units
        Corner positions of every face.
    cell_size : float, model units
        Edge of the grid cells.
    """

    triangles: np.ndarray
    origin: np.ndarray
    cell_size: float
    dims: np.ndarray
    keys: np.ndarray
    starts: np.ndarray
    cell_triangles: np.ndarray

    def closest_points(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact closest surface points.

        Parameters
        ----------
        points : (q, 3) float64, model units

        Returns
        -------
        distance : (q,) float64, model units
        face : (q,) int64
            Index of the face the closest point lies on (the first one found on ties).
        closest : (q, 3) float64, model units
        """
        p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        if p.shape[0] == 0:
            return np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        if not np.all(np.isfinite(p)):
            raise ValueError("points: must be finite")
        d2, face, closest = _query(p, self.triangles, self.origin, self.cell_size, self.dims, self.keys,
                                   self.starts, self.cell_triangles)
        return np.sqrt(d2), face, closest


#: Largest mean number of grid cells per triangle before the cells are made larger.
_MAX_CELLS_PER_TRIANGLE = 8.0


def surface_index(mesh: Mesh) -> SurfaceIndex:
    """Build the closest-point index of a mesh's faces.

    The cell size starts at the median of the triangles' largest bounding-box extents (so a query
    near the surface usually finishes in its own cell) and grows by 1.5 until the triangles
    overlap at most ``8`` cells each on average (long thin or very large triangles would otherwise
    fill many cells).
    """
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if faces.shape[0] == 0:
        raise ValueError(f"{mesh.source}: the mesh has no faces")
    tri = np.ascontiguousarray(mesh.vertices[faces])
    lo = tri.min(axis=1)
    hi = tri.max(axis=1)
    origin = lo.min(axis=0)
    extent = float(np.max(hi.max(axis=0) - origin))
    h = float(np.median(np.max(hi - lo, axis=1)))
    if not h > 0:
        h = extent / 64.0 if extent > 0 else 1.0
    h = max(h, extent / 4096.0) if extent > 0 else h
    m = faces.shape[0]
    while True:
        ilo = np.floor((lo - origin) / h).astype(np.int64)
        ihi = np.floor((hi - origin) / h).astype(np.int64)
        counts = np.prod(ihi - ilo + 1, axis=1)
        if counts.sum() <= _MAX_CELLS_PER_TRIANGLE * m or h >= extent:
            break
        h *= 1.5
    dims = ihi.max(axis=0) + 1
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    total = int(counts.sum())
    key = np.empty(total, dtype=np.int64)
    tri_of = np.empty(total, dtype=np.int64)
    _fill_cells(ilo, ihi, dims.astype(np.int64), offsets, key, tri_of)
    order = np.argsort(key, kind="stable")
    key = key[order]
    tri_of = tri_of[order]
    keys, starts = np.unique(key, return_index=True)
    starts = np.append(starts, total).astype(np.int64)
    return SurfaceIndex(tri, origin.astype(np.float64), h, dims.astype(np.int64), keys, starts,
                        np.ascontiguousarray(tri_of))


def closest_points(points, mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact closest points of ``mesh``'s surface to ``points`` ((q, 3)); see :meth:`SurfaceIndex.closest_points`."""
    return surface_index(mesh).closest_points(points)


# --------------------------------------------------------------------------- sampling

#: Step of the R2 low-discrepancy sequence (Roberts 2018): powers of the inverse plastic number.
_PLASTIC = 1.324717957244746
_R2_STEP = np.array([1.0 / _PLASTIC, 1.0 / _PLASTIC**2])


def face_areas(mesh: Mesh) -> np.ndarray:
    """(m,) float64 face areas, model units squared."""
    v = mesh.vertices
    f = mesh.faces
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)


def sample_surface(mesh: Mesh, n_samples: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Stratified area-uniform samples of a mesh surface (see the module docstring).

    Parameters
    ----------
    mesh : Mesh
    n_samples : int
        Expected number of samples (the actual number differs by the rounding of each face's share).
    rng : numpy.random.Generator

    Returns
    -------
    points : (N, 3) float64, model units
    face : (N,) int64
    """
    if int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples={n_samples!r}: must be a positive integer")
    area = face_areas(mesh)
    total = float(area.sum())
    if not total > 0:
        raise ValueError(f"{mesh.source}: the surface has zero area; it cannot be sampled")
    m = area.shape[0]
    # Per-face random numbers are drawn first, one fixed set per face, so that a change in one
    # face's count (a small change of the geometry) changes only that face's samples.
    extra = rng.random(m)
    offset = rng.random((m, 2))
    expected = n_samples * area / total
    base = np.floor(expected)
    count = (base + (extra < expected - base)).astype(np.int64)
    face = np.repeat(np.arange(m), count)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    k = np.arange(face.shape[0]) - np.repeat(start, count)
    r = np.mod(offset[face] + k[:, None] * _R2_STEP[None, :], 1.0)
    r1 = np.sqrt(r[:, 0])
    r2 = r[:, 1]
    tri = mesh.vertices[mesh.faces[face]]
    points = ((1.0 - r1)[:, None] * tri[:, 0] + (r1 * (1.0 - r2))[:, None] * tri[:, 1]
              + (r1 * r2)[:, None] * tri[:, 2])
    return points, face


# --------------------------------------------------------------------------- RMS and MRMS


@dataclass(frozen=True)
class OneSidedRms:
    """RMS distance from the samples of one surface to another surface.

    Attributes
    ----------
    rms : float, model units
    stderr : float, model units
        Standard error of ``rms`` from the sampling (see the module docstring).
    max_distance : float, model units
        Largest sampled distance (a lower bound of the one-sided Hausdorff distance).
    n_samples : int
    """

    rms: float
    stderr: float
    max_distance: float
    n_samples: int


def one_sided_rms(samples, target: SurfaceIndex | Mesh) -> OneSidedRms:
    """RMS of the distances from ``samples`` ((N, 3), area-uniform on a surface) to ``target``."""
    index = target if isinstance(target, SurfaceIndex) else surface_index(target)
    d, _, _ = index.closest_points(samples)
    d2 = d * d
    n = d2.shape[0]
    mean = float(d2.mean())
    rms = float(np.sqrt(mean))
    se_mean = float(d2.std(ddof=1) / np.sqrt(n)) if n > 1 else float("inf")
    stderr = se_mean / (2.0 * rms) if rms > 0 else 0.0
    return OneSidedRms(rms=rms, stderr=stderr, max_distance=float(d.max()), n_samples=int(n))


@dataclass(frozen=True)
class MrmsResult:
    """MRMS of two meshes.

    Attributes
    ----------
    mrms : float
        ``max(a_to_b.rms, b_to_a.rms) / diagonal`` (relative to the bounding-box diagonal).
    stderr : float
        Standard error of ``mrms`` (that of the larger side, relative).
    mrms_abs : float, model units
    a_to_b, b_to_a : OneSidedRms
    diagonal : float, model units
        Diagonal of the bounding box of both meshes.
    n_samples : int
        Samples requested per mesh.
    seed : int
    """

    mrms: float
    stderr: float
    mrms_abs: float
    a_to_b: OneSidedRms
    b_to_a: OneSidedRms
    diagonal: float
    n_samples: int
    seed: int

    def to_dict(self) -> dict:
        side = lambda s: {"rms": s.rms, "rms_relative": s.rms / self.diagonal, "stderr": s.stderr,  # noqa: E731
                          "max_distance": s.max_distance, "n_samples": s.n_samples}
        return {
            "mrms": self.mrms,
            "mrms_stderr": self.stderr,
            "mrms_abs": self.mrms_abs,
            "diagonal": self.diagonal,
            "a_to_b": side(self.a_to_b),
            "b_to_a": side(self.b_to_a),
            "n_samples_requested": self.n_samples,
            "seed": self.seed,
        }


def _check_samples(n_samples) -> int:
    if isinstance(n_samples, bool) or int(n_samples) != n_samples or n_samples < 100:
        raise ValueError(f"n_samples={n_samples!r}: must be an integer >= 100")
    return int(n_samples)


def mrms(a: Mesh, b: Mesh, *, n_samples: int = DEFAULT_SAMPLES, seed: int = 0) -> MrmsResult:
    """Maximum of the two one-sided RMS surface distances of ``a`` and ``b``, relative to the bounding-box diagonal.

    Parameters
    ----------
    a, b : Mesh
    n_samples : int
        Samples per mesh (stratified by face area).
    seed : int
        Seeds the sampling of each mesh (the same seed for both: the result is symmetric exactly).

    Returns
    -------
    MrmsResult
    """
    n_samples = _check_samples(n_samples)
    sa, _ = sample_surface(a, n_samples, np.random.default_rng(seed))
    sb, _ = sample_surface(b, n_samples, np.random.default_rng(seed))
    ab = one_sided_rms(sa, b)
    ba = one_sided_rms(sb, a)
    lo = np.minimum(a.bounds()[0], b.bounds()[0])
    hi = np.maximum(a.bounds()[1], b.bounds()[1])
    diag = float(np.linalg.norm(hi - lo))
    if not diag > 0:
        raise ValueError(f"{a.source}, {b.source}: the meshes have a zero bounding-box diagonal")
    worst = ab if ab.rms >= ba.rms else ba
    return MrmsResult(mrms=worst.rms / diag, stderr=worst.stderr / diag, mrms_abs=worst.rms, a_to_b=ab, b_to_a=ba,
                      diagonal=diag, n_samples=n_samples, seed=int(seed))


class MrmsReference:
    """MRMS of many meshes against one reference, reusing the reference's samples and index.

    ``MrmsReference(a, n_samples=N, seed=s).mrms(b)`` equals ``mrms(a, b, n_samples=N, seed=s)``.
    """

    def __init__(self, reference: Mesh, *, n_samples: int = DEFAULT_SAMPLES, seed: int = 0) -> None:
        self.reference = reference
        self.n_samples = _check_samples(n_samples)
        self.seed = int(seed)
        self._samples, _ = sample_surface(reference, self.n_samples, np.random.default_rng(self.seed))
        self._index = surface_index(reference)

    def mrms(self, other: Mesh) -> MrmsResult:
        sb, _ = sample_surface(other, self.n_samples, np.random.default_rng(self.seed))
        ab = one_sided_rms(self._samples, other)
        ba = one_sided_rms(sb, self._index)
        a = self.reference
        lo = np.minimum(a.bounds()[0], other.bounds()[0])
        hi = np.maximum(a.bounds()[1], other.bounds()[1])
        diag = float(np.linalg.norm(hi - lo))
        worst = ab if ab.rms >= ba.rms else ba
        return MrmsResult(mrms=worst.rms / diag, stderr=worst.stderr / diag, mrms_abs=worst.rms, a_to_b=ab,
                          b_to_a=ba, diagonal=diag, n_samples=self.n_samples, seed=self.seed)
