"""Writing result files: meshes with per-vertex values (binary PLY), arrays (.npy, .csv) and text.

Every writer refuses to replace an existing file unless ``overwrite=True`` and writes atomically
(through a temporary file in the same folder, renamed into place), so a crash never leaves half a
file where a good one was.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from jnd.errors import JndlabError
from jnd.mesh import Mesh


def atomic_write_bytes(path, data: bytes, *, overwrite: bool = False) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and an atomic rename.

    Without ``overwrite`` an existing ``path`` is an error, checked again at the moment of the
    rename (``os.link`` refuses to replace), so a file that appears meanwhile is not lost either.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise JndlabError(f"{path}: already exists (pass --overwrite to replace it)")
    if not path.parent.is_dir():
        raise JndlabError(f"{path.parent}: output folder does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600 files; results are shared like any file
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise JndlabError(f"{path}: already exists (pass --overwrite to replace it)") from None
            os.unlink(tmp)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path, text: str, *, overwrite: bool = False) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"), overwrite=overwrite)


#: Per-vertex property that MeshLab ("Colorize by vertex quality"), ParaView and trimesh read as the
#: vertex scalar; :func:`ply_with_values` writes it as a copy of the ``quality_from`` array.
QUALITY = "quality"


#: PLY names of the numpy types ply_with_values writes.
_PLY_TYPE_NAMES = {"<f8": "double", "<f4": "float", "<i4": "int"}


def ply_with_values(mesh: Mesh, values: dict[str, np.ndarray], *, quality_from: str | None = None,
                    comments: tuple[str, ...] = ()) -> bytes:
    """A binary little-endian PLY of ``mesh`` with extra per-vertex properties.

    Coordinates are stored as ``double`` (no precision lost on large models); float arrays as
    ``float`` and integer arrays as ``int``.  With ``quality_from`` (e.g. ``"jnd"``) that array is
    also written as the ``quality`` property, the per-vertex scalar MeshLab reads (its importer
    ignores any other property name).  trimesh and ParaView read every property.  (trimesh's own
    exporter stores coordinates as ``float`` only.)  The bytes are those ``plyfile`` writes for the
    same element descriptions (``tests/test_jnd_ply_output.py``), built from two numpy records instead:
    plyfile writes list properties row by row, 1.3 s for horse.ply's 96,966 faces.  ``comments``: more
    header comment lines (one line of printable ASCII each), after jndlab's own.
    """
    for c in comments:
        if not (c.isascii() and c.isprintable()):
            raise ValueError(f"comments: {c!r} is not one line of printable ASCII")
    n = mesh.n_vertices
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    arrays = {}
    items = list(values.items())
    if quality_from is not None:
        if quality_from not in values:
            raise ValueError(f"quality_from={quality_from!r}: not one of the values ({', '.join(values) or 'none'})")
        if QUALITY in values:
            raise ValueError(f"values[{QUALITY!r}]: the name is reserved for the copy of {quality_from!r}")
        items.append((QUALITY, values[quality_from]))
    for name, arr in items:
        arr = np.asarray(arr)
        if arr.shape != (n,):
            raise ValueError(f"values[{name!r}]: expected shape ({n},), got {arr.shape}")
        dt = "<i4" if np.issubdtype(arr.dtype, np.integer) else "<f4"
        fields.append((name, dt))
        arrays[name] = arr.astype(dt)
    vert = np.empty(n, dtype=fields)
    vert["x"], vert["y"], vert["z"] = mesh.vertices[:, 0], mesh.vertices[:, 1], mesh.vertices[:, 2]
    for name, arr in arrays.items():
        vert[name] = arr
    face = np.empty(mesh.n_faces, dtype=[("n", "u1"), ("vertex_indices", "<i4", (3,))])  # packed: 13 bytes
    face["n"] = 3
    face["vertex_indices"] = mesh.faces
    header = ["ply", "format binary_little_endian 1.0", "comment written by jndlab", *(f"comment {c}" for c in comments),
              f"element vertex {n}"]
    header += [f"property {_PLY_TYPE_NAMES[dt]} {name}" for name, dt in fields]
    header += [f"element face {mesh.n_faces}", "property list uchar int vertex_indices", "end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + vert.tobytes() + face.tobytes()


def write_values(path, mesh: Mesh, values: dict[str, np.ndarray], *, overwrite: bool = False,
                 quality_from: str | None = None, comments: tuple[str, ...] = ()) -> Path:
    """Write per-vertex values by extension: ``.ply`` (mesh + properties), ``.npy`` (first array) or ``.csv``.

    ``quality_from`` names the array that a PLY also carries as ``quality``, ``comments`` its extra header
    comments (:func:`ply_with_values`).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".ply":
        return atomic_write_bytes(path, ply_with_values(mesh, values, quality_from=quality_from, comments=comments),
                                  overwrite=overwrite)
    if suffix == ".npy":
        import io

        buf = io.BytesIO()
        np.save(buf, np.asarray(next(iter(values.values())), dtype=np.float64))
        return atomic_write_bytes(path, buf.getvalue(), overwrite=overwrite)
    if suffix == ".csv":
        names = list(values)
        lines = ["vertex," + ",".join(names)]
        cols = [np.asarray(values[k]) for k in names]
        for i in range(mesh.n_vertices):
            lines.append(str(i) + "," + ",".join(_fmt(c[i]) for c in cols))
        return atomic_write_text(path, "\n".join(lines) + "\n", overwrite=overwrite)
    raise JndlabError(f"{path}: unsupported output extension {path.suffix!r} (expected .ply, .npy or .csv)")


def ply_comments(path) -> list[str]:
    """The header comments of a PLY file (without the ``comment`` keyword); [] for a file that is not a PLY."""
    with open(path, "rb") as fh:
        head = fh.read(65536)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        return []
    lines = head[:end].decode("ascii", errors="replace").splitlines()
    return [ln[len("comment "):] for ln in lines if ln.startswith("comment ")]


def _fmt(x) -> str:
    if isinstance(x, (np.integer, int)):
        return str(int(x))
    return "nan" if not np.isfinite(x) else repr(float(x))
