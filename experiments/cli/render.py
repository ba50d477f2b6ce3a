"""``jndlab render MESH -o OUT.png``: a flat-shaded picture of a mesh, optionally coloured by a per-vertex value.

The picture is what the lab renderer draws (:mod:`stimuli.render`): Eq. (1) shading under one white
directional light, through the display transfer (gamma or a calibration file), dithered unless
``--no-dither``.  The camera is :meth:`jnd.display.Camera.framing` (the JND model's default camera),
so a JND profile and its picture share one view.

``--values FILE.ply`` colours the mesh by a per-vertex float property (``--property``, default
``jnd``, as written by ``jndlab profile``), interpolated across faces and multiplied by the shading,
with a colour bar to the right of the picture (the paper's Fig. 11); the output is then wider than
``--width`` by the colour bar.  With values the default ambient level is 0.3 so that faces turned
away from the light still show their colour.

``--json`` prints the view and projection matrices (column-vector convention, ``clip = P @ V @
[x, 1]``), the light in model coordinates and the viewport, so anyone can reproduce a pixel.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import checks

from .common import add_mesh_args, light_spec, positive_float, positive_int

#: Colour-bar strip added to the right of a picture with values, pixels.
COLOURBAR_PX = 180
#: Ambient level used with --values unless --ambient is given.
VALUES_AMBIENT = 0.3


def register(sub) -> None:
    p = sub.add_parser(
        "render",
        help="flat-shaded PNG of a mesh, optionally coloured by a per-vertex value (e.g. a JND profile)",
        description="Render MESH with flat shading (Eq. 1) under one white directional light to a PNG. "
        "--values colours it by a per-vertex property of a PLY file, with a colour bar.",
    )
    p.add_argument("mesh", help="input mesh (OBJ, PLY, OFF or STL)")
    add_mesh_args(p)
    p.add_argument("-o", "--output", required=True, help="output PNG (.png is added when there is no extension)")
    g = p.add_argument_group("camera and light")
    g.add_argument("--width", type=positive_int, default=1920, help="picture width in pixels (default 1920)")
    g.add_argument("--height", type=positive_int, default=1080, help="picture height in pixels (default 1080)")
    g.add_argument("--fov-deg", type=positive_float, default=None,
                   help="vertical field of view in degrees (default 60, the JND model's camera)")
    g.add_argument("--camera-distance", type=positive_float, default=None,
                   help="camera distance to the bounding-box centre, model units (default: the bounding-box diagonal)")
    g.add_argument("--light", type=light_spec, default="front", metavar="front|top-left|X,Y,Z",
                   help="light fixed to the camera, or a model-space direction towards the light (default front)")
    g = p.add_argument_group("display")
    t = g.add_mutually_exclusive_group()
    t.add_argument("--gamma", type=positive_float, default=2.2, help="display gamma (default 2.2)")
    t.add_argument("--calibration", metavar="FILE.json", default=None,
                   help="measured grey ramp of the display (format: stimuli.transfer) instead of --gamma")
    g.add_argument("--samples", type=int, default=0, help="multisampling: 0 (exact pixels, default), 2, 4")
    g.add_argument("--no-dither", action="store_true", help="round to the nearest code instead of dithering")
    g.add_argument("--background", type=float, default=0.0, help="linear luminance of the background (default 0)")
    g.add_argument("--ambient", type=float, default=None,
                   help=f"ambient level in [0, 1) (default 0; {VALUES_AMBIENT:g} with --values)")
    g = p.add_argument_group("colouring by a per-vertex value")
    g.add_argument("--values", metavar="FILE.ply", default=None, help="PLY file with a per-vertex float property")
    g.add_argument("--property", default=None, help="name of the vertex property (default jnd)")
    g.add_argument("--colormap", default=None, help="matplotlib colour map (default viridis)")
    g.add_argument("--range", default=None, metavar="LO,HI", help="values at the ends of the colour map "
                   "(default: their min and max)")
    p.add_argument("--json", action="store_true", help="print the camera matrices, light and viewport as JSON")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.set_defaults(func=run)


# --------------------------------------------------------------------------- the command


def _output_path(text: str, overwrite: bool) -> Path:
    out = Path(text) if text else None
    if out is not None and out.suffix == "" and out.name:
        out = out.with_suffix(".png")
    if out is not None and out.suffix.lower() != ".png":
        raise ValueError(f"-o {text}: expected a .png output")
    return checks.output_path("-o", "" if out is None else out, overwrite=overwrite)


def _value_range(text):
    if text is None:
        return None
    parts = text.split(",")
    try:
        lo, hi = (checks.number("--range", p) for p in parts)
    except ValueError:  # a checks.CheckError, or not two parts
        raise ValueError(f"--range {text!r}: expected two numbers LO,HI") from None
    if not lo < hi:
        raise ValueError(f"--range {text!r}: LO must be below HI")
    return (lo, hi)


def _png_bytes(image) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    return buf.getvalue()


def _with_colourbar(image, *, cmap_name: str, value_range, label: str, background: float) -> bytes:
    """The picture with a matplotlib colour bar composited on its right, as PNG bytes."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    h, w = image.shape[:2]
    total = w + COLOURBAR_PX
    dpi = 100
    face = image[0, 0] / 255.0 if image.size else (0, 0, 0)
    ink = "white" if float(sum(face[:3])) / 3 < 0.5 else "black"
    fig = plt.figure(figsize=(total / dpi, h / dpi), dpi=dpi, facecolor=tuple(face[:3]))
    try:
        ax = fig.add_axes((0.0, 0.0, w / total, 1.0))
        ax.imshow(image, interpolation="nearest")
        ax.set_axis_off()
        cax = fig.add_axes(((w + 0.2 * COLOURBAR_PX) / total, 0.1, 0.15 * COLOURBAR_PX / total, 0.8))
        bar = fig.colorbar(ScalarMappable(norm=Normalize(*value_range), cmap=matplotlib.colormaps[cmap_name]), cax=cax)
        bar.set_label(label, color=ink)
        bar.ax.tick_params(colors=ink)
        bar.outline.set_edgecolor(ink)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi, facecolor=fig.get_facecolor())
    finally:
        plt.close(fig)
    return buf.getvalue()


