"""Reading and validating triangle meshes: OBJ, PLY, OFF and STL.

Results of the JND model are indexed like the vertices of the input *file*.  trimesh does not keep
that indexing for every format (for OBJ it drops vertices no face references and splits vertices
at texture seams), so OBJ and OFF files are parsed here; so are PLY files (ASCII and binary, one
vectorised read), because trimesh reads zero faces from triangle strips (``element tristrips``,
converted here) and silently invents or drops elements when an ASCII file's counts do not match its
data (refused here).  STL goes through trimesh with ``process=False``, which keeps the file's
vertices as they are.  A UTF-8 byte-order mark at the start of a file is skipped.

On load the winding is made consistent and closed surfaces are turned outward
(:mod:`jnd.orientation`; ``load_mesh(path, orient=False)`` keeps the file's winding).

Polygons are triangulated as fans around their first corner.  Every failure is a one-line
:class:`~jnd.errors.MeshError` naming the file and what was expected.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import JndlabError, MeshError

SUPPORTED_SUFFIXES = (".obj", ".ply", ".off", ".stl")
#: Face indices at or beyond this are refused while parsing (they do not fit an int64 index array).
_MAX_INDEX = 2**62
_BOM = b"\xef\xbb\xbf"  # UTF-8 byte-order mark, which some Windows tools write first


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
    orientation : jnd.orientation.Orientation or None
        What :func:`load_mesh` changed in the file's winding (None for meshes built from arrays).
    """

    vertices: np.ndarray
    faces: np.ndarray
    source: str = "<array>"
    orientation: object = None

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

    def referenced_indices(self) -> np.ndarray:
        """(k,) int64: the indices of the vertices some face references, increasing (``np.unique(faces)``).

        A boolean mask, not ``np.unique``: numpy 2.4's hash-table unique takes 1.2 s for the 1.5 million
        corners of a 250,000-vertex mesh on this project's 2-core machine, the mask 0.01 s.
        """
        return np.flatnonzero(self._referenced_mask())

    def _referenced_mask(self) -> np.ndarray:
        used = np.zeros(self.n_vertices, dtype=bool)
        used[self.faces.ravel()] = True
        return used

    def referenced_vertices(self) -> np.ndarray:
        """(k, 3) float64: the vertices some face references, in file order (all vertices when there are no faces).

        A boolean mask over the vertices (no sort); the vertices themselves when every one is referenced.
        """
        if not self.n_faces:
            return self.vertices
        merge = self.__dict__.get("_vertex_merge")  # jnd.topology.merge_vertices, when computed
        if merge is not None and merge.n_referenced == self.n_vertices:
            return self.vertices
        used = self._referenced_mask()
        return self.vertices if used.all() else self.vertices[used]

    def bounds(self) -> np.ndarray:
        """(2, 3) bounding box of the referenced vertices."""
        merge = self.__dict__.get("_vertex_merge")  # jnd.topology.merge_vertices, when computed
        if merge is not None and merge.is_identity and self.n_faces:
            return merge.bounds()  # the same vertices in the same order: the same numbers, computed once
        used = self.referenced_vertices()
        return np.stack([used.min(axis=0), used.max(axis=0)])

    def diagonal(self) -> float:
        """Length of the bounding-box diagonal, model units."""
        b = self.bounds()
        return float(np.linalg.norm(b[1] - b[0]))

    def with_vertices(self, vertices) -> "Mesh":
        """The same connectivity with new vertex positions."""
        return Mesh(vertices, self.faces, self.source, self.orientation)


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


def load_mesh(path, *, orient: bool = True) -> Mesh:
    """Read and validate a triangle mesh (OBJ, PLY, OFF or STL), oriented unless ``orient=False``.

    Parameters
    ----------
    path : str or Path
    orient : bool
        Make the winding consistent and closed surfaces outward (:func:`jnd.orientation.orient`;
        vertices are never moved or renumbered).  ``False`` keeps the file's winding; the mesh's
        ``orientation`` then says what orienting would have flipped.

    Raises
    ------
    MeshError
        One line naming the file: unsupported format, not a regular file (a directory, a FIFO...),
        unreadable, empty, malformed, no faces, non-finite coordinates, indices out of range.
    """
    from checks import CheckError, input_file

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise MeshError(f"{path}: unsupported mesh format {path.suffix!r} (expected {', '.join(SUPPORTED_SUFFIXES)})")
    try:
        input_file("a mesh", path)
    except CheckError as exc:
        message = str(exc)
        raise MeshError(f"{path}: no such mesh file" if message.endswith(": no such file") else message) from None
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MeshError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not data.strip():
        raise MeshError(f"{path}: the file is empty")
    if suffix == ".obj":
        vertices, faces = _read_obj(data, path)
    elif suffix == ".ply":
        vertices, faces = _read_ply(data, path)
    elif suffix == ".off":
        vertices, faces = _read_off(data, path)
    else:
        _check_stl(data, path)
        vertices, faces = _read_with_trimesh(data, suffix, path)
    del data
    mesh = validate(Mesh(vertices, faces, str(path)))
    del vertices, faces
    from .orientation import orient as _orient

    return _orient(mesh, keep=not orient)


