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
  (Ericson, *Real-Time Collision Detection*, §5.1.5), found through the bounding-volume hierarchy of
  :mod:`jnd.closest`, whose time per query does not grow with the distance between the meshes.
  The result is the exact minimum over all triangles, not an approximation from the nearest
  vertices or centroids.  (Until this module used a sparse uniform grid, whose queries visit every
  cell within the distance found: 75 s for a noisy copy 10 % of the diagonal away; libigl's and
  point-cloud-utils' AABB trees give the same distances, slower: ``benchmarks/bench_apps.py``.)
- The diagonal is that of the bounding box of both meshes together, so that MRMS is symmetric in
  its arguments; for two meshes that differ by small displacements it equals either one's diagonal
  to within the displacement.
- Each mesh is sampled with a generator seeded by ``seed`` alone (not by its position in the call),
  so ``mrms(A, B)`` and ``mrms(B, A)`` use the same samples and are equal exactly.
- For ``mrms(A, A)`` every sample lies on A, and the distance is zero up to floating-point
  rounding of the sample positions (about 1e-16 of the coordinates).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

import checks

from . import _aot
from .closest import SurfaceIndex
from .closest import surface_index as _surface_index
from .mesh import Mesh, check_geometry

#: Default number of surface samples per mesh.
DEFAULT_SAMPLES = 200_000
#: Memory an MRMS needs per requested sample, bytes (measured: 180-400 above the meshes' own, the
#: sampling temporaries and both sides' distances; see :func:`mrms_memory_bytes`).
BYTES_PER_SAMPLE = 400
#: Largest memory an MRMS may take for its samples (2 GiB: about 5 million samples per mesh).
MEMORY_LIMIT_BYTES = 2 * 2**30


def surface_index(mesh: Mesh) -> SurfaceIndex:
    """Build the exact closest-point index of a mesh's faces (:func:`jnd.closest.surface_index`)."""
    return _surface_index(mesh.vertices, mesh.faces, source=mesh.source)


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
    if not np.isfinite(total):
        raise ValueError(f"{mesh.source}: the surface's area overflows double precision (coordinates up to "
                         f"{float(np.max(np.abs(mesh.vertices))):.3g}); rescale the mesh")
    m = area.shape[0]
    # Per-face random numbers are drawn first, one fixed set per face, so that a change in one
    # face's count (a small change of the geometry) changes only that face's samples.
    extra = rng.random(m)
    offset = rng.random((m, 2))
    expected = n_samples * area / total
    base = np.floor(expected)
    count = (base + (extra < expected - base)).astype(np.int64)
    return _aot.function("face_samples")(mesh.vertices, mesh.faces, count, offset, _R2_STEP[0], _R2_STEP[1])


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


def mrms_memory_bytes(n_samples: int) -> int:
    """Estimated memory, bytes, of an MRMS with ``n_samples`` samples per mesh (above the meshes themselves)."""
    return int(BYTES_PER_SAMPLE * n_samples)


def check_samples(name: str, n_samples) -> int:
    """``n_samples`` as an int >= 100 whose memory (:func:`mrms_memory_bytes`) fits :data:`MEMORY_LIMIT_BYTES`.

    ``name`` is the option or parameter the message names (``--samples``, ``n_samples``).
    """
    n = checks.integer(name, n_samples, lo=100)
    checks.memory_budget(checks.describe(name, n_samples), mrms_memory_bytes(n), limit_bytes=MEMORY_LIMIT_BYTES,
                         hint=f"at most {MEMORY_LIMIT_BYTES // BYTES_PER_SAMPLE} samples per mesh")
    return n


def _check_samples(n_samples) -> int:
    return check_samples("n_samples", n_samples)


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
    check_geometry(a)  # coordinates whose squared distances stay in double precision
    check_geometry(b)

    def prepare(source: Mesh, target: Mesh):
        return sample_surface(source, n_samples, np.random.default_rng(seed))[0], surface_index(target)

    # The two sides' sampling and index building run side by side where numba's builders release the GIL (the
    # ahead-of-time ones, jnd._aot, hold it: then one after the other); the queries, parallel themselves, run
    # one after the other.
    with ThreadPoolExecutor(max_workers=1) as pool:
        future = pool.submit(prepare, b, a)
        sa, index_b = prepare(a, b)
        sb, index_a = future.result()
    ab = one_sided_rms(sa, index_b)
    ba = one_sided_rms(sb, index_a)
    diag = union_diagonal(a, b)
    if not diag > 0:
        raise ValueError(f"{a.source}, {b.source}: the meshes have a zero bounding-box diagonal")
    worst = ab if ab.rms >= ba.rms else ba
    return MrmsResult(mrms=worst.rms / diag, stderr=worst.stderr / diag, mrms_abs=worst.rms, a_to_b=ab, b_to_a=ba,
                      diagonal=diag, n_samples=n_samples, seed=int(seed))


def _bounds(mesh: Mesh, used: np.ndarray | None = None) -> np.ndarray:
    """:meth:`Mesh.bounds` (the box of the referenced vertices), given their indices ``used`` if known."""
    if used is None:
        return mesh.bounds()
    v = mesh.vertices[used]
    return np.stack([v.min(axis=0), v.max(axis=0)])


def union_diagonal(a: Mesh, b: Mesh) -> float:
    """Diagonal of the bounding box of both meshes together, model units."""
    return _union_diagonal(a.bounds(), b.bounds())


def _union_diagonal(ba: np.ndarray, bb: np.ndarray) -> float:
    return float(np.linalg.norm(np.maximum(ba[1], bb[1]) - np.minimum(ba[0], bb[0])))


class MrmsReference:
    """MRMS of many meshes against one reference, reusing the reference's samples and index.

    ``MrmsReference(a, n_samples=N, seed=s).mrms(b)`` equals ``mrms(a, b, n_samples=N, seed=s)``.
    ``index`` reuses an existing :func:`surface_index` of ``reference`` (e.g. of a reference with
    more samples).  The reference's own samples are drawn on first use (the side towards the
    reference, :meth:`one_sided_to_reference`, does not need them).
    """

    def __init__(self, reference: Mesh, *, n_samples: int = DEFAULT_SAMPLES, seed: int = 0,
                 index: SurfaceIndex | None = None) -> None:
        check_geometry(reference)
        self.reference = reference
        self.n_samples = _check_samples(n_samples)
        self.seed = int(seed)
        self.index = surface_index(reference) if index is None else index
        self._samples = None
        # The referenced vertices, for the bounding boxes of the reference and of meshes with its faces.
        self._used = reference.referenced_indices()
        self._bounds = _bounds(reference, self._used)

    @property
    def samples(self) -> np.ndarray:
        """(N, 3) float64: the reference's surface samples (:func:`sample_surface` with ``seed``)."""
        if self._samples is None:
            self._samples, _ = sample_surface(self.reference, self.n_samples, np.random.default_rng(self.seed))
        return self._samples

    def diagonal(self, other: Mesh) -> float:
        """:func:`union_diagonal` of the reference and ``other``."""
        same_faces = other.faces is self.reference.faces or (
            other.faces.shape == self.reference.faces.shape and np.array_equal(other.faces, self.reference.faces))
        return _union_diagonal(self._bounds, _bounds(other, self._used if same_faces else None))

    def one_sided_to_reference(self, other: Mesh) -> OneSidedRms:
        """RMS distance from ``other``'s samples to the reference (one side of :meth:`mrms`, no index of ``other``)."""
        sb, _ = sample_surface(other, self.n_samples, np.random.default_rng(self.seed))
        return one_sided_rms(sb, self.index)

    def mrms(self, other: Mesh, *, to_reference: OneSidedRms | None = None) -> MrmsResult:
        """MRMS of the reference and ``other``.

        ``to_reference`` is :meth:`one_sided_to_reference` of this same ``other``, when already
        computed (the result is then the same, without computing that side again).
        """
        check_geometry(other)
        ab = one_sided_rms(self.samples, other)
        ba = self.one_sided_to_reference(other) if to_reference is None else to_reference
        diag = self.diagonal(other)
        worst = ab if ab.rms >= ba.rms else ba
        return MrmsResult(mrms=worst.rms / diag, stderr=worst.stderr / diag, mrms_abs=worst.rms, a_to_b=ab,
                          b_to_a=ba, diagonal=diag, n_samples=self.n_samples, seed=self.seed)
