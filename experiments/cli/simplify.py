"""``jndlab simplify MESH -o OUT``: JND-driven simplification (paper §6.1), stopping by itself.

``--compare`` (paper Fig. 16): also continue 5 % past the JND stop and simplify to the same size with
MeshLab's quadric edge collapse (the stand-in for the paper's Lindstrom-Turk baseline, see
:mod:`experiments.simplification_compare`); OUT is then a folder receiving the three meshes, a
side-by-side picture and a JSON of each mesh's Eq. (19) score and MRMS against the input.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_mesh_args, add_model_args, add_viewing_args


def register(sub) -> None:
    p = sub.add_parser(
        "simplify",
        help="simplify a mesh by edge collapses until the next one would be visible (paper §6.1)",
        description="Collapse edges cheapest first while the JND edge cost (Eq. 15) is <= 0, placing the new "
        "vertex by Eq. 17; collapses keep the mesh manifold (link condition), boundaries unchanged and faces "
        "unflipped against their own and the input's vertex normals (far past the JND stop a face can still end up "
        "facing away from the input surface beneath it: the summary counts such faces). The JNDs are light-independent by default and use the original mesh's camera throughout. "
        "--target-vertices N goes on past the JND stop (for comparisons). Output: OUT.ply. --compare (Fig. 16): "
        "OUT is a folder; writes the JND result, the result 5 % past the JND stop and MeshLab's quadric "
        "collapse at the JND result's size, a side-by-side PNG and a JSON with Eq. 19's score and the MRMS of each.",
    )
    p.add_argument("mesh", help="input mesh (OBJ, PLY, OFF or STL): manifold and consistently oriented")
    add_mesh_args(p)
    p.add_argument("-o", "--output", required=True,
                   help="output .ply (the extension is added when missing); with --compare, an output folder")
    p.add_argument("--target-vertices", default=None, metavar="N",
                   help="collapse until N vertices remain, past the JND stop if needed (N >= 4)")
    p.add_argument("--compare", action="store_true",
                   help="Fig. 16: JND stop, 5 %% beyond it, and the quadric baseline, scored and drawn side by side")
    p.add_argument("--mrms-samples", default=None, metavar="N",
                   help="surface samples per mesh for the MRMS of --compare (default 200000)")
    add_viewing_args(p)
    add_model_args(p, light_default="independent")
    p.add_argument("--json", action="store_true", help="print one JSON object with the summary")
    p.add_argument("--overwrite", action="store_true", help="replace outputs that exist")
    p.set_defaults(func=run)


class _Progress:
    """Draws jnd.simplification's progress reports with tqdm on stderr."""

    def __init__(self, *, enabled: bool = True) -> None:
        self.bar = None
        self.stage = None
        self.enabled = enabled

    def __call__(self, p) -> None:
        from tqdm import tqdm

        if not self.enabled:
            return
        if p.stage != self.stage:
            self.close()
            self.stage = p.stage
            if p.stage == "costs":
                self.bar = tqdm(total=p.total, desc="simplify: edge costs", unit="JND", delay=1.0, leave=False)
            else:
                self.bar = tqdm(total=None, desc="simplify: collapses", unit="collapse", delay=1.0, leave=False)
        self.bar.update(p.done - self.bar.n)
        if p.stage != "costs":
            self.bar.set_postfix(vertices=p.vertices, jnds=p.jnd_queries, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _compare_outputs(args) -> dict[str, Path]:
    import checks

    folder = Path(args.output)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"-o {args.output}: with --compare, -o names a folder, and this is a file")
    if not folder.parent.is_dir():
        raise ValueError(f"{folder.parent}: output folder does not exist (for -o)")
    stem = Path(args.mesh).stem
    names = {"jnd": f"{stem}_jnd.ply", "jnd_plus_5pct": f"{stem}_jnd_plus_5pct.ply", "quadric": f"{stem}_quadric.ply",
             "figure": f"{stem}_compare.png", "json": f"{stem}_compare.json"}
    paths = {k: folder / v for k, v in names.items()}
    if folder.is_dir():
        for p in paths.values():
            checks.output_path("-o", p, overwrite=args.overwrite)
    return paths