# --------------------------------------------------------------------------- polygons


def _fan(polygons: list[list[int]]) -> np.ndarray:
    """Fan-triangulate polygons given as index lists (>= 3 corners each)."""
    tris = [(p[0], p[i], p[i + 1]) for p in polygons for i in range(1, len(p) - 1)]
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


# --------------------------------------------------------------------------- OBJ


def _read_obj(data: bytes, path: Path) -> tuple[np.ndarray, np.ndarray]:
    text = data.decode("utf-8-sig", errors="replace")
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
                if abs(idx) >= _MAX_INDEX:
                    raise MeshError(f"{path}:{lineno}: face index {token} is out of range (far more than any "
                                    "mesh's vertex count)")
                if idx < 0 and n_v + idx < 0:
                    raise MeshError(f"{path}:{lineno}: face index {idx} counts back past the first vertex (only "
                                    f"{n_v} vertices come before this line)")
                poly.append(idx - 1 if idx > 0 else n_v + idx)
            polygons.append(poly)
    joined = " ".join(coords)
    try:
        if "_" in joined:  # Python's float() reads "1_0" as 10; an OBJ number has no underscores
            raise ValueError
        vertices = np.array(joined.split(), dtype=np.float64).reshape(-1, 3) if coords else np.zeros((0, 3))
    except ValueError:
        bad = next(w for w in joined.split() if not _is_obj_number(w))
        raise MeshError(f"{path}: a vertex coordinate is not a number ({bad!r})") from None
    return vertices, _fan(polygons)


def _is_obj_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return "_" not in word


# --------------------------------------------------------------------------- OFF


