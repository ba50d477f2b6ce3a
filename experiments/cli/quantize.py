"""``jndlab quantize MESH --bits 6-16 [--draco OUT.drc] [--plot OUT.png]``: the JND score of coordinate
quantization and its optimal level (paper §6.2, Fig. 17), on a uniform grid and as Google Draco encodes it."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from .common import add_mesh_args, add_model_args, add_viewing_args


def bits_spec(text: str) -> list[int]:
    """``8``, ``6-16`` or ``6,8,10`` -> a sorted list of bit counts in [1, 30]."""
    from jnd.quantization import MAX_BITS

    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:\s*-\s*(\d+))?", part)
        if not m:
            raise ValueError(f"--bits {text!r}: expected N, LO-HI or a comma-separated list, e.g. 6-16")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) else lo
        if lo > hi:
            raise ValueError(f"--bits {text!r}: range {lo}-{hi} is empty (LO must be <= HI)")
        if lo < 1 or hi > MAX_BITS:
            raise ValueError(f"--bits {text!r}: bits per coordinate must be in [1, {MAX_BITS}]")
        out.update(range(lo, hi + 1))
    return sorted(out)


def register(sub) -> None:
    p = sub.add_parser(
        "quantize",
        help="JND score S (Eq. 19) of coordinate quantization versus bits, and the optimal level (paper §6.2); "
        "optionally the Draco encoding at that level",
        description="Quantize the coordinates uniformly over the bounding box at each number of bits per "
        "coordinate, score each level by S = mean(|displacement| / JND in the displacement's direction) (Eq. 19; "
        "light-independent by default) and by FMPD (Wang et al. 2012, a global metric without threshold), and "
        "report the optimal level: the lowest with S < 1. With --draco, the same sweep is also run on the mesh "
        "as Google Draco encodes and decodes it (Draco's own quantization grid; S from its decoded positions), "
        "with the encoded size in bytes, and the mesh is written as a Draco file at Draco's optimal level.",
    )
    p.add_argument("mesh", help="input mesh (OBJ, PLY, OFF or STL)")
    add_mesh_args(p)
    p.add_argument("--bits", default="6-16", metavar="LO-HI",
                   help="bits per coordinate to evaluate: N, LO-HI or a list (default 6-16)")
    p.add_argument("--draco", default=None, metavar="OUT.drc",
                   help="also sweep Draco's encoding and write the mesh there at its optimal level")
    p.add_argument("--draco-level", default=None, metavar="0-10",
                   help="Draco compression level (default 7, draco_encoder's default)")
    p.add_argument("--plot", default=None, metavar="OUT.png",
                   help="plot S and FMPD versus bits (the paper's Fig. 17), with the Draco size when --draco")
    add_viewing_args(p)
    add_model_args(p, light_default="independent")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--overwrite", action="store_true", help="replace the plot and the Draco file if they exist")
    p.set_defaults(func=run)


def _plot(path: Path, uniform, draco, title: str, overwrite: bool) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..outputs import atomic_write_bytes

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10.0, 3.8), dpi=120)
    for sweep, colour, name, dy in ((uniform, "C0", "uniform grid", -14), (draco, "C2", "Draco", 8)):
        if sweep is None:
            continue
        ax.plot(sweep.bits, sweep.scores, "o-", color=colour, label=f"S (Eq. 19), {name}")
        if sweep.optimal_bits is not None:
            s = sweep.scores[sweep.bits.index(sweep.optimal_bits)]
            ax.plot([sweep.optimal_bits], [s], "o", ms=11, mfc="none", mec="C3", mew=2)
            ax.annotate(f"{sweep.optimal_bits} bpc", (sweep.optimal_bits, s), textcoords="offset points",
                        xytext=(6, dy), fontsize=8, color=colour)
        ax2.plot(sweep.bits, sweep.fmpd, "s-", color=colour, label=f"FMPD, {name}")
    ax.axhline(1.0, color="0.4", ls="--", lw=1, label="S = 1 (visibility threshold)")
    ax.set_xlabel("Quantization level (bpc)")
    ax.set_ylabel("JND score S")
    ax.set_ylim(0, 5)  # Fig. 17's range
    ax.set_xticks(list(uniform.bits))
    ax.set_title(f"{title}: JND score", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    ax2.set_xlabel("Quantization level (bpc)")
    ax2.set_ylabel("FMPD (no threshold)")
    ax2.set_ylim(0, 1.05)
    ax2.set_xticks(list(uniform.bits))
    ax2.set_title(f"{title}: FMPD (Wang et al. 2012)" + (" and Draco size" if draco is not None else ""), fontsize=9)
    if draco is not None:
        ax3 = ax2.twinx()
        ax3.plot(draco.bits, [b / 1024 for b in draco.n_bytes], "^:", color="C1", label="Draco size")
        ax3.set_ylabel("Draco size (KiB)")
        ax3.set_ylim(bottom=0)
        handles = ax2.get_legend_handles_labels()[0] + ax3.get_legend_handles_labels()[0]
        ax2.legend(handles, [h.get_label() for h in handles], fontsize=7, loc="center right")
    else:
        ax2.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue(), overwrite=overwrite)


def run(args: argparse.Namespace) -> int:
    import checks
    from jnd.quantization import draco_encode, quantization_sweep

    from ..outputs import atomic_write_bytes
    from .common import load_mesh_arg, orientation_json, print_json, profiler_from_args

    args.bits = bits_spec(args.bits)
    if args.draco_level is not None and args.draco is None:
        raise checks.CheckError(f"--draco-level {args.draco_level}: only applies with --draco OUT.drc")
    level = checks.integer("--draco-level", "7" if args.draco_level is None else args.draco_level, lo=0, hi=10)
    plot = None if args.plot is None else checks.output_path("--plot", args.plot, overwrite=args.overwrite,
                                                             suffixes=(".png",))
    draco_out = None if args.draco is None else checks.output_path("--draco", args.draco, overwrite=args.overwrite,
                                                                   suffixes=(".drc",))
    if plot is not None and draco_out is not None and plot.resolve() == draco_out.resolve():
        raise checks.CheckError(f"--plot and --draco name the same file {plot}")
    mesh = load_mesh_arg(args)
    profiler = profiler_from_args(args, mesh)  # display, camera, model and --light-band
    settings = dict(bits=args.bits, light=args.light, n_lights=args.lights, profiler=profiler)
    sweep = quantization_sweep(mesh, **settings)
    draco = None if draco_out is None else quantization_sweep(mesh, codec="draco", compression_level=level,
                                                              **settings)
    if draco is not None and draco.optimal_bits is None:
        raise checks.CheckError(f"--draco {args.draco}: no level in {args.bits[0]}-{args.bits[-1]} bpc has S < 1 "
                                "under Draco; nothing written (try more --bits)")
    if plot is not None:
        _plot(plot, sweep, draco, Path(args.mesh).name, args.overwrite)
    if draco is not None:
        atomic_write_bytes(draco_out, draco_encode(mesh, draco.optimal_bits, compression_level=level),
                           overwrite=args.overwrite)
    if args.json:
        out = {"mesh": str(args.mesh), "orientation": orientation_json(mesh), **sweep.to_dict(), "plot": str(plot) if plot else None}
        if draco is not None:
            out["draco"] = {**draco.to_dict(), "compression_level": level, "output": str(draco_out),
                            "output_bytes": draco.n_bytes[draco.bits.index(draco.optimal_bits)]}
        print_json(out)
        return 0
    print(f"{args.mesh}: JND score S (Eq. 19) and FMPD of uniform quantization over the bounding box, light {args.light}")
    _table(sweep)
    if draco is not None:
        print(f"Google Draco (compression level {level}; S from Draco's decoded positions):")
        _table(draco)
        i = draco.bits.index(draco.optimal_bits)
        print(f"wrote {draco_out} ({draco.n_bytes[i]} bytes at {draco.optimal_bits} bpc)")
    if not sweep.monotone:
        print("note: S is not monotone in the bits over this sweep")
    if plot is not None:
        print(f"wrote {plot}")
    print(f"({sweep.seconds + (draco.seconds if draco else 0.0):.1f} s)")
    return 0


def _table(sweep) -> None:
    sizes = sweep.n_bytes is not None
    print(" bits         S      FMPD   max error (model units)" + ("      bytes" if sizes else ""))
    for k, (b, s, e) in enumerate(zip(sweep.bits, sweep.scores, sweep.max_error)):
        mark = "  <- optimal" if b == sweep.optimal_bits else ""
        size = f" {sweep.n_bytes[k]:10d}" if sizes else ""
        print(f"{b:5d} {s:9.4g} {sweep.fmpd[k]:9.4g} {e:12.4g}{size}{mark}")
    if sweep.optimal_bits is None:
        print(f"no level in {sweep.bits[0]}-{sweep.bits[-1]} bpc has S < 1: try more bits")
    else:
        i = sweep.bits.index(sweep.optimal_bits)
        below = f"; S = {sweep.scores[i - 1]:.4g} at {sweep.bits[i - 1]} bpc" if i > 0 else \
            " (the lowest level evaluated: fewer bits may do)"
        print(f"optimal: {sweep.optimal_bits} bpc (S = {sweep.scores[i]:.4g}{below})")
