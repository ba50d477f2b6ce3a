"""The JND search, the orientation's union-find and the MRMS's loops compiled ahead of time: no numba in a profile.

Every process that loads a mesh and profiles it used to import numba and load its cached machine code:
0.3-0.45 s of the 0.9-1.0 s that ``jndlab profile horse.ply -o h.npy`` takes on this project's 2-core
machine (numba's import 0.20-0.30 s, starting its runtime 0.03 s, ``numpy.ma`` imported by its
argument typing 0.02 s, each cached function's loading 0.02-0.05 s; measured phase by phase).  Here
``numba.pycc`` compiles the same functions (their Python source, with the same numba, at the same
optimisation level, for this CPU) into one ordinary C extension module at install time (``make
install`` runs ``python -m jnd.warmup``: :func:`compile_into`, a check, :func:`install`); loading it takes a few
milliseconds and imports nothing but numpy.  The arithmetic is the JIT's, so the results are the same
bit for bit (``tests/test_jnd_aot.py`` compares them on real meshes, every light mode and search).

**Which build.**  The module's name carries a key (:func:`key`): a hash of the compiled modules' source
files, of numba's, llvmlite's and numpy's versions and of numba's code-generation settings, then a hash of
this CPU's model and feature flags and of Python's version (:func:`machine_key`).  Edit a kernel, upgrade
numba or move the installation to another CPU and the key changes: no module of that name exists, and
:func:`function` returns the JIT function instead (numba as before) until the next ``python -m
jnd.warmup``, which builds one, checks it against numba's functions in another process and only then
installs it.  ``JNDLAB_AOT=0`` in the environment turns it off on purpose.

**Calling it safely.**  pycc's wrappers check only an array argument's item size; an array of another
dtype of the same size, another number of dimensions or a non-contiguous view would be misread.
:func:`function` therefore checks every argument against the exported signature (dtype, dimensions,
C order; the kind of each scalar) and calls the JIT function where one differs.

**Two cores.**  Code compiled by pycc cannot release the GIL nor start threads: the lanes of the search
and of the closest-point queries run in forked processes instead (:func:`run_lanes`, :mod:`jnd._forked`).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path

import numpy as np

_HERE = Path(__file__).resolve().parent

#: The compiled modules' sources (and this file): their bytes are part of the key.
SOURCES = ("_aot.py", "_numba.py", "flags.py", "kernel.py", "perception.py", "surface_kernels.py", "union_find.py")

#: Exported functions: ``name -> (module, argument kinds, result)``.  A kind is ``"f8"``, ``"i8"`` or
#: ``"b1"`` for a scalar (float, int, bool) and ``"f8:2"`` for a C-contiguous 2-d float64 array.
EXPORTS = {
    "search_lanes": ("jnd.kernel", (
        "i8", "i8", "b1:1", "f8:1", "f8:1", "i8:1", "i8:1",           # lanes, taken and the outputs
        "i8:1", "f8:3", "f8:2", "i4:2", "f8:2", "f8:2", "f8:1",      # vertices, dirs, positions, pairs, na0, nb0, sens0
        "i8:1", "i4:1", "i1:1", "f8:2", "b1",                        # vertex_ptr, pair, role, fixed lights, independent
        "f8:2", "f8:2", "f8:2", "f8:1", "f8:1", "f8:1",              # normals, t1, t2, alpha_bar, polar, azimuth
        "f8:2", "f8:1", "f8:1", "f8", "f8", "f8", "f8",              # view, cam, model, csf_max, th, precision, upper
        "i8", "i8", "i8", "i8"), "i8"),                              # method, max_evals, block, n_lanes
    "union_with_parity": ("jnd.union_find", ("i8", "i8:1", "i8:1", "i8:1"), ("i8:1", "i8:1", "b1:1")),
    "face_samples": ("jnd.surface_kernels", ("f8:2", "i8:2", "i8:1", "f8:2", "f8", "f8"), ("f8:2", "i8:1")),
    "split_pass": ("jnd.surface_kernels", ("f8:3", "f8", "f8:3", "i8:1", "b1"), "i8"),
    "build": ("jnd.surface_kernels", ("f8:2", "f8:2", "i8"), ("i8:1", "f8:2", "f8:2", "i8:1", "i8:1", "i8:1")),
    "query_lanes": ("jnd.surface_kernels", (
        "i8", "i8", "b1:1", "f8:1", "i8:1", "f8:2",                  # lanes, taken and the outputs
        "f8:2", "i8:1", "f8:2", "f8:2", "f8:2", "i8:1", "i8:1", "i8:1",  # points, order, pieces, boxes, tree
        "i8", "i8"), "i8"),                                          # chunk, n_lanes
}

_DTYPES = {"f8": np.dtype(np.float64), "i8": np.dtype(np.int64), "i4": np.dtype(np.int32), "i1": np.dtype(np.int8),
           "b1": np.dtype(np.bool_)}


def _cpu_identity() -> bytes:
    """The model name and feature flags of this machine's first CPU (``/proc/cpuinfo``); empty elsewhere."""
    try:
        with open("/proc/cpuinfo", "rb") as f:
            text = f.read(1 << 20)
    except OSError:
        return b""
    wanted = (b"model name", b"flags", b"Features", b"CPU part")
    return b"\n".join(line for line in text.split(b"\n\n", 1)[0].splitlines() if line.startswith(wanted))


