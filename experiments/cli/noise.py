"""``jndlab noise MESH --method jnd|roughness|uniform --level B -o OUT``: modulated random noise (paper §5.1, Eq. 13)."""

from __future__ import annotations

import argparse
import sys

from .common import add_mesh_args, add_model_args, add_viewing_args


def register(sub) -> None:
    p = sub.add_parser(
        "noise",
        help="add uniform, roughness- or JND-modulated random noise to a mesh (paper Eq. 13)",
        description="v' = v + rnd * M(v) * dir with rnd = +-1 and dir the vertex normal or a random direction "
        "(both from --seed), and M = beta (uniform, model units), beta * roughness (FMPD local roughness, "
        "model units per radian) or beta * JND (dimensionless beta; the JND in the direction each vertex is "
        "moved, light-independent by default). Without --match-mrms, --level is that beta. With --match-mrms, "
        "--level is the JND level and the uniform and roughness betas are fitted so that their MRMS is "
        "--mrms-ratio times the JND noise's (paper §5.1); the MRMS of all three is printed and the mesh of "
        "--method is written. Output: OUT.ply with vertex properties 'magnitude', 'sign' and 'modulation'.",
    )
    p.add_argument("mesh", help="input mesh (OBJ, PLY, OFF or STL)")
    add_mesh_args(p)
    p.add_argument("-o", "--output", required=True, help="output .ply (the extension is added when missing)")
    p.add_argument("--method", default="jnd", metavar="jnd|roughness|uniform", help="modulation (default jnd)")
    p.add_argument("--level", required=True, metavar="BETA", help="noise level beta (see above)")
    p.add_argument("--direction", default="normal", metavar="normal|random", help="noise direction (default normal)")
    p.add_argument("--seed", default="0", help="seed of the signs and random directions (default 0)")
    p.add_argument("--match-mrms", action="store_true",
                   help="fit the uniform and roughness betas to the JND noise of --level by MRMS (paper §5.1)")
    p.add_argument("--mrms-ratio", default=None,
                   help="with --match-mrms: target MRMS of the uniform and roughness noises as a fraction of the "
                   "JND noise's (default 0.95, in (0, 1])")
    p.add_argument("--samples", default="200000",
                   help="surface samples per mesh for the MRMS (default 200000; at most about 5 million, the "
                   "2 GiB memory limit)")
    add_viewing_args(p)
    add_model_args(p, light_default="independent")
    p.add_argument("--json", action="store_true", help="print one JSON object with the summary")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.set_defaults(func=run)


def _with_suffix(text: str) -> str:
    """``-o OUT`` with ``.ply`` added when it has no extension."""
    from pathlib import Path

    return text + ".ply" if text and Path(text).suffix == "" else text


def _check_args(args):
    """Check every option (in place, to its canonical value) and the output path, before any computation."""
    import checks
    from jnd.mrms import check_samples

    args.method = checks.one_of("--method", args.method, ("jnd", "roughness", "uniform"))
    args.direction = checks.one_of("--direction", args.direction, ("normal", "random"))
    args.level = checks.number("--level", args.level, lo=0)
    args.seed = checks.integer("--seed", args.seed, lo=0)
    if args.mrms_ratio is not None and not args.match_mrms:
        raise checks.CheckError(f"--mrms-ratio {args.mrms_ratio!r}: only applies with --match-mrms")
    args.mrms_ratio = checks.number("--mrms-ratio", "0.95" if args.mrms_ratio is None else args.mrms_ratio,
                                    lo=0, lo_open=True, hi=1)
    args.samples = check_samples("--samples", args.samples)
    return checks.output_path("-o", _with_suffix(args.output), overwrite=args.overwrite, suffixes=(".ply",))


def _matched(args, mesh, profiler, reference, common: dict):
    """``--match-mrms``: the JND noise and the uniform and roughness noises matched to its MRMS.

    Returns ``(results, table, largest, resolved)``: per method its noise and MRMS, the table of
    levels and MRMS, the method of largest MRMS, and whether the JND noise's lead over each is larger
    than twice their combined sampling error.
    """
    import numpy as np

    from jnd.noise import NoiseOptions, add_noise, match_mrms

    jnd_opts = NoiseOptions(method="jnd", level=args.level, **common)
    jnd_noise = add_noise(mesh, options=jnd_opts, profiler=profiler)
    jnd_m = reference.mrms(jnd_noise.mesh)
    results = {"jnd": (jnd_noise, jnd_m)}
    for method in ("uniform", "roughness"):
        mr = match_mrms(mesh, method, jnd_options=jnd_opts, ratio=args.mrms_ratio, profiler=profiler, jnd_mrms=jnd_m,
                        jnd_noise=jnd_noise, reference=reference)
        results[method] = (mr.noise, mr.mrms)
        if not mr.converged:
            print(f"jndlab noise: warning: {method} noise reached MRMS {mr.mrms.mrms:.4g}, not the target "
                  f"{mr.target:.4g}, in {mr.iterations} iterations", file=sys.stderr)
    table = {method: {"beta": nz.options.level, "mrms": mm.mrms, "mrms_stderr": mm.stderr}
             for method, (nz, mm) in results.items()}
    largest = max(table, key=lambda k: table[k]["mrms"])
    j = table["jnd"]
    resolved = all(j["mrms"] - table[m]["mrms"] > 2.0 * float(np.hypot(j["mrms_stderr"], table[m]["mrms_stderr"]))
                   for m in ("uniform", "roughness"))
    return results, table, largest, resolved


