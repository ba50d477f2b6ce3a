"""Stimulus geometry in plain numpy: lattices, the subdivided icosahedron, face pairs, contrast and frequency.

Nothing here needs a GL context; the renderer (:mod:`stimuli.render`) draws what these functions build.

Face pairs follow the JND model's convention (``jnd.topology``): a pair is four vertex indices
``(e0, e1, a, b)``; face A is ``(e0, e1, a)`` and face B is ``(e1, e0, b)`` in the mesh's winding
order, ``e0 -> e1`` is the shared edge as face A traverses it, and ``a``, ``b`` are the vertices
opposite the shared edge.  The *frequency of a face pair* is the one of paper §3.2 as the JND model
computes it: the on-screen length of the segment ``a -> b`` in pixels, projected with the full
perspective of :class:`jnd.display.Camera` (foreshortening included,
:meth:`~jnd.display.Camera.length_px`), converted to cycles per degree by Eq. (4)
(:meth:`~jnd.display.Display.cycles_per_degree`).  The *contrast of a face pair* is Eq. (2)
(:func:`jnd.contrast.pair_contrast`).
"""

from __future__ import annotations

import numpy as np

from jnd import topology
from jnd.contrast import pair_contrast
from jnd.display import Camera, Display, Viewing


# --------------------------------------------------------------------------- normals and face pairs
# One implementation of each, the JND model's (jnd.topology), so that a stimulus's pairs and normals
# are exactly those the model sees.


def face_normals(vertices, faces) -> np.ndarray:
    """Unit normals of triangles by the right-hand rule on their winding ((m, 3); zero for zero-area
    faces, which the renderer then draws with luminance 0: their Eq. 1 is undefined)."""
    return topology.face_normals(vertices, faces)


def vertex_normals(vertices, faces) -> np.ndarray:
    """Area-weighted vertex normals ((n, 3) float64, unit; zero for unreferenced vertices), the JND
    model's default displacement direction."""
    return topology.area_weighted_vertex_normals(vertices, faces)


def face_pairs(faces) -> tuple[np.ndarray, np.ndarray]:
    """Face pairs across interior, consistently oriented, manifold edges.

    Returns
    -------
    pairs : (p, 4) int64
        ``(e0, e1, a, b)`` as in the module docstring.
    pair_faces : (p, 2) int64
        Indices of face A and face B in ``faces``.
    """
    pairing = topology.pair_faces(faces)
    return pairing.pairs, pairing.pair_faces


def pairs_of_vertex(pairs, vertex: int) -> np.ndarray:
    """Indices of the pairs a displacement of ``vertex`` changes: those it belongs to in any role (paper Fig. 8)."""
    return np.flatnonzero(np.any(np.asarray(pairs) == int(vertex), axis=1))