def _package_version_file(name: str) -> bytes:
    """The text of an installed package's ``_version.py`` (found without importing the package)."""
    spec = importlib.util.find_spec(name)
    if spec is None or spec.origin is None:
        return b""
    try:
        return (Path(spec.origin).parent / "_version.py").read_bytes()
    except OSError:
        return b""


#: numba's settings that change the code it generates (their values at build time are part of the key).
CODEGEN_SETTINGS = ("NUMBA_OPT", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NUMBA_LOOP_VECTORIZE", "NUMBA_SLP_VECTORIZE",
                    "NUMBA_BOUNDSCHECK", "NUMBA_FASTMATH")


def _digest(parts) -> str:
    import hashlib

    h = hashlib.sha256()
    for part in parts:
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return h.hexdigest()[:12]


def machine_key() -> str:
    """12 hex digits for this CPU (model and feature flags), machine type and Python version."""
    return _digest((_cpu_identity(), os.uname().machine.encode(), sys.version.encode()))


def key() -> str:
    """The build's name: a hash of the compiled modules' sources, numba's, llvmlite's and numpy's versions and
    numba's code-generation settings, then :func:`machine_key` (see the module docstring)."""
    parts = [(_HERE / name).read_bytes() for name in SOURCES]
    parts += [_package_version_file("numba"), _package_version_file("llvmlite"), np.__version__.encode()]
    parts += [f"{name}={os.environ.get(name, '')}".encode() for name in CODEGEN_SETTINGS]
    return f"{_digest(parts)}_{machine_key()}"


def module_name() -> str:
    return f"_jnd_aot_{key()}"


def _suffix() -> str:
    import sysconfig

    return sysconfig.get_config_var("EXT_SUFFIX")


def path() -> Path:
    """Where the build for this :func:`key` is (or would be): ``jnd/__pycache__/``, beside numba's cache."""
    return _HERE / "__pycache__" / (module_name() + _suffix())


_LOADED: dict[str, object] = {}


def load():
    """The compiled module for this :func:`key`, or None (not built, disabled by ``JNDLAB_AOT=0``, or not
    loadable: then the JIT functions serve).  ``JNDLAB_AOT_FILE`` names another file to load (the warm-up's
    check of a build before it is installed)."""
    if "module" in _LOADED:
        return _LOADED["module"]
    module = None
    if os.environ.get("JNDLAB_AOT", "1") != "0" and sys.platform.startswith("linux"):
        try:
            file = Path(os.environ.get("JNDLAB_AOT_FILE") or path())
            if file.is_file():
                from importlib.machinery import ExtensionFileLoader
                from importlib.util import module_from_spec, spec_from_file_location

                name = file.name.split(".", 1)[0]
                spec = spec_from_file_location(name, file, loader=ExtensionFileLoader(name, str(file)))
                module = module_from_spec(spec)
                spec.loader.exec_module(module)
        except (ImportError, OSError):
            module = None
    _LOADED["module"] = module
    return module


def _matches(kinds, args) -> bool:
    if len(kinds) != len(args):
        return False
    for kind, a in zip(kinds, args):
        if ":" in kind:
            dtype, ndim = kind.split(":")
            if not (type(a) is np.ndarray and a.dtype == _DTYPES[dtype] and a.ndim == int(ndim)
                    and a.flags.c_contiguous and a.flags.aligned):
                return False
        elif kind == "b1":
            if not isinstance(a, (bool, np.bool_)):
                return False
        elif kind == "i8":
            if isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.integer)):
                return False
        elif not isinstance(a, (float, np.floating)):
            return False
    return True


def entry(name: str):
    """The ahead-of-time entry point of ``name`` (see :data:`EXPORTS`), or None where there is no build."""
    module = load()
    return None if module is None else getattr(module, name, None)


