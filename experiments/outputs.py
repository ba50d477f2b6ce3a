"""Writing result files: meshes with per-vertex values (PLY), arrays (.npy, .csv), text and JSON.

Every writer refuses to replace an existing file unless ``overwrite=True`` and writes atomically
(through a temporary file in the same folder, renamed into place), so a crash never leaves half a
file where a good one was.
"""

from __future__ import annotations

import json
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


def write_json(path, obj, *, overwrite: bool = False) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2) + "\n", overwrite=overwrite)


def ply_with_values(mesh: Mesh, values: dict[str, np.ndarray]) -> bytes:
    """A binary little-endian PLY of ``mesh`` with extra per-vertex properties.

    Coordinates are stored as ``double`` (no precision lost on large models); float arrays as
    ``float`` and integer arrays as ``int``.  trimesh, MeshLab and ParaView read such files.
    """
    n = mesh.n_vertices
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    ply_types = {"<f8": "double", "<f4": "float", "<i4": "int"}
    arrays = {}
    for name, arr in values.items():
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
    face = np.empty(mesh.n_faces, dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    face["n"] = 3
    face["idx"] = mesh.faces
    header = ["ply", "format binary_little_endian 1.0", "comment written by jndlab", f"element vertex {n}"]
    header += [f"property {ply_types[dt]} {name}" for name, dt in fields]
    header += [f"element face {mesh.n_faces}", "property list uchar int vertex_indices", "end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + vert.tobytes() + face.tobytes()


def write_values(path, mesh: Mesh, values: dict[str, np.ndarray], *, overwrite: bool = False) -> Path:
    """Write per-vertex values by extension: ``.ply`` (mesh + properties), ``.npy`` (first array) or ``.csv``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".ply":
        return atomic_write_bytes(path, ply_with_values(mesh, values), overwrite=overwrite)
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


def _fmt(x) -> str:
    if isinstance(x, (np.integer, int)):
        return str(int(x))
    return "nan" if not np.isfinite(x) else repr(float(x))