def _read_off_triangles(text: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The common OFF file read at numpy's speed: no comments, three coordinates per vertex and triangles
    only, nothing else (no colours).  None when the text is not exactly that (:func:`_read_off` then reads
    it line by line, and reports what is wrong).  bimba.off: 0.25 s line by line."""
    if "#" in text:
        return None
    head = text.split(maxsplit=4)
    if len(head) < 4 or head[0].upper() != "OFF" or not (head[1].isdigit() and head[2].isdigit()):
        return None
    nv, nf = int(head[1]), int(head[2])
    try:
        values = np.array(head[4].split() if len(head) > 4 else [], dtype=np.float64)
    except ValueError:
        return None
    if not head[3].isdigit() or values.size != 3 * nv + 4 * nf:
        return None
    corners = values[3 * nv:].reshape(nf, 4)
    if nf == 0 or np.any(corners[:, 0] != 3):
        return None
    tri = corners[:, 1:]
    if not np.all((tri >= 0) & (tri < nv) & (tri == np.floor(tri))):
        return None
    return values[:3 * nv].reshape(nv, 3), tri.astype(np.int64)


def _read_off(data: bytes, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Plain OFF, one vertex or face per line; values after a face's indices (colours) are ignored."""
    text = data.decode("utf-8-sig", errors="replace")
    fast = _read_off_triangles(text)
    if fast is not None:
        return fast
    words = [ln.split("#", 1)[0].split() for ln in text.splitlines()]
    words = [w for w in words if w]
    if not words or not words[0][0].upper().endswith("OFF"):
        raise MeshError(f"{path}: not an OFF file (the first word must be OFF)")
    if words[0][0].upper() != "OFF":
        raise MeshError(f"{path}: only plain OFF is supported, not {words[0][0]!r}")
    # The counts follow "OFF" on the same line or on the next one.
    counts, body = (words[0][1:], words[1:]) if len(words[0]) > 1 else (words[1] if len(words) > 1 else [], words[2:])
    try:
        nv, nf = int(counts[0]), int(counts[1])
        vertices = np.array([w[:3] for w in body[:nv]], dtype=np.float64)
        faces = body[nv:nv + nf]
        polygons = [[int(x) for x in w[1:1 + int(w[0])]] for w in faces]
        if vertices.shape != (nv, 3) or len(polygons) != nf or any(len(p) < 3 for p in polygons):
            raise ValueError
    except (IndexError, ValueError):
        raise MeshError(f"{path}: malformed OFF file (counts, vertices or faces do not match the header)") from None
    short = next((k for k, (w, p) in enumerate(zip(faces, polygons)) if len(p) != int(w[0])), None)
    if short is not None:
        raise MeshError(f"{path}: face {short} declares {faces[short][0]} corners but lists {len(polygons[short])}")
    if len(body) > nv + nf:
        raise MeshError(f"{path}: {len(body) - nv - nf} line(s) after the {nv} vertices and {nf} faces its header "
                        "counts (the counts are wrong, or the file holds more than one mesh)")
    bad = next((i for p in polygons for i in p if not 0 <= i < nv), None)
    if bad is not None:
        raise MeshError(f"{path}: face indices must be in [0, {nv - 1}], found {bad}")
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


def _parse_ply_header(data: bytes, path: Path):
    header, pos = _ply_header(data, path)
    fmt = next((h.split()[1] for h in header if h.startswith("format") and len(h.split()) > 1), None)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshError(f"{path}: unknown PLY format {fmt!r}")
    elements: list[tuple[str, int, list[list[str]]]] = []
    for h in header:
        w = h.split()
        if w[:1] == ["element"]:
            if len(w) != 3 or not w[2].isdigit():
                raise MeshError(f"{path}: malformed PLY header line {h!r} (expected 'element NAME COUNT')")
            elements.append((w[1], int(w[2]), []))
        elif w[:1] == ["property"] and elements:
            elements[-1][2].append(w[1:])
    for _, _, props in elements:
        for p in props:
            types = p[1:3] if p[0] == "list" else p[:1]
            if len(p) < (4 if p[0] == "list" else 2) or any(t not in _PLY_TYPES for t in types):
                raise MeshError(f"{path}: unsupported PLY property {' '.join(p)!r}")
    return fmt, elements, pos


def _short(path: Path):
    return MeshError(f"{path}: PLY data shorter than its header says (truncated, or element counts that do not "
                     "match the data)")


def _ascii_values(values: np.ndarray, ply_type: str, path: Path) -> np.ndarray:
    """ASCII values (float64) as their property's type; an integer type takes whole numbers in its range only
    (a cast would truncate ``3.7`` to 3 and wrap ``300`` to 44 silently)."""
    dtype = np.dtype(_PLY_TYPES[ply_type])
    if dtype.kind in "iu" and values.size:
        info = np.iinfo(dtype)
        bad = ~((values == np.floor(values)) & (values >= info.min) & (values <= info.max))
        if np.any(bad):
            raise MeshError(f"{path}: PLY value {float(values[bad][0])!r} of a property of type {ply_type} (whole numbers "
                            f"from {info.min} to {info.max})")
    return values.astype(dtype)


def _read_ascii_element(words: list, k: int, count: int, props, path: Path):
    """One element of an ASCII PLY from ``words[k:]``: ``({property: values}, next k)``."""
    n_scalar = len(props)
    if not any(p[0] == "list" for p in props):
        block = words[k:k + count * n_scalar]
        if len(block) < count * n_scalar:
            raise _short(path)
        table = np.array(block, dtype=np.float64).reshape(count, n_scalar)
        return {p[-1]: _ascii_values(table[:, j], p[0], path) for j, p in enumerate(props)}, k + count * n_scalar
    if len(props) == 1 and count:  # faces: try one list length for all
        try:
            c = int(words[k])
        except (IndexError, ValueError):
            raise _short(path) from None
        block = words[k:k + count * (c + 1)]
        if c >= 0 and len(block) == count * (c + 1):
            table = np.array(block, dtype=np.float64).reshape(count, c + 1)
            if np.all(table[:, 0] == c):
                return {props[0][-1]: _ascii_values(table[:, 1:], props[0][2], path)}, k + count * (c + 1)
    cols: dict[str, list] = {p[-1]: [] for p in props}
    for _ in range(count):
        for p in props:
            if p[0] == "list":
                n = int(words[k])
                if n < 0 or k + 1 + n > len(words):
                    raise _short(path)
                cols[p[-1]].append(_ascii_values(np.array(words[k + 1:k + 1 + n], dtype=np.float64), p[2], path))
                k += 1 + n
            else:
                cols[p[-1]].append(float(words[k]))
                k += 1
    return {p[-1]: (cols[p[-1]] if p[0] == "list" else _ascii_values(np.array(cols[p[-1]], dtype=np.float64), p[0], path))
            for p in props}, k


def _read_binary_element(data: bytes, pos: int, count: int, props, endian: str, path: Path):
    """One element of a binary PLY at byte ``pos``: ``({property: values}, next pos)``.

    Scalar-only elements, and elements whose lists all have the length of the first one (faces as
    every common writer stores them), are read in one vectorised step.
    """
    if not any(p[0] == "list" for p in props):
        dt = np.dtype([(p[-1], endian + _PLY_TYPES[p[0]]) for p in props])
        if pos + count * dt.itemsize > len(data):
            raise _short(path)
        arr = np.frombuffer(data, dt, count, pos)
        return {p[-1]: arr[p[-1]].copy() for p in props}, pos + count * dt.itemsize
    if count and props[0][0] == "list":
        ct = np.dtype(endian + _PLY_TYPES[props[0][1]])
        if pos + ct.itemsize > len(data):
            raise _short(path)
        c = int(np.frombuffer(data, ct, 1, pos)[0])
        fields = []
        for j, p in enumerate(props):
            if p[0] == "list":
                fields += [(f"n{j}", endian + _PLY_TYPES[p[1]]), (p[-1], endian + _PLY_TYPES[p[2]], (max(c, 0),))]
            else:
                fields.append((p[-1], endian + _PLY_TYPES[p[0]]))
        dt = np.dtype(fields)
        if c >= 0 and pos + count * dt.itemsize <= len(data):
            arr = np.frombuffer(data, dt, count, pos)
            if all(np.all(arr[f"n{j}"] == c) for j, p in enumerate(props) if p[0] == "list"):
                return {p[-1]: arr[p[-1]].copy() for p in props}, pos + count * dt.itemsize
    cols: dict[str, list] = {p[-1]: [] for p in props}
    for _ in range(count):
        for p in props:
            if p[0] == "list":
                ct, it = np.dtype(endian + _PLY_TYPES[p[1]]), np.dtype(endian + _PLY_TYPES[p[2]])
                if pos + ct.itemsize > len(data):
                    raise _short(path)
                n = int(np.frombuffer(data, ct, 1, pos)[0])
                pos += ct.itemsize
                if n < 0 or pos + n * it.itemsize > len(data):
                    raise _short(path)
                cols[p[-1]].append(np.frombuffer(data, it, n, pos))
                pos += n * it.itemsize
            else:
                t = np.dtype(endian + _PLY_TYPES[p[0]])
                if pos + t.itemsize > len(data):
                    raise _short(path)
                cols[p[-1]].append(np.frombuffer(data, t, 1, pos)[0])
                pos += t.itemsize
    return {p[-1]: (cols[p[-1]] if p[0] == "list" else np.array(cols[p[-1]])) for p in props}, pos


def read_ply_elements(data: bytes, path) -> dict[str, dict[str, object]]:
    """Every element of a PLY file: ``{element: {property: values}}``.

    Scalar properties come back as ``(count,)`` arrays; a list property as a ``(count, c)`` array
    when every list has the same length ``c`` (triangles), else as a list of arrays.  ASCII and both
    binary byte orders are read.  The data must hold exactly what the header's element counts say:
    fewer values (truncated) or values left over (in binary, bytes other than a final line break) are a
    :class:`MeshError`, and so is an ASCII value that its integer property's type cannot hold.
    """
    path = Path(path)
    if data.startswith(_BOM):
        data = data[len(_BOM):]
    fmt, elements, pos = _parse_ply_header(data, path)
    out: dict[str, dict[str, object]] = {}
    try:
        if fmt == "ascii":
            words = data[pos:].decode("ascii", errors="replace").split()
            k = 0
            for name, count, props in elements:
                out[name], k = _read_ascii_element(words, k, count, props, path)
            if k != len(words):
                raise MeshError(f"{path}: the PLY data has {len(words) - k} values more than its header's element "
                                f"counts ({', '.join(f'{n} {c}' for n, c, _ in elements)}) describe")
        else:
            endian = "<" if fmt == "binary_little_endian" else ">"
            for name, count, props in elements:
                out[name], pos = _read_binary_element(data, pos, count, props, endian, path)
            if data[pos:].strip(b" \t\r\n"):
                raise MeshError(f"{path}: the PLY data has {len(data) - pos} bytes more than its header's element "
                                f"counts ({', '.join(f'{n} {c}' for n, c, _ in elements)}) describe")
    except (IndexError, ValueError, OverflowError) as exc:
        if isinstance(exc, MeshError):
            raise
        raise _short(path) if isinstance(exc, IndexError) else \
            MeshError(f"{path}: malformed PLY data (a value is not a number of its property's type)") from None
    return out


def _read_ply(data: bytes, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (x, y, z) and triangles of a PLY file (faces fan-triangulated, triangle strips converted)."""
    elements = read_ply_elements(data, path)
    vertex = elements.get("vertex")
    if vertex is None or not all(k in vertex and not isinstance(vertex[k], list) for k in "xyz"):
        raise MeshError(f"{path}: PLY file without a vertex element with x, y, z properties")
    vertices = np.stack([np.asarray(vertex[k], dtype=np.float64).reshape(-1) for k in "xyz"], axis=1)
    if "tristrips" in elements:
        strips = elements["tristrips"]
        lists = next((v for v in strips.values() if isinstance(v, list) or getattr(v, "ndim", 1) == 2), None)
        if lists is None:
            raise MeshError(f"{path}: the tristrips element has no list of vertex indices")
        flat = np.concatenate([np.append(_whole(s, path), -1) for s in lists]) if len(lists) else \
            np.zeros(0, np.int64)
        return vertices, _strips_to_triangles(flat)
    face = elements.get("face")
    if face is None or not len(next(iter(face.values()), [])):
        raise MeshError(f"{path}: the mesh has no faces (a PLY point cloud: {vertices.shape[0]} vertices and no "
                        "face element; a triangle mesh is expected)")
    idx = face.get("vertex_indices", face.get("vertex_index"))
    if idx is None:
        raise MeshError(f"{path}: the face element has no vertex_indices list")
    if isinstance(idx, list):
        polygons = [_whole(p, path) for p in idx]
        if any(p.size < 3 for p in polygons):
            raise MeshError(f"{path}: a face has fewer than three vertices")
        return vertices, _fan([p.tolist() for p in polygons])
    idx = _whole(idx, path)
    if idx.shape[1] < 3:
        raise MeshError(f"{path}: faces have {idx.shape[1]} vertices; at least three are needed")
    if idx.shape[1] == 3:
        return vertices, idx
    fan = np.arange(1, idx.shape[1] - 1)
    tris = np.stack([np.repeat(idx[:, :1], fan.size, axis=1), idx[:, fan], idx[:, fan + 1]], axis=2)
    return vertices, tris.reshape(-1, 3)


def _whole(indices, path: Path) -> np.ndarray:
    """Vertex indices as int64; indices stored in a float property must be whole numbers (not truncated)."""
    a = np.asarray(indices)
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a) | (a != np.floor(a))
        if np.any(bad):
            raise MeshError(f"{path}: vertex index {float(a[bad][0]):.9g} in the faces: indices must be whole numbers")
    return a.astype(np.int64)


def read_vertex_property(path, name: str) -> np.ndarray:
    """One per-vertex scalar property of a PLY file (e.g. ``jnd`` written by ``jndlab profile``), ``(n,)`` float64."""
    from checks import CheckError, input_file

    path = Path(path)
    try:
        input_file("a PLY file of per-vertex values", path)
        data = path.read_bytes()
    except CheckError as exc:
        raise MeshError(str(exc)) from None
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


def _strips_to_triangles(strips: np.ndarray) -> np.ndarray:
    """Triangle strips (indices, ``-1`` between strips) to triangles with alternating winding.

    In a strip ``s``, triangle ``i`` is ``(s[i], s[i+1], s[i+2])`` for even ``i`` and
    ``(s[i+1], s[i], s[i+2])`` for odd ``i`` so that all keep the orientation of the first.
    Triangles with a repeated index (the "swap" degenerates some exporters use) are dropped.
    """
    s = np.asarray(strips, dtype=np.int64)
    if s.size < 3:
        return np.zeros((0, 3), dtype=np.int64)
    n = s.size
    idx = np.arange(n, dtype=np.int64)
    last_sep = np.maximum.accumulate(np.where(s < 0, idx, -1))  # the separator before each index
    i = idx[:-2]
    a, b, c = s[:-2], s[1:-1], s[2:]
    valid = (a >= 0) & (b >= 0) & (c >= 0)
    odd = ((i - last_sep[:-2] - 1) % 2) == 1  # position of the triangle in its own strip
    t = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], axis=1)[valid]
    keep = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
    return t[keep]


# --------------------------------------------------------------------------- trimesh (PLY, STL)


def _check_stl(data: bytes, path: Path) -> None:
    """An STL that is not ASCII (``solid ... facet``) must be a binary STL of the size its triangle count says
    (84 + 50 n bytes); trimesh would otherwise try its ASCII reader on the bytes and fail with an unrelated error."""
    if len(data) >= 84 and 84 + 50 * int.from_bytes(data[80:84], "little") == len(data):
        return
    if data.lstrip()[:5].lower() == b"solid" and b"facet" in data:
        return
    if len(data) < 84:
        raise MeshError(f"{path}: not an STL file ({len(data)} bytes: neither ASCII 'solid ... facet' nor a binary "
                        "STL's 84-byte header)")
    n = int.from_bytes(data[80:84], "little")
    raise MeshError(f"{path}: a binary STL whose header says {n} triangles ({84 + 50 * n} bytes), in a file of "
                    f"{len(data)} bytes (truncated, or not an STL file)")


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


# --------------------------------------------------------------------------- usable coordinates

#: Coordinates the profile and the MRMS accept: a bounding-box diagonal in [1e-100, 1e100] model units
#: (products of coordinates stay far from double-precision overflow and underflow), at least this fraction
#: of the largest coordinate (double precision then resolves 1/4.5e7 of the model's extent).
DIAGONAL_RANGE = (1e-100, 1e100)
MIN_EXTENT_TO_COORDINATE = 1e-8


def check_geometry(mesh: Mesh) -> float:
    """The bounding-box diagonal of ``mesh``, or a :class:`JndlabError` naming what makes its coordinates unusable:
    all vertices at one point, coordinates whose differences overflow, or an extent too small for
    double precision to resolve beside the coordinates' magnitude."""
    cached = mesh.__dict__.get("_checked_diagonal")  # meshes are immutable: checked once
    if cached is not None:
        return cached
    src = mesh.source
    used = mesh.referenced_vertices()
    if used.size == 0:
        raise JndlabError(f"{src}: no vertices")
    lo, hi = mesh.bounds() if mesh.n_faces else (used.min(axis=0), used.max(axis=0))
    magnitude = float(np.max(np.maximum(np.abs(lo), np.abs(hi))))
    with np.errstate(over="ignore", invalid="ignore"):
        span = hi - lo
        top = float(np.max(span))
        diagonal = float(top * np.sqrt(np.sum((span / top) ** 2))) if top > 0 and np.isfinite(top) else top
    if not np.isfinite(diagonal):
        raise JndlabError(f"{src}: coordinates too large (up to {magnitude:.3g}): the bounding box overflows double "
                          "precision; rescale the mesh")
    if diagonal == 0.0:
        raise JndlabError(f"{src}: all {used.shape[0]} vertices the faces use are at the same point "
                          f"{lo.tolist()}: no surface to profile")
    if not DIAGONAL_RANGE[0] <= diagonal <= DIAGONAL_RANGE[1]:
        raise JndlabError(f"{src}: bounding-box diagonal {diagonal:.3g} model units is outside "
                          f"[{DIAGONAL_RANGE[0]:g}, {DIAGONAL_RANGE[1]:g}], where products of coordinates stay in double "
                          "precision; rescale the mesh")
    if diagonal < MIN_EXTENT_TO_COORDINATE * magnitude:
        raise JndlabError(f"{src}: the model is {diagonal:.3g} across but its coordinates reach {magnitude:.3g}: "
                          f"double precision cannot resolve it (the extent must be at least {MIN_EXTENT_TO_COORDINATE:g} "
                          "of the largest coordinate); translate the mesh towards the origin")
    mesh.__dict__["_checked_diagonal"] = diagonal
    return diagonal
