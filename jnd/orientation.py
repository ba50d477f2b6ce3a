"""Winding of a mesh's faces: made consistent, and closed surfaces turned outward (done on load).

Real files come wound either way, and the JND model and the renderer both read a face's outside
from its winding (right-hand rule): a closed mesh wound inward is lit from behind under any fixed
light.  :func:`orient` therefore, for each connected component (faces joined across manifold edges,
on vertices merged by position as in :func:`jnd.topology.merge_vertices`):

1. makes the winding consistent where the topology allows it (two faces across a manifold edge
   traverse it in opposite directions), flipping the *fewer* faces: the faces that agree with the
   majority of their component keep the file's winding (ties: the component's lowest-index face
   keeps it);
2. if the component is closed (every edge shared by exactly two faces) and its signed volume is
   negative, flips all its faces so that it is wound outward.

A component that cannot be oriented (a Möbius-like strip: some edge is inconsistent whatever the
flips) is left as the file has it; an open component has no inside, so step 2 does not apply and
only step 1 changes it.  A flipped face ``(a, b, c)`` becomes ``(c, b, a)``: vertices are never
moved or renumbered, so results stay indexed like the file's vertices.

Why not ``trimesh.repair.fix_normals``: it traverses faces in Python with networkx (not a
dependency here, and slow on 10^6 faces), works on the file's vertex indices (so it sees no
adjacency across duplicated vertices, as STL files and texture seams store them), aligns each
component with an arbitrary first face instead of its majority, and without ``multibody`` checks
the volume of the whole mesh only.  The test suite compares both on real meshes.  One limit shared
with trimesh's ``multibody=True``: the inner wall of a hollow solid (a closed shell inside another,
correctly wound inward) is turned outward too; ``--keep-orientation`` keeps such files as they are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _aot
from ._forked import worker_count
from ._threads import concurrently
from .mesh import Mesh
from .topology import EdgeMap, edge_map, merge_vertices


#: Faces per block of the signed-volume sum.
_CHUNK = 1 << 16


@dataclass(frozen=True)
class Orientation:
    """What :func:`orient` found and changed.

    Attributes
    ----------
    faces_flipped : int
        Faces whose winding was reversed (0 when the file's winding was kept).
    components : int
        Connected components (across manifold edges).
    closed_components : int
        Components where every edge has exactly two faces.
    inverted_components : int
        Closed components wound inward (negative signed volume), turned outward.
    rewound_components : int
        Components whose faces were inconsistently wound, made consistent.
    nonorientable_components : int
        Components no flips can make consistent, left as they are.
    kept_file_winding : bool
        True when orientation was not applied (``--keep-orientation``); ``faces_to_flip`` then
        says how many faces it would have flipped.
    faces_to_flip : int
        Faces the orientation flips or would flip.
    """

    faces_flipped: int
    components: int
    closed_components: int
    inverted_components: int
    rewound_components: int
    nonorientable_components: int
    kept_file_winding: bool = False
    faces_to_flip: int = 0

    @property
    def reoriented(self) -> bool:
        return self.faces_flipped > 0

    def to_dict(self) -> dict:
        return {
            "reoriented": self.reoriented,
            "faces_flipped": self.faces_flipped,
            "kept_file_winding": self.kept_file_winding,
            "faces_to_flip": self.faces_to_flip,
            "components": self.components,
            "closed_components": self.closed_components,
            "inverted_components": self.inverted_components,
            "rewound_components": self.rewound_components,
            "nonorientable_components": self.nonorientable_components,
        }

    def describe(self) -> str | None:
        """One line saying what was changed (or would be, with the file's winding kept); None if nothing."""
        what = []
        if self.inverted_components:
            what.append(f"{self.inverted_components} closed component{'s' * (self.inverted_components > 1)} "
                        "wound inward (negative signed volume) turned outward")
        if self.rewound_components:
            what.append(f"{self.rewound_components} component{'s' * (self.rewound_components > 1)} with "
                        "inconsistently wound faces made consistent")
        note = (f"; {self.nonorientable_components} non-orientable component"
                f"{'s' * (self.nonorientable_components > 1)} left as in the file") if self.nonorientable_components else ""
        if self.kept_file_winding:
            if not self.faces_to_flip:
                return None
            return (f"kept the file's winding (--keep-orientation); orienting would flip {self.faces_to_flip} faces: "
                    + ", ".join(what) + note)
        if not self.faces_flipped:
            return f"orientation: {note[2:]}" if note else None
        return (f"reoriented: {self.faces_flipped} faces flipped ({', '.join(what)}){note} "
                "(--keep-orientation keeps the file's winding)")


def _parity_classes(vf: np.ndarray, nu: int) -> tuple:
    """``(edge map, root, flip_raw (bool), conflict, fa)`` of faces ``vf`` (no repeated index; ``nu`` vertices): each
    face's component (its root face) and whether it must flip to agree with the root, along the manifold edges
    (``fa`` the first face of each, ``conflict`` the edges whose faces cannot agree)."""
    emap = edge_map(vf, nu)
    u, order, start, count = emap.u, emap.order, emap.start, emap.count
    two = start[count == 2]
    h1, h2 = order[two], order[two + 1]
    same = (u[h1] == u[h2]).astype(np.int64)  # both traverse the edge the same way
    fa = h1 // 3
    del h1
    fb = h2 // 3
    del h2
    root, flip_raw, conflict = _aot.function("union_with_parity")(vf.shape[0], fa, fb, same)
    return emap, root, flip_raw.astype(bool), conflict, fa


def _signed_volumes(merge, vf: np.ndarray) -> np.ndarray:
    """(k,) six times the signed volume of the tetrahedron of each face ``vf`` and the centre of the bounding box, in
    coordinates divided by the half-extent (the sign of a closed surface's volume does not depend on the reference
    point, nor on a positive scale: the centre keeps the products small for a model far from the origin, and the
    scale keeps the cubes in range for any finite model, where 1e200 would overflow a cube)."""
    pos = merge.positions
    lo, hi = merge.bounds()
    centre = lo / 2.0 + hi / 2.0
    scale = float(np.max(hi / 2.0 - lo / 2.0))
    scale = scale if np.isfinite(scale) and scale > 0.0 else 1.0
    k = vf.shape[0]
    det = np.empty(k)
    with np.errstate(over="ignore", invalid="ignore"):  # non-finite extents: the geometry check names them
        for s in range(0, k, _CHUNK):  # in chunks: a few MiB of temporaries whatever the mesh
            p0, p1, p2 = ((pos[vf[s:s + _CHUNK, j]] - centre) / scale for j in range(3))
            det[s:s + _CHUNK] = (p0[:, 0] * (p1[:, 1] * p2[:, 2] - p1[:, 2] * p2[:, 1])
                                 + p0[:, 1] * (p1[:, 2] * p2[:, 0] - p1[:, 0] * p2[:, 2])
                                 + p0[:, 2] * (p1[:, 0] * p2[:, 1] - p1[:, 1] * p2[:, 0]))
    return det


def orientation_flips(mesh: Mesh) -> tuple[np.ndarray, Orientation]:
    """Which faces of ``mesh`` to flip: ``(flip (m,) bool, report)`` (see the module docstring)."""
    merge = merge_vertices(mesh)
    nu = merge.positions.shape[0]
    # Every file vertex referenced and none merged: the merged indices are the file's.
    mf = mesh.faces if merge.is_identity else merge.file_to_merged[mesh.faces]
    m = mf.shape[0]
    repeated = (mf[:, 0] == mf[:, 1]) | (mf[:, 1] == mf[:, 2]) | (mf[:, 0] == mf[:, 2])
    valid = np.flatnonzero(~repeated)
    vf = mf if valid.size == m else mf[valid]
    k = vf.shape[0]
    # the faces' parity classes, and (for step 2) their signed volumes: independent, so at once on a second core
    # (jnd._threads), before it is known whether a component is closed and needs them; on one core, only then
    if worker_count() > 1:
        (emap, root, flip_raw, conflict, fa), det = concurrently(lambda: _parity_classes(vf, nu),
                                                                 lambda: _signed_volumes(merge, vf))
    else:
        (emap, root, flip_raw, conflict, fa), det = _parity_classes(vf, nu), None
    order, count = emap.order, emap.count

    # Components, their sizes and which ones are closed or non-orientable.
    # Components numbered by their root (the lowest face index, root[r] == r), as np.unique(root) would.
    is_root = root == np.arange(k)
    n_comp = int(np.count_nonzero(is_root))
    comp = np.cumsum(is_root)
    comp -= 1
    comp = comp[root]
    del is_root
    size = np.bincount(comp, minlength=n_comp)
    open_he = np.repeat(count != 2, count)           # half-edges on boundary or non-manifold edges
    open_face = np.zeros(k, dtype=bool)
    open_face[order[open_he] // 3] = True
    nonorientable = np.zeros(n_comp, dtype=bool)
    nonorientable[comp[fa[conflict]]] = True
    del fa, conflict
    closed = (np.bincount(comp, weights=open_face, minlength=n_comp) == 0) & ~nonorientable

    # Step 1: consistent winding with the fewest flips (ties: the root keeps its winding).
    n_flip_raw = np.bincount(comp, weights=flip_raw, minlength=n_comp)
    invert = (n_flip_raw > size / 2) & ~nonorientable
    flip = flip_raw ^ invert[comp]
    flip[nonorientable[comp]] = False
    rewound = np.bincount(comp, weights=flip, minlength=n_comp) > 0

    # Step 2: closed components with a negative signed volume (_signed_volumes) turn outward.
    inward = np.zeros(n_comp, dtype=bool)
    if closed.any():
        if det is None:
            det = _signed_volumes(merge, vf)
        det[flip] = -det[flip]
        volume = np.bincount(comp, weights=det, minlength=n_comp)
        inward = closed & (volume < 0)
        flip ^= inward[comp]

    out = np.zeros(m, dtype=bool)
    out[valid] = flip
    n_flipped = int(out.sum())
    report = Orientation(
        faces_flipped=n_flipped,
        components=int(n_comp),
        closed_components=int(closed.sum()),
        inverted_components=int(inward.sum()),
        rewound_components=int(rewound.sum()),
        nonorientable_components=int(nonorientable.sum()),
        faces_to_flip=n_flipped,
    )
    if valid.size == m:
        mesh.__dict__["_edge_map_valid"] = emap  # the topology of this mesh (or its oriented copy) reuses it
    return out, report


#: Corner k of a flipped face (c, b, a) starts the half-edge that corner _FLIPPED_HALF_EDGE[k] of (a, b, c) started.
_FLIPPED_HALF_EDGE = np.array([1, 0, 2])


def _flipped_edge_map(emap: EdgeMap, faces: np.ndarray, flip: np.ndarray) -> EdgeMap:
    """The edge map of ``faces`` (merged indices, after flipping the rows ``flip``) from the one before.

    Flipping ``(a, b, c)`` to ``(c, b, a)`` keeps its three undirected edges: half-edge ``3f + k``
    of the flipped face lies on the edge of half-edge ``3f + _FLIPPED_HALF_EDGE[k]`` before.  Edges
    keep their order, and within an edge the half-edges stay in face order (a face without a
    repeated index has three distinct edges), so no new sort is needed.
    """
    k = emap.order % 3
    shift = (k == 0).view(np.int8) - (k == 1).view(np.int8)  # _FLIPPED_HALF_EDGE[k] - k
    del k
    if not flip.all():
        shift *= flip[emap.order // 3]
    order = emap.order + shift
    return EdgeMap(u=faces.ravel(), v=np.roll(faces, -1, axis=1).ravel(), order=order, start=emap.start,
                   count=emap.count, keys=emap.keys, n_vertices=emap.n_vertices)


def orient(mesh: Mesh, *, keep: bool = False) -> Mesh:
    """``mesh`` with consistent, outward winding (see the module docstring), its :class:`Orientation` attached.

    With ``keep=True`` the faces are kept as they are and the report says what orienting would flip.
    """
    flip, report = orientation_flips(mesh)
    if keep:
        from dataclasses import replace

        report = replace(report, faces_flipped=0, kept_file_winding=True)
        faces = mesh.faces
    elif report.faces_flipped == mesh.n_faces:
        faces = mesh.faces[:, ::-1].copy()
    elif report.faces_flipped:
        faces = mesh.faces.copy()
        faces[flip] = faces[flip][:, ::-1]
    else:
        faces = mesh.faces
    out = Mesh(mesh.vertices, faces, mesh.source, orientation=report)
    merge = mesh.__dict__["_vertex_merge"]
    out.__dict__["_vertex_merge"] = merge  # same vertices, same referenced set
    emap = mesh.__dict__.get("_edge_map_valid")  # present when no face has a repeated index
    if emap is not None:
        out.__dict__["_edge_map_valid"] = emap if faces is mesh.faces else \
            _flipped_edge_map(emap, out.faces if merge.is_identity else merge.file_to_merged[out.faces], flip)
    return out
