"""Reading and validating triangle meshes: OBJ, PLY, OFF and STL.

Results of the JND model are indexed like the vertices of the input *file*.  trimesh does not keep
that indexing for every format (for OBJ it drops vertices no face references and splits vertices
at texture seams), so OBJ files are parsed here; PLY, OFF and STL go through trimesh with
``process=False``, which keeps the file's vertices as they are.  PLY files that store their faces as
triangle strips (``element tristrips``), which trimesh reads as zero faces, are converted here.

Polygons are triangulated as fans around their first corner.  Every failure is a one-line
:class:`~jnd.errors.MeshError` naming the file and what was expected.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import MeshError

SUPPORTED_SUFFIXES = (".obj", ".ply", ".off", ".stl")


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh as read from a file.

    Attributes
    ----------
    vertices : (n, 3) float64, model units
        In the file's order, including vertices that no face references.
    faces : (m, 3) int64
        Triangles, indices into ``vertices``; polygons of the file are fan-triangulated.
    source : str
        Where the mesh came from (a path, or a description for generated meshes).
    """

    vertices: np.ndarray
    faces: np.ndarray
    source: str = "<array>"

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(self.vertices, dtype=np.float64)
        f = np.ascontiguousarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise MeshError(f"{self.source}: vertices must be an (n, 3) array, got shape {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise MeshError(f"{self.source}: faces must be an (m, 3) array of triangles, got shape {f.shape}")
        v.setflags(write=False)
        f.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def bounds(self) -> np.ndarray:
        """(2, 3) bounding box of the referenced vertices."""
        used = self.vertices[np.unique(self.faces)] if self.n_faces else self.vertices
        return np.stack([used.min(axis=0), used.max(axis=0)])

    def diagonal(self) -> float:
        """Length of the bounding-box diagonal, model units."""
        b = self.bounds()
        return float(np.linalg.norm(b[1] - b[0]))

    def with_vertices(self, vertices) -> "Mesh":
        """The same connectivity with new vertex positions."""
        return Mesh(vertices, self.faces, self.source)


def validate(mesh: Mesh) -> Mesh:
    """Check that a mesh can be used: vertices, faces, finite coordinates, indices in range.

    Raises
    ------
    MeshError
        With a one-line message naming the source and the problem.
    """
    src = mesh.source
    if mesh.n_vertices == 0:
        raise MeshError(f"{src}: the mesh has no vertices")
    if mesh.n_faces == 0:
        raise MeshError(f"{src}: the mesh has no faces (a triangle mesh is expected; "
                        "check the file's format, e.g. tab-separated or triangle-strip files)")
    bad = ~np.all(np.isfinite(mesh.vertices), axis=1)
    if np.any(bad):
        first = int(np.flatnonzero(bad)[0])
        raise MeshError(f"{src}: {int(bad.sum())} vertices have NaN or infinite coordinates "
                        f"(first: vertex {first} = {mesh.vertices[first].tolist()})")
    lo, hi = int(mesh.faces.min()), int(mesh.faces.max())
    if lo < 0 or hi >= mesh.n_vertices:
        raise MeshError(f"{src}: face indices must be in [0, {mesh.n_vertices - 1}], found {lo if lo < 0 else hi}")
    return mesh


def load_mesh(path) -> Mesh:
    """Read and validate a triangle mesh (OBJ, PLY, OFF or STL)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise MeshError(f"{path}: unsupported mesh format {path.suffix!r} (expected {', '.join(SUPPORTED_SUFFIXES)})")
    if not path.is_file():
        raise MeshError(f"{path}: no such mesh file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MeshError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not data.strip():
        raise MeshError(f"{path}: the file is empty")
    if suffix == ".obj":
        vertices, faces = _read_obj(data, path)
    elif suffix == ".ply" and _ply_has_tristrips(data):
        vertices, faces = _read_ply_tristrips(data, path)
    elif suffix == ".off":
        vertices, faces = _read_off(data, path)
    else:
        vertices, faces = _read_with_trimesh(data, suffix, path)
    return validate(Mesh(vertices, faces, str(path)))


# --------------------------------------------------------------------------- polygons


def _fan(polygons: list[list[int]]) -> np.ndarray:
    """Fan-triangulate polygons given as index lists (>= 3 corners each)."""
    tris = [(p[0], p[i], p[i + 1]) for p in polygons for i in range(1, len(p) - 1)]
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


# --------------------------------------------------------------------------- OBJ


def _read_obj(data: bytes, path: Path) -> tuple[np.ndarray, np.ndarray]:
    text = data.decode("utf-8", errors="replace")
    coords: list[str] = []
    polygons: list[list[int]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()  # any whitespace, tabs included
        key = parts[0]
        if key == "v":
            if len(parts) < 4:
                raise MeshError(f"{path}:{lineno}: vertex line needs three coordinates, got {raw.strip()!r}")
            coords.append(" ".join(parts[1:4]))
        elif key == "f":
            if len(parts) < 4:
                raise MeshError(f"{path}:{lineno}: face line needs at least three corners, got {raw.strip()!r}")
            n_v = len(coords)
            poly = []
            for corner in parts[1:]:
                token = corner.split("/", 1)[0]
                try:
                    idx = int(token)
                except ValueError:
                    raise MeshError(f"{path}:{lineno}: face corner {corner!r} is not a vertex index") from None
                if idx == 0:
                    raise MeshError(f"{path}:{lineno}: face index 0 is invalid (OBJ indices start at 1)")
                poly.append(idx - 1 if idx > 0 else n_v + idx)
            polygons.append(poly)
    try:
        vertices = np.array(" ".join(coords).split(), dtype=np.float64).reshape(-1, 3) if coords else np.zeros((0, 3))
    except ValueError:
        raise MeshError(f"{path}: a vertex coordinate is not a number") from None
    return vertices, _fan(polygons)


# --------------------------------------------------------------------------- OFF


def _read_off(data: bytes, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Plain OFF, one vertex or face per line; values after a face's indices (colours) are ignored."""
    text = data.decode("utf-8", errors="replace")
    words = [ln.split("#", 1)[0].split() for ln in text.splitlines()]
    words = [w for w in words if w]
    if not words or not words[0][0].upper().startswith("OFF"):
        raise MeshError(f"{path}: not an OFF file (the first word must be OFF)")
    if words[0][0].upper() != "OFF":
        raise MeshError(f"{path}: only plain OFF is supported, not {words[0][0]!r}")
    # The counts follow "OFF" on the same line or on the next one.
    counts, body = (words[0][1:], words[1:]) if len(words[0]) > 1 else (words[1] if len(words) > 1 else [], words[2:])
    try:
        nv, nf = int(counts[0]), int(counts[1])
        vertices = np.array([w[:3] for w in body[:nv]], dtype=np.float64)
        polygons = [[int(x) for x in w[1:1 + int(w[0])]] for w in body[nv:nv + nf]]
        if vertices.shape != (nv, 3) or len(polygons) != nf or any(len(p) < 3 for p in polygons):
            raise ValueError
    except (IndexError, ValueError):
        raise MeshError(f"{path}: malformed OFF file (counts, vertices or faces do not match the header)") from None
    return vertices, _fan(polygons)


# --------------------------------------------------------------------------- PLY with triangle strips

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _ply_header(data: bytes, path: Path) -> tuple[list[str], int]:
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshError(f"{path}: not a PLY file (missing 'ply' magic or 'end_header')")
    nl = data.find(b"\n", end)
    header = data[:end].decode("ascii", errors="replace").splitlines()
    return [h.strip() for h in header], (nl + 1 if nl >= 0 else len(data))


def _ply_has_tristrips(data: bytes) -> bool:
    end = data.find(b"end_header")
    return end >= 0 and re.search(rb"^element\s+tristrips\b", data[:end], re.M) is not None


def read_ply_elements(data: bytes, path) -> dict[str, dict[str, object]]:
    """Every element of a PLY file: ``{element: {property: values}}``.

    Scalar properties come back as ``(count,)`` arrays, list properties as lists of arrays.  ASCII
    and both binary byte orders are read; elements with only scalar properties (vertices, as every
    common writer stores them) are read in one vectorised step.
    """
    path = Path(path)
    header, pos = _ply_header(data, path)
    fmt = next((h.split()[1] for h in header if h.startswith("format") and len(h.split()) > 1), None)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshError(f"{path}: unknown PLY format {fmt!r}")
    elements: list[tuple[str, int, list[list[str]]]] = []
    for h in header:
        w = h.split()
        if w[:1] == ["element"] and len(w) == 3:
            elements.append((w[1], int(w[2]), []))
        elif w[:1] == ["property"] and elements:
            elements[-1][2].append(w[1:])
    for _, _, props in elements:
        for p in props:
            types = p[1:3] if p[0] == "list" else p[:1]
            if len(p) < (4 if p[0] == "list" else 2) or any(t not in _PLY_TYPES for t in types):
                raise MeshError(f"{path}: unsupported PLY property {' '.join(p)!r}")
    out: dict[str, dict[str, object]] = {}
    try:
        if fmt == "ascii":
            words = data[pos:].decode("ascii", errors="replace").split()
            k = 0
            for name, count, props in elements:
                cols: dict[str, list] = {p[-1]: [] for p in props}
                for _ in range(count):
                    for p in props:
                        if p[0] == "list":
                            n = int(words[k])
                            cols[p[-1]].append(np.array(words[k + 1:k + 1 + n], dtype=_PLY_TYPES[p[2]]))
                            k += 1 + n
                        else:
                            cols[p[-1]].append(words[k])
                            k += 1
                out[name] = {p[-1]: (cols[p[-1]] if p[0] == "list" else np.array(cols[p[-1]], dtype=_PLY_TYPES[p[0]]))
                             for p in props}
        else:
            endian = "<" if fmt == "binary_little_endian" else ">"
            for name, count, props in elements:
                if not any(p[0] == "list" for p in props):
                    dt = np.dtype([(p[-1], endian + _PLY_TYPES[p[0]]) for p in props])
                    arr = np.frombuffer(data, dt, count, pos)
                    pos += count * dt.itemsize
                    out[name] = {p[-1]: arr[p[-1]].copy() for p in props}
                    continue
                cols = {p[-1]: [] for p in props}
                for _ in range(count):
                    for p in props:
                        if p[0] == "list":
                            ct, it = np.dtype(endian + _PLY_TYPES[p[1]]), np.dtype(endian + _PLY_TYPES[p[2]])
                            n = int(np.frombuffer(data, ct, 1, pos)[0])
                            pos += ct.itemsize
                            cols[p[-1]].append(np.frombuffer(data, it, n, pos))
                            pos += n * it.itemsize
                        else:
                            t = np.dtype(endian + _PLY_TYPES[p[0]])
                            cols[p[-1]].append(np.frombuffer(data, t, 1, pos)[0])
                            pos += t.itemsize
                out[name] = {p[-1]: (cols[p[-1]] if p[0] == "list" else np.array(cols[p[-1]])) for p in props}
    except (IndexError, ValueError):
        raise MeshError(f"{path}: PLY data shorter than its header says (truncated or malformed)") from None
    return out


def read_vertex_property(path, name: str) -> np.ndarray:
    """One per-vertex scalar property of a PLY file (e.g. ``jnd`` written by ``jndlab profile``), ``(n,)`` float64."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MeshError(f"{path}: cannot read ({exc.strerror or exc})") from None
    elements = read_ply_elements(data, path)
    vertex = elements.get("vertex")
    if vertex is None:
        raise MeshError(f"{path}: no vertex element")
    if name not in vertex or isinstance(vertex[name], list):
        available = ", ".join(n for n, v in vertex.items() if n not in ("x", "y", "z") and not isinstance(v, list))
        raise MeshError(f"{path}: no vertex property {name!r} (vertex properties besides x, y, z: {available or 'none'})")
    return np.asarray(vertex[name], dtype=np.float64)


def _read_ply_tristrips(data: bytes, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a PLY whose faces are triangle strips (``-1`` separates strips) into triangles."""
    elements = read_ply_elements(data, path)
    vertex, strips = elements.get("vertex"), elements.get("tristrips")
    if vertex is None or strips is None or not all(k in vertex for k in "xyz"):
        raise MeshError(f"{path}: PLY triangle-strip file without a vertex (x, y, z) or tristrips element")
    lists = next((v for v in strips.values() if isinstance(v, list)), None)
    if lists is None:
        raise MeshError(f"{path}: the tristrips element has no list of vertex indices")
    flat = np.concatenate([np.append(np.asarray(s, dtype=np.int64), -1) for s in lists]) if lists else np.zeros(0, np.int64)
    vertices = np.stack([vertex["x"], vertex["y"], vertex["z"]], axis=1).astype(np.float64)
    return vertices, _strips_to_triangles(flat)


def _strips_to_triangles(strips: np.ndarray) -> np.ndarray:
    """Triangle strips (indices, ``-1`` between strips) to triangles with alternating winding.

    In a strip ``s``, triangle ``i`` is ``(s[i], s[i+1], s[i+2])`` for even ``i`` and
    ``(s[i+1], s[i], s[i+2])`` for odd ``i`` so that all keep the orientation of the first.
    Triangles with a repeated index (the "swap" degenerates some exporters use) are dropped.
    """
    ends = np.flatnonzero(strips < 0)
    starts = np.concatenate([[0], ends[:-1] + 1]) if ends.size else np.array([0])
    if not ends.size:
        ends = np.array([strips.size])
    tris = []
    for s0, e in zip(starts, ends):
        s = strips[s0:e]
        if s.size < 3:
            continue
        i = np.arange(s.size - 2)
        a, b, c = s[i], s[i + 1], s[i + 2]
        odd = (i % 2) == 1
        t = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], axis=1)
        tris.append(t)
    if not tris:
        return np.zeros((0, 3), dtype=np.int64)
    t = np.concatenate(tris)
    keep = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
    return t[keep]


# --------------------------------------------------------------------------- trimesh (PLY, STL)


def _read_with_trimesh(data: bytes, suffix: str, path: Path) -> tuple[np.ndarray, np.ndarray]:
    import io

    import trimesh

    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=suffix[1:], process=False, force="mesh")
    except Exception as exc:  # trimesh raises many types for malformed files
        raise MeshError(f"{path}: cannot parse as {suffix[1:].upper()} ({type(exc).__name__}: {exc})") from None
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    return vertices, faces