def _print_summary(args, out, noise, mrms_result, mag, match: dict | None) -> None:
    """The human-readable summary (without ``--json``)."""
    import numpy as np

    units = {"jnd": "(dimensionless)", "uniform": "model units", "roughness": "model units per radian"}
    print(f"{args.mesh}: {args.method} noise along the {args.direction} direction, seed {args.seed}, "
          f"beta = {noise.options.level:.6g} {units[args.method]}")
    print(f"displacement magnitude (model units): min {mag.min():.4g}, median {np.median(mag):.4g}, max {mag.max():.4g}")
    if noise.counts.get("at_bound"):
        print(f"{noise.counts['at_bound']} vertices invisible up to the search bound: displaced by beta times the bound")
    if match is not None:
        print(f"MRMS matching at JND level {args.level:g} (target: {args.mrms_ratio:g} x the JND noise's MRMS; "
              f"{mrms_result.n_samples} samples per mesh):")
        for method in ("jnd", "roughness", "uniform"):
            row = match["methods"][method]
            print(f"  {method:9s} beta = {row['beta']:.6g}  MRMS = {row['mrms']:.6g} +- {row['mrms_stderr']:.2g}")
        print(f"largest MRMS: {match['largest_mrms']}")
        if not match["ordering_beyond_sampling_error"]:
            print("note: the MRMS differences are within twice their sampling error; raise --samples to resolve "
                  "the ordering")
    else:
        print(f"MRMS against the input: {mrms_result.mrms:.6g} +- {mrms_result.stderr:.2g} of the bounding-box "
              f"diagonal ({mrms_result.n_samples} samples per mesh)")
    print(f"wrote {out}")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from jnd.mrms import MrmsReference
    from jnd.noise import NoiseOptions, add_noise

    from ..outputs import write_values
    from .common import load_mesh_arg, orientation_json, print_json, profiler_from_args

    out = _check_args(args)
    mesh = load_mesh_arg(args)
    profiler = profiler_from_args(args, mesh)  # display, camera, model and --light-band
    common = dict(direction=args.direction, seed=args.seed, light=args.light, n_lights=args.lights)
    reference = MrmsReference(mesh, n_samples=args.samples, seed=0)
    match = None
    if args.match_mrms:
        results, table, largest, resolved = _matched(args, mesh, profiler, reference, common)
        noise, mrms_result = results[args.method]
        match = {"jnd_level": args.level, "ratio": args.mrms_ratio, "methods": table,
                 "largest_mrms": largest, "ordering_beyond_sampling_error": resolved}
    else:
        noise = add_noise(mesh, options=NoiseOptions(method=args.method, level=args.level, **common), profiler=profiler)
        mrms_result = reference.mrms(noise.mesh)
    ref = profiler.topology.file_to_merged >= 0
    values = {
        "magnitude": noise.magnitude,
        "sign": noise.signs.astype(np.int32),
        "modulation": np.where(ref, noise.modulation, np.nan),
    }
    write_values(out, noise.mesh, values, overwrite=args.overwrite)
    mag = noise.magnitude[ref]
    if args.json:
        summary = {
            "mesh": str(args.mesh),
            "orientation": orientation_json(mesh),
            "output": str(out),
            "method": args.method,
            "beta": noise.options.level,
            "direction": args.direction,
            "seed": args.seed,
            "light": args.light if isinstance(args.light, str) else list(map(float, args.light)),
            "magnitude_min": float(mag.min()),
            "magnitude_median": float(np.median(mag)),
            "magnitude_max": float(mag.max()),
            "jnd_search": noise.counts,
            "mrms": mrms_result.to_dict(),
        }
        if match is not None:
            summary["match_mrms"] = match
        print_json(summary)
        return 0
    _print_summary(args, out, noise, mrms_result, mag, match)
    return 0
