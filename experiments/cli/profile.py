"""``jndlab profile MESH -o OUT``: the per-vertex JND of a mesh (or, with ``--trace V``, why vertex V has its JND)."""

from __future__ import annotations

import argparse
from pathlib import Path

import checks

from .common import add_mesh_args, add_model_args, add_search_args, add_viewing_args, parse_argument, positive_int

_OUTPUTS = (".ply", ".npy", ".csv")


def _vertex_index(text: str) -> int:
    """``--trace V``: a vertex index."""
    return parse_argument(text, lambda t: checks.integer("--trace", t, lo=0), "a vertex index (a whole number >= 0)",
                          option="--trace")


def register(sub) -> None:
    p = sub.add_parser(
        "profile",
        help="per-vertex JND of a mesh (PLY with a 'jnd' vertex property, or .npy/.csv); --trace V plots one vertex",
        description="Compute, for every vertex, the displacement at which it becomes visible "
        "(Nader et al. 2016, Algorithm 1; by default a search that proves no smaller displacement is visible). "
        "Output: OUT.ply (mesh + float vertex properties 'jnd' and 'quality' (a copy of jnd, MeshLab's vertex "
        "scalar) and int 'jnd_flags'), or OUT.npy / OUT.csv by extension. JND values are in model units; NaN for vertices no face references. With --trace V, OUT.png "
        "is the paper's Fig. 10 for vertex V: the visibility of each face pair it affects against the displacement, "
        "under the light that decides its JND.",
    )
    p.add_argument("mesh", help="input mesh (OBJ, PLY, OFF or STL)")
    add_mesh_args(p)
    p.add_argument("-o", "--output", required=True,
                   help="output file; .ply is added when there is no extension (.png with --trace)")
    p.add_argument("--direction", default="normal", metavar="normal|tangent|random|FILE.npy",
                   help="displacement direction (default normal); FILE.npy holds one direction per vertex")
    p.add_argument("--tangent-directions", type=positive_int, default=8, metavar="K",
                   help="tangent directions tried with --direction tangent (default 8; the search's memory is "
                   "estimated first and refused above 2 GiB)")
    p.add_argument("--seed", type=int, default=None, help="seed for --direction random")
    p.add_argument("--trace", type=_vertex_index, default=None, metavar="V",
                   help="plot why vertex V has its JND (paper Fig. 10) into OUT.png instead of profiling every vertex")
    add_viewing_args(p)
    add_model_args(p)
    add_search_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object with the summary (strict JSON: "
                   "non-finite numbers are null)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.set_defaults(func=run)


def _direction(args):
    d = args.direction
    if d in ("normal", "tangent", "random"):
        if d == "random" and args.seed is None:
            raise ValueError("--direction random: needs --seed S so that the directions are reproducible")
        if args.seed is not None and args.seed < 0:
            raise ValueError(f"--seed {args.seed}: must be a whole number >= 0")
        return d
    path = Path(d)
    if path.suffix.lower() != ".npy":
        raise ValueError(f"--direction {d!r}: expected normal, tangent, random or a .npy file of (n, 3) directions")
    import numpy as np

    import checks

    checks.input_file("--direction", path)
    try:
        field = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ValueError(f"--direction {d}: cannot read as a .npy array ({exc})") from None
    if not isinstance(field, np.ndarray) or field.dtype.kind not in "iuf":
        kind = getattr(getattr(field, "dtype", None), "name", type(field).__name__)
        raise ValueError(f"--direction {d}: holds {kind} values; expected real numbers, an (n, 3) array of directions")
    return field


def _output(args) -> Path:
    import checks

    out = Path(args.output) if args.output else Path("")
    if args.trace is not None:
        return checks.output_path("-o", args.output, overwrite=args.overwrite, suffixes=(".png",))
    if args.output and out.suffix == "":
        out = out.with_suffix(".ply")
    return checks.output_path("-o", str(out) if args.output else "", overwrite=args.overwrite, suffixes=_OUTPUTS)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    import checks
    from jnd.directions import field_directions
    from jnd.profiler import MEMORY_LIMIT_BYTES, check_geometry

    from ..outputs import write_values
    from .common import load_mesh_arg, orientation_json, print_json, profiler_from_args, progress_bar, search_options_from_args

    # Every option and the output path are checked before anything is computed.
    out = _output(args)
    options = search_options_from_args(args)
    direction = _direction(args)
    mesh = load_mesh_arg(args)
    options.upper_bound_for(check_geometry(mesh), name="--upper-bound")
    profiler = profiler_from_args(args, mesh)
    if isinstance(direction, np.ndarray):  # checked here to name the file: shape, zero or non-finite rows
        field_directions(profiler.topology, direction, source=f"--direction {args.direction}")
    if args.trace is not None:
        n_file = profiler.topology.file_to_merged.shape[0]
        if args.trace >= n_file:
            raise ValueError(f"--trace {args.trace}: {args.mesh} has {n_file} vertices (0 to {n_file - 1})")
        if profiler.topology.file_to_merged[args.trace] < 0:
            raise ValueError(f"--trace {args.trace}: no face of {args.mesh} references this vertex (it has no JND)")
    independent = isinstance(args.light, str) and args.light == "independent"
    n_dirs = args.tangent_directions if isinstance(direction, str) and direction == "tangent" else 1
    n_queries = 1 if args.trace is not None else None
    what = (f"--tangent-directions {args.tangent_directions}" if n_dirs > 1 else f"--lights {args.lights}")
    checks.memory_budget(what, profiler.memory_bytes(n_queries=n_queries, n_directions=n_dirs,
                                                     n_lights=args.lights if independent else 1),
                         limit_bytes=MEMORY_LIMIT_BYTES, hint="use fewer tangent directions or lights")
    common = dict(direction=direction, light=args.light, n_lights=args.lights, n_tangent=args.tangent_directions,
                  seed=args.seed, options=options)
    if args.trace is not None:
        return _trace(args, profiler, common, out)

    with progress_bar("JND", enabled=not args.json) as progress:
        result = profiler.thresholds(**common, progress=progress)
    write_values(out, profiler.mesh, {"jnd": result.jnd, "jnd_flags": result.flags.astype(np.int32)},
                 overwrite=args.overwrite, quality_from="jnd")
    summary = {"mesh": str(args.mesh), "output": str(out), "orientation": orientation_json(profiler.mesh),
               **result.summary()}
    if args.json:
        print_json(summary)
        return 0
    s = summary
    topo = profiler.topology
    # the file's vertex count, and the merged one where copies of a vertex were merged (the summary's first count)
    print(f"{args.mesh}: " + (topo.summary() if topo.n_vertices == s["vertices"]
                              else f"{s['vertices']} vertices in the file; {topo.summary()}"))
    if s["jnd_min"] is not None:
        print(f"JND (model units): min {s['jnd_min']:.4g}, median {s['jnd_median']:.4g}, max {s['jnd_max']:.4g}")
    if independent:
        lo, hi = result.settings["light_band"]
        print(f"light-independent: {result.settings['n_lights']} lights per vertex, polar band {lo:g}-{hi:g} of alpha_bar")
    if s["flagged_at_bound"]:
        print(f"{s['flagged_at_bound']} vertices invisible up to the bound {result.settings['upper_bound']:.4g} (flagged)")
    if s["flagged_behind_camera"]:
        print(f"{s['flagged_behind_camera']} vertices behind the camera: not evaluated, given the bound (flagged)")
    if s["flagged_max_evaluations"]:
        print(f"{s['flagged_max_evaluations']} vertices where the search ran out of evaluations (flagged)")
    if s["flagged_jump"]:
        print(f"{s['flagged_jump']} vertices where the visibility jumps across the threshold: the largest "
              "displacement proved invisible is given (flagged)")
    if s["flagged_non_monotone"]:
        print(f"{s['flagged_non_monotone']} vertices whose visibility falls somewhere as the displacement grows "
              "(flagged; the JND is still the first crossing)")
    print(f"wrote {out} in {s['seconds']:.2f} s")
    return 0


def _trace(args, profiler, common, out) -> int:
    import io

    from analysis.trace_plot import fig_trace

    from ..outputs import atomic_write_bytes
    from .common import orientation_json, print_json

    trace = profiler.trace(args.trace, **common)
    buf = io.BytesIO()
    fig_trace(trace, title=f"{Path(args.mesh).name}, vertex {args.trace}").savefig(buf, format="png", dpi=120)
    atomic_write_bytes(out, buf.getvalue(), overwrite=args.overwrite)
    summary = {"mesh": str(args.mesh), "output": str(out), "orientation": orientation_json(profiler.mesh),
               "trace": trace.to_dict(), "settings": trace.settings}
    if args.json:
        print_json(summary)
        return 0
    print(f"{args.mesh}, vertex {args.trace}: JND {trace.jnd:.4g} model units (visibility {trace.jnd_visibility:.4f}, "
          f"flags {trace.flags}); {trace.pairs.shape[0]} face pairs affected, {int(trace.counts.sum())} lit under the "
          f"deciding light {[round(float(x), 4) for x in trace.light]}")
    print(f"wrote {out}")
    return 0