def _transfer_from_args(args):
    """The display transfer (``--calibration`` file or ``--gamma``) and the output bit depth."""
    from jnd.errors import JndlabError
    from stimuli.transfer import Calibration, GammaTransfer

    if not args.calibration:
        return GammaTransfer(args.gamma), 8
    cal_path = checks.input_file("a calibration file", args.calibration)
    try:
        text = cal_path.read_text(encoding="utf-8")
    except OSError as exc:
        raise JndlabError(f"{cal_path}: cannot read ({exc.strerror or exc})") from None
    transfer = Calibration.from_json(text, source=str(cal_path))
    return transfer, transfer.bits


def _values_from_args(args, mesh, value_range):
    """``--values``: the per-vertex values, the colour map's 256 RGB rows and the value range (by default
    the values' own over the referenced vertices); all None without ``--values``."""
    import numpy as np

    from jnd.errors import JndlabError
    from jnd.mesh import read_vertex_property

    if not args.values:
        return None, None, value_range
    values = read_vertex_property(args.values, args.property)
    if values.shape[0] != mesh.n_vertices:
        raise JndlabError(f"{args.values}: {values.shape[0]} vertices, but {args.mesh} has {mesh.n_vertices}")
    bad = ~np.isfinite(values[mesh.referenced_indices()])
    if np.any(bad):
        raise JndlabError(f"{args.values}: property {args.property!r}: {int(bad.sum())} vertices used by faces have NaN "
                          "or infinite values")
    import matplotlib

    if args.colormap not in matplotlib.colormaps:
        raise ValueError(f"--colormap {args.colormap!r}: not a matplotlib colour map (e.g. viridis, magma, jet)")
    colormap = matplotlib.colormaps[args.colormap](np.linspace(0.0, 1.0, 256))[:, :3]
    used = values[mesh.referenced_indices()]
    if value_range is None and np.all(np.isfinite(used)):
        value_range = (float(used.min()), float(used.max()))
        if value_range[0] == value_range[1]:
            value_range = (value_range[0] - 0.5, value_range[1] + 0.5)
    return values, colormap, value_range