def run(args: argparse.Namespace) -> int:
    import checks
    from jnd.display import Camera
    from jnd.simplification import SimplifyOptions, flipped_faces, manifold_report, simplify
    from jnd.topology import build_topology

    from ..outputs import write_values
    from .common import display_from_args, load_mesh_arg, model_from_args, orientation_json, print_json

    if not str(args.output).strip():
        raise checks.CheckError(f"-o {args.output!r}: must name an output {'folder' if args.compare else 'file'} "
                                "(the path is empty)")
    target = checks.integer("--target-vertices", args.target_vertices, lo=4, allow_none=True)
    if args.compare:
        if target is not None:
            raise ValueError("--target-vertices: not with --compare (its sizes are the JND stop's)")
        samples = checks.integer("--mrms-samples", "200000" if args.mrms_samples is None else args.mrms_samples, lo=100)
        paths = _compare_outputs(args)
    else:
        if args.mrms_samples is not None:
            raise checks.CheckError(f"--mrms-samples {args.mrms_samples}: only applies with --compare")
        out = Path(args.output)
        if out.suffix == "":
            out = out.with_suffix(".ply")
        checks.output_path("-o", out, overwrite=args.overwrite, suffixes=(".ply",))
    mesh = load_mesh_arg(args)
    display = display_from_args(args)
    camera = Camera.framing(build_topology(mesh).bounds(), fov_deg=args.fov_deg, distance=args.camera_distance,
                            viewport_px=display.resolution_px)
    options = SimplifyOptions(light=args.light, n_lights=args.lights, target_vertices=target, light_band=args.light_band)
    progress = _Progress(enabled=not args.json)  # --json: no bars (as profile)
    try:
        if args.compare:
            return _run_compare(args, mesh, options, display, camera, model_from_args(args), samples, paths, progress)
        result = simplify(mesh, options=options, display=display, camera=camera, model=model_from_args(args),
                          progress=progress)
    finally:
        progress.close()
    before = manifold_report(mesh)
    after = manifold_report(result.mesh)
    flipped = int(flipped_faces(result.mesh, mesh).sum())
    write_values(out, result.mesh, {}, overwrite=args.overwrite)
    summary = {"mesh": str(args.mesh), "orientation": orientation_json(mesh), "output": str(out), **result.summary(),
               "input_check": before, "output_check": after, "flipped_faces": flipped}
    if args.json:
        print_json(summary)
        return 0
    print(f"{args.mesh}: {result.vertices_before} -> {result.vertices_after} vertices "
          f"({100 * result.reduction:.1f} % fewer), {result.faces_before} -> {result.faces_after} faces")
    print(f"{result.collapses} collapses, {result.jnd_queries} edge JNDs searched and {result.jnd_proofs} edges "
          f"proved visible by one evaluation, in {result.jnd_batches} batches; "
          f"stopped: {result.stopped}; largest cost collapsed {result.max_cost:.4g}")
    print(f"output: {'valid manifold' if after['valid_manifold'] else 'NOT a valid manifold'}, "
          f"{after['boundary_loops']} boundary loops (input {before['boundary_loops']}), {flipped} faces facing away "
          "from the input surface beneath them")
    print(f"wrote {out} in {result.seconds:.1f} s")
    return 0


def _run_compare(args, mesh, options, display, camera, model, samples, paths, progress) -> int:
    import json

    from ..outputs import atomic_write_bytes, atomic_write_text, write_values
    from ..simplification_compare import compare_simplifications, render_figure
    from .common import orientation_json, print_json, strict_json

    comparison = compare_simplifications(mesh, options=options, display=display, camera=camera, model=model,
                                         mrms_samples=samples, progress=progress)
    progress.close()
    png = render_figure(comparison)
    Path(args.output).mkdir(exist_ok=True)
    for m in comparison.meshes:
        write_values(paths[m.label], m.mesh, {}, overwrite=args.overwrite)
    atomic_write_bytes(paths["figure"], png, overwrite=args.overwrite)
    summary = {"mesh": str(args.mesh), "orientation": orientation_json(mesh), **comparison.summary(),
               "outputs": {k: str(v) for k, v in paths.items()}}
    atomic_write_text(paths["json"], json.dumps(strict_json(summary), indent=2, allow_nan=False) + "\n", overwrite=args.overwrite)
    if args.json:
        print_json(summary)
        return 0
    n0 = comparison.jnd_result.vertices_before
    print(f"{args.mesh}: {n0} vertices; Eq. 19 score S and MRMS against it (S < 1: below the JND on average)")
    for m in comparison.meshes:
        print(f"  {m.label:14s} {m.mesh.n_vertices:8d} vertices ({100 * (1 - m.mesh.n_vertices / n0):5.1f} % fewer)  "
              f"S = {m.score:.4f}  above JND {100 * m.above_jnd:4.1f} %  MRMS = {m.mrms:.3e} +- {m.mrms_stderr:.1e}  "
              f"-> {paths[m.label]}")
    print(f"wrote {paths['figure']} and {paths['json']}")
    return 0