def pair_normals(vertices, pairs) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals of face A ``(e0, e1, a)`` and face B ``(e1, e0, b)`` of each pair ((p, 3) each)."""
    v = np.asarray(vertices, dtype=np.float64)
    p = np.asarray(pairs, dtype=np.int64)
    na = face_normals(v, p[:, [0, 1, 2]])
    nb = face_normals(v, p[:, [1, 0, 3]])
    return na, nb


def pair_contrasts(vertices, pairs, light) -> np.ndarray:
    """Eq. (2) for each pair ((p,) float64) under the unit model-space ``light`` (towards the light)."""
    na, nb = pair_normals(vertices, pairs)
    return pair_contrast(na, nb, np.asarray(light, dtype=np.float64))


def pair_frequencies_cpd(vertices, pairs, camera: Camera, display: Display) -> np.ndarray:
    """Frequency of each pair, cycles per degree ((p,)), as the JND model defines it (module docstring)."""
    v = np.asarray(vertices, dtype=np.float64)
    p = np.asarray(pairs, dtype=np.int64)
    return Viewing(display=display, camera=camera).frequency_cpd(v[p[:, 2]], v[p[:, 3]])


# --------------------------------------------------------------------------- the regular triangulated plane


def triangular_lattice(half_columns: int, half_rows: int, edge: float = 1.0) -> tuple[np.ndarray, np.ndarray, int]:
    """A patch of the regular (equilateral) triangular lattice in the plane, centred on a vertex.

    Columns run along the second coordinate ``w``: column ``i`` (``-half_columns .. half_columns``)
    sits at ``u = i * edge * sqrt(3)/2`` and its vertices at ``w = (j + (i mod 2)/2) * edge``,
    ``j = -half_rows .. half_rows``.  Every interior vertex has six neighbours at distance ``edge``,
    in the directions 30, 90, 150, 210, 270 and 330 degrees from the ``u`` axis, and every face
    pair has its two opposite vertices ``sqrt(3) * edge`` apart.

    Parameters
    ----------
    half_columns, half_rows : int
        Columns and rows on each side of the central vertex (>= 1).
    edge : float, model units
        Edge length of the triangles.

    Returns
    -------
    uw : (n, 2) float64, model units
        Vertex positions in the plane.
    faces : (m, 3) int64
        Triangles, counter-clockwise seen from ``+u x +w``.
    centre : int
        Index of the vertex at ``(0, 0)``.
    """
    for name, value in (("half_columns", half_columns), ("half_rows", half_rows)):
        if int(value) != value or value < 1:
            raise ValueError(f"{name}={value!r}: must be an integer >= 1")
    if not np.isfinite(edge) or edge <= 0:
        raise ValueError(f"edge={edge!r}: must be a finite length > 0 (model units)")
    hc, hr = int(half_columns), int(half_rows)
    cols = np.arange(-hc, hc + 1)
    rows = np.arange(-hr, hr + 1)
    nr = rows.size
    ii, jj = np.meshgrid(cols, rows, indexing="ij")
    u = ii * edge * np.sqrt(3.0) / 2.0
    w = (jj + (ii % 2) / 2.0) * edge
    uw = np.stack([u.ravel(), w.ravel()], axis=1)

    def idx(ci, rj):
        return (ci + hc) * nr + (rj + hr)

    tris = []
    for i in cols[:-1]:
        j = rows[:-1]
        a, b = idx(i, j), idx(i + 1, j)
        c, d = idx(i, j + 1), idx(i + 1, j + 1)
        if i % 2 == 0:  # column i+1 is offset by +edge/2
            tris.append(np.stack([a, b, c], axis=1))
            tris.append(np.stack([c, b, d], axis=1))
        else:  # column i is offset by +edge/2
            tris.append(np.stack([a, b, d], axis=1))
            tris.append(np.stack([a, d, c], axis=1))
    faces = np.concatenate(tris).astype(np.int64)
    # Orient every triangle counter-clockwise in (u, w).
    p = uw[faces]
    signed = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    flip = signed < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return uw, faces, int(idx(0, 0))


def tilted_plane_basis(tilt_deg: float) -> np.ndarray:
    """Rows ``U, W, N``: the in-plane axes and the normal of a plane tilted back by ``tilt_deg``.

    The plane contains the model ``x`` axis (``U``); its in-plane "up" axis ``W`` is the model ``y``
    axis rotated by ``tilt_deg`` about ``x`` so that the top of the plane recedes from a viewer on
    the ``+z`` side; ``N = U x W`` is its normal, towards that viewer and tilted upwards.
    """
    t = np.deg2rad(tilt_deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, np.cos(t), -np.sin(t)], [0.0, np.sin(t), np.cos(t)]])


# --------------------------------------------------------------------------- the subdivided icosahedron


def icosahedron() -> tuple[np.ndarray, np.ndarray]:
    """The regular icosahedron inscribed in the unit sphere: (12, 3) vertices, (20, 3) outward-wound faces."""
    phi = (1.0 + np.sqrt(5.0)) / 2.0
    v = np.array(
        [[-1, phi, 0], [1, phi, 0], [-1, -phi, 0], [1, -phi, 0],
         [0, -1, phi], [0, 1, phi], [0, -1, -phi], [0, 1, -phi],
         [phi, 0, -1], [phi, 0, 1], [-phi, 0, -1], [-phi, 0, 1]],
        dtype=np.float64,
    )
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
         [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
         [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
         [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]],
        dtype=np.int64,
    )
    return v, f


def subdivide_to_sphere(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """One 1-to-4 midpoint subdivision, new vertices pushed out to the unit sphere.

    Each edge gets one new vertex (shared by the two faces across it), the normalised midpoint of its
    ends; each triangle ``(a, b, c)`` becomes ``(a, ab, ca)``, ``(b, bc, ab)``, ``(c, ca, bc)`` and
    ``(ab, bc, ca)``, which keeps the winding.  Old vertices keep their indices.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = v.shape[0]
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.minimum(edges[:, 0], edges[:, 1]) * np.int64(n) + np.maximum(edges[:, 0], edges[:, 1])
    uniq, inverse = np.unique(key, return_inverse=True)
    inverse = inverse.reshape(-1)
    lo, hi = uniq // n, uniq % n
    mid = v[lo] + v[hi]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    m = f.shape[0]
    ab, bc, ca = (n + inverse[k * m:(k + 1) * m] for k in range(3))
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    new_faces = np.concatenate([
        np.stack([a, ab, ca], axis=1), np.stack([b, bc, ab], axis=1),
        np.stack([c, ca, bc], axis=1), np.stack([ab, bc, ca], axis=1),
    ])
    return np.concatenate([v, mid]), new_faces