def _draw(args, mesh, camera, light, *, transfer, bits: int, ambient: float, values, value_range, colormap):
    """The picture, drawn offscreen (EGL) as ``(height, width, 3)`` uint8."""
    from jnd.errors import JndlabError
    from stimuli.render import Renderer

    try:
        renderer = Renderer.offscreen((args.width, args.height), samples=args.samples, transfer=transfer,
                                      dither=not args.no_dither, output_bits=bits, background=args.background,
                                      ambient=ambient)
    except Exception as exc:  # moderngl raises its own types when no EGL context can be made
        if isinstance(exc, ValueError):
            raise
        raise JndlabError(f"--width {args.width} --height {args.height}: cannot create an offscreen OpenGL context "
                          f"(EGL) of that size: {exc}") from None
    try:
        renderer.draw(mesh, camera, light, values=values, value_range=value_range, colormap=colormap)
        return renderer.read_image()
    finally:
        renderer.release()


def _summary(args, out, mesh, camera, light, *, transfer, bits: int, ambient: float, values, value_range) -> dict:
    """The ``--json`` document: what was drawn, with the matrices to reproduce it."""
    from .common import orientation_json

    return {
        "mesh": str(args.mesh),
        "orientation": orientation_json(mesh),
        "output": str(out),
        "viewport_px": [0, 0, args.width, args.height],
        "view_matrix": camera.view_matrix(),
        "projection_matrix": camera.projection_matrix(),
        "matrix_convention": "column vectors: clip = projection_matrix @ view_matrix @ [x, y, z, 1]",
        "light_model": light,
        "light": args.light if isinstance(args.light, str) else "model",
        "camera": camera.to_dict(),
        "transfer": transfer.to_dict(),
        "output_bits": bits,
        "samples": args.samples,
        "dither": not args.no_dither,
        "background": args.background,
        "ambient": ambient,
        "values": None if values is None else {"file": str(args.values), "property": args.property,
                                               "range": list(value_range), "colormap": args.colormap},
    }


def run(args: argparse.Namespace) -> int:
    from jnd.display import DEFAULT_FOV_DEG, Camera
    from jnd.lighting import resolve_light

    from ..outputs import atomic_write_bytes
    from .common import load_mesh_arg, print_json

    out = _output_path(args.output, args.overwrite)
    if isinstance(args.light, str) and args.light == "independent":
        raise ValueError("--light independent: a picture needs one light (front, top-left or X,Y,Z)")
    if not args.values:
        given = [f"{o} {v}" for o, v in (("--property", args.property), ("--colormap", args.colormap),
                                          ("--range", args.range)) if v is not None]
        if given:
            raise ValueError(f"{given[0]}: only applies with --values FILE.ply (the per-vertex values to colour by)")
    args.property = "jnd" if args.property is None else args.property
    args.colormap = "viridis" if args.colormap is None else args.colormap
    value_range = _value_range(args.range)
    mesh = load_mesh_arg(args)
    camera = Camera.framing(mesh.bounds(), fov_deg=args.fov_deg or DEFAULT_FOV_DEG, distance=args.camera_distance,
                            viewport_px=(args.width, args.height))
    light = resolve_light(args.light, camera)
    transfer, bits = _transfer_from_args(args)
    values, colormap, value_range = _values_from_args(args, mesh, value_range)
    ambient = args.ambient if args.ambient is not None else (VALUES_AMBIENT if values is not None else 0.0)
    image = _draw(args, mesh, camera, light, transfer=transfer, bits=bits, ambient=ambient, values=values,
                  value_range=value_range, colormap=colormap)

    if values is not None:
        png = _with_colourbar(image, cmap_name=args.colormap, value_range=value_range, label=args.property,
                              background=args.background)
    else:
        png = _png_bytes(image)
    atomic_write_bytes(out, png, overwrite=args.overwrite)

    if args.json:
        print_json(_summary(args, out, mesh, camera, light, transfer=transfer, bits=bits, ambient=ambient,
                            values=values, value_range=value_range))
    else:
        print(f"wrote {out} ({args.width}x{args.height}{' + colour bar' if values is not None else ''})")
    return 0