def matches(name: str, args) -> bool:
    """Whether ``args`` have exactly the kinds the exported ``name`` was compiled for."""
    return _matches(EXPORTS[name][1], args)


def jit(name: str):
    """numba's (just-in-time) function ``name``, importing its module (and numba)."""
    return getattr(importlib.import_module(EXPORTS[name][0]), name)


def function(name: str):
    """``name`` as a callable: the ahead-of-time entry where there is a build and the arguments match its
    signature exactly, else numba's function (the same results)."""
    compiled = entry(name)
    if compiled is None:
        return jit(name)

    def call(*args):
        if _matches(EXPORTS[name][1], args):
            return compiled(*args)
        return jit(name)(*args)

    call.__name__ = name
    return call


def run_lanes(name: str, n_blocks: int, outputs: tuple, args: tuple, *, min_blocks_per_worker: int) -> bool:
    """Run the exported lanes function ``name`` (``name(lane0, lane_step, taken, *outputs, *args, n_lanes)``, as
    :func:`jnd.kernel.search_lanes`) over ``n_blocks`` blocks in forked workers (:mod:`jnd._forked`): one worker
    per ``min_blocks_per_worker`` blocks at most (forking costs 1-4 ms), two lanes per pair of workers.
    ``outputs`` must be shared memory (:func:`jnd._forked.shared_empty`).  Returns False, having run nothing,
    where there is no build or an argument differs from the compiled kinds (the caller then runs numba's)."""
    from . import _forked

    compiled = entry(name)
    if compiled is None:
        return False
    n_workers = max(1, min(_forked.worker_count(), n_blocks // min_blocks_per_worker))
    taken = _forked.shared_empty(n_blocks, np.bool_)
    lane_args = (taken, *outputs, *args, _forked.lane_count(n_workers))
    if not _matches(EXPORTS[name][1], (0, 1, *lane_args)):
        return False
    _forked.run_lanes(compiled, n_workers, lane_args, reset=lambda: taken.fill(False))
    return True


def _numba_type(kind: str):
    from numba import types

    scalar = {"f8": types.float64, "i8": types.int64, "i4": types.int32, "i1": types.int8, "b1": types.boolean}
    if ":" in kind:
        dtype, ndim = kind.split(":")
        return types.Array(scalar[dtype], int(ndim), "C")
    return scalar[kind]


def signature(name: str):
    """numba's signature of the exported ``name``."""
    from numba import types

    _, kinds, result = EXPORTS[name]
    ret = (types.Tuple(tuple(_numba_type(k) for k in result)) if isinstance(result, tuple)
           else _numba_type(result))
    return ret(*(_numba_type(k) for k in kinds))


def compile_into(folder: Path) -> Path:
    """Compile :data:`EXPORTS` with ``numba.pycc`` into ``folder`` as the module for this :func:`key`; returns
    the file (not installed: :func:`install`).  Takes 20-40 s (numba's own compile)."""
    import warnings

    from ._numba import numba  # noqa: F401  (jnd's numba set-up first)
    from numba.core.registry import cpu_target

    # A whole target refresh now, so that pycc's copies of the target context start from a refreshed one
    # (jnd._numba hooks the first refresh of numba's own context).
    cpu_target.target_context.refresh()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numba.pycc: "pending deprecation"
        from numba.pycc import CC

        cc = CC(module_name())
        cc.output_dir = str(folder)
        cc.target_cpu = "host"
        cc.verbose = False
        for name, (module, _, _) in EXPORTS.items():
            cc.export(name, signature(name))(getattr(importlib.import_module(module), name).py_func)
        cc.compile()
    return Path(folder) / (module_name() + _suffix())


def install(built: Path) -> Path:
    """Move a :func:`compile_into` result to :func:`path` (atomically) and delete this machine's older builds
    (other sources or versions, this CPU and Python); builds for other CPUs or Pythons sharing the folder stay."""
    target = path()
    target.parent.mkdir(exist_ok=True)
    os.replace(built, target)
    for old in target.parent.glob(f"_jnd_aot_*_{machine_key()}{_suffix()}"):
        if old != target and old.is_file():
            old.unlink(missing_ok=True)
    _LOADED.clear()
    return target


def build() -> Path:
    """:func:`compile_into` a scratch folder beside :func:`path`, then :func:`install` (unchecked: ``python -m
    jnd.warmup`` checks a build against numba's functions before it installs it)."""
    import tempfile

    path().parent.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory(dir=path().parent, prefix=".aot-") as tmp:
        return install(compile_into(Path(tmp)))