def icosphere(subdivisions: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The icosahedron subdivided ``subdivisions`` times on the unit sphere (paper §3.3.2 uses 3).

    Returns ``(10 * 4**k + 2, 3)`` vertices and ``(20 * 4**k, 3)`` outward-wound faces.
    """
    if int(subdivisions) != subdivisions or not (0 <= subdivisions <= 7):
        raise ValueError(f"subdivisions={subdivisions!r}: must be an integer in 0..7")
    v, f = icosahedron()
    for _ in range(int(subdivisions)):
        v, f = subdivide_to_sphere(v, f)
    return v, f


# --------------------------------------------------------------------------- root finding


def solve_bracketed(fn, lo: float, hi: float, *, xtol: float = 0.0, rtol: float = 1e-13, max_iter: int = 200) -> float:
    """Root of ``fn`` in ``[lo, hi]`` where ``fn(lo) <= 0 <= fn(hi)``, by Brent's method.

    ``stimuli`` may only import jnd, numpy, moderngl and glfw (DESIGN.md), so this stands in for
    ``scipy.optimize.brentq`` (Brent 1973, *Algorithms for Minimization without Derivatives*, ch. 4):
    inverse quadratic interpolation or secant steps inside a bracket that always holds the root,
    with a bisection whenever a step would not shrink it fast enough.  The root is returned to
    within ``xtol + rtol * |x|``, in about 8-12 evaluations where bisection needs about 45.

    Raises
    ------
    ValueError
        If ``fn(lo) > 0`` or ``fn(hi) < 0`` (the root is not bracketed).
    """
    a, b = float(lo), float(hi)
    fa, fb = float(fn(a)), float(fn(b))
    if fa > 0 or fb < 0:
        raise ValueError(f"solve_bracketed: root not bracketed by [{lo!r}, {hi!r}] (f = {fa!r}, {fb!r})")
    if fa == 0:
        return a
    if fb == 0:
        return b
    c, fc = a, fa
    d = e = b - a
    for _ in range(max_iter):
        if (fb > 0) == (fc > 0):  # keep the root between b and c
            c, fc = a, fa
            d = e = b - a
        if abs(fc) < abs(fb):  # b is the best estimate so far
            a, b, c = b, c, b
            fa, fb, fc = fb, fc, fb
        tol = 0.5 * (xtol + rtol * abs(b)) + 2.0 * np.finfo(float).eps * abs(b)
        half = 0.5 * (c - b)
        if abs(half) <= tol or fb == 0:
            return b
        if abs(e) >= tol and abs(fa) > abs(fb):
            s = fb / fa
            if a == c:  # secant
                p, q = 2.0 * half * s, 1.0 - s
            else:  # inverse quadratic interpolation
                qa, r = fa / fc, fb / fc
                p = s * (2.0 * half * qa * (qa - r) - (b - a) * (r - 1.0))
                q = (qa - 1.0) * (r - 1.0) * (s - 1.0)
            if p > 0:
                q = -q
            p = abs(p)
            if 2.0 * p < min(3.0 * half * q - abs(tol * q), abs(e * q)):
                e, d = d, p / q
            else:
                d = e = half
        else:
            d = e = half
        a, fa = b, fb
        b += d if abs(d) > tol else (tol if half > 0 else -tol)
        fb = float(fn(b))
    return b


def bracket_and_solve(fn, lo: float, hi: float, *, limit: float, error: str, xtol: float = 0.0,
                      rtol: float = 1e-13) -> float:
    """Root of an increasing ``fn`` above ``lo``: double ``hi`` until ``fn(hi) >= 0``, then :func:`solve_bracketed`.

    The step both stimulus builders share: the quantity solved for (a displacement, a radius, an
    edge) grows from ``lo`` (where ``fn <= 0``) and ``hi`` is a first guess; ``hi`` is doubled while
    ``fn(hi) < 0``, and a ``hi`` beyond ``limit`` means the target cannot be reached.

    Parameters
    ----------
    fn : callable float -> float
        Increasing near the root, ``fn(lo) <= 0``.
    lo, hi : float
        Lower end and first upper end of the bracket.
    limit : float
        Largest upper end allowed (``hi`` itself when no growth is allowed).
    error : str
        Message of the ``ValueError`` raised when ``hi`` would pass ``limit`` (it names the
        parameter that cannot be reached).
    xtol, rtol : float
        As :func:`solve_bracketed`.
    """
    while fn(hi) < 0.0:
        hi *= 2.0
        if hi > limit:
            raise ValueError(error)
    return solve_bracketed(fn, lo, hi, xtol=xtol, rtol=rtol)
