"""Options shared by the sub-commands that compute JNDs: display, observer, camera, light, model, search."""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import sys
import time

import checks
from analysis.json_values import strict_json
from checks import CheckError
from jnd.display import DEFAULT_FOV_DEG, DEFAULT_VIEWING_DISTANCE_CM, PAPER_DIAGONAL_IN, Display
from jnd.errors import JndlabError
from jnd.lighting import DEFAULT_LIGHT_BAND, DEFAULT_N_LIGHTS, parse_light, parse_light_band
from jnd.params import load_params
from jnd.perception import PerceptualModel
from jnd.search import (DEFAULT_PRECISION, DEFAULT_VISIBILITY_THRESHOLD, MAX_UPPER_BOUND_DIAGONALS, SEARCH_METHODS,
                        SearchOptions)


def screen_size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) <= 0 or int(m.group(2)) <= 0:
        raise argparse.ArgumentTypeError(f"--screen {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 1920x1080")
    return int(m.group(1)), int(m.group(2))


def parse_argument(text: str, check, expected: str, *, option: str | None = None):
    """``check(text)`` (a :mod:`checks` function) for an argparse ``type=``, its refusal as one line.

    argparse prefixes the option (``argument --lights: '0': expected a whole number > 0``), which a
    type function does not know; ``expected`` says what is allowed; ``option`` names it once more at
    the start of the message (``argument --trace: --trace '-3': ...``), for errors quoted on their own.
    """
    try:
        return check(text)
    except CheckError:
        prefix = "" if option is None else f"{option} "
        raise argparse.ArgumentTypeError(f"{prefix}{text!r}: expected {expected}") from None


def positive_float(text: str) -> float:
    """A finite number > 0 (``--distance-cm 50``)."""
    return parse_argument(text, lambda t: checks.number("value", t, lo=0, lo_open=True), "a finite number > 0")


def positive_int(text: str) -> int:
    """A whole number > 0 (``--lights 64``)."""
    return parse_argument(text, lambda t: checks.integer("value", t, lo=1), "a whole number > 0")


def light_spec(text: str):
    try:
        return parse_light(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def light_band(text: str) -> tuple[float, float]:
    try:
        return parse_light_band(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_viewing_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("display, observer and camera")
    g.add_argument("--screen", type=screen_size, default=(1920, 1080), metavar="WxH",
                   help="screen resolution in pixels (default 1920x1080)")
    g.add_argument("--diagonal-in", type=positive_float, default=PAPER_DIAGONAL_IN,
                   help=f"screen diagonal in inches (default {PAPER_DIAGONAL_IN:g})")
    g.add_argument("--distance-cm", type=positive_float, default=DEFAULT_VIEWING_DISTANCE_CM,
                   help=f"observer distance to the screen in cm (default {DEFAULT_VIEWING_DISTANCE_CM:g})")
    g.add_argument("--fov-deg", type=positive_float, default=DEFAULT_FOV_DEG,
                   help=f"vertical field of view of the camera in degrees (default {DEFAULT_FOV_DEG:g})")
    g.add_argument("--camera-distance", type=positive_float, default=None,
                   help="camera distance to the bounding-box centre in model units (default: the bounding-box diagonal)")


def add_model_args(parser: argparse.ArgumentParser, *, light_default: str = "front") -> None:
    g = parser.add_argument_group("perceptual model and light")
    g.add_argument("--light", type=light_spec, default=light_default, metavar="front|top-left|X,Y,Z|independent",
                   help=f"light fixed to the camera, a model-space direction, or the light-independent mode (default {light_default})")
    g.add_argument("--lights", type=positive_int, default=DEFAULT_N_LIGHTS, metavar="N",
                   help=f"lights per vertex in the light-independent mode (default {DEFAULT_N_LIGHTS})")
    lo, hi = DEFAULT_LIGHT_BAND
    g.add_argument("--light-band", type=light_band, default=DEFAULT_LIGHT_BAND, metavar="LO,HI",
                   help=f"polar band of the light-independent mode's lights, in units of alpha_bar (pi/2 minus the "
                   f"mean angle between the vertex normal and its faces' normals); half the lights on the ring at HI, "
                   f"half on a spiral over LO-HI (default {lo:g},{hi:g}: the cap is the authors' meshJND's, whose lights "
                   "lie in 0.80-0.85; see the README's light-band table)")
    g.add_argument("--params", default=None, metavar="PARAMS.toml",
                   help="fitted perceptual model (default: the paper's parameters)")


def add_search_args(parser: argparse.ArgumentParser) -> None:
    """Algorithm 1's settings (defaults from :class:`jnd.search.SearchOptions`)."""
    g = parser.add_argument_group("search (Algorithm 1)")
    g.add_argument("--threshold", type=positive_float, default=DEFAULT_VISIBILITY_THRESHOLD,
                   help=f"visibility threshold (default {DEFAULT_VISIBILITY_THRESHOLD:g})")
    g.add_argument("--precision", type=positive_float, default=DEFAULT_PRECISION,
                   help=f"visibility precision (default {DEFAULT_PRECISION:g})")
    g.add_argument("--upper-bound", type=positive_float, default=None,
                   help="largest displacement searched, model units (default: a tenth of the bounding-box diagonal; "
                   f"at most {MAX_UPPER_BOUND_DIAGONALS:g} diagonals)")
    g.add_argument("--search", choices=SEARCH_METHODS, default=SEARCH_METHODS[0],
                   help="first-crossing (default: proves that no smaller displacement is visible) or bisection "
                   "(Algorithm 1 verbatim, which can step over a crossing where the visibility is not monotone)")


def search_options_from_args(args) -> SearchOptions:
    """The :class:`SearchOptions` of ``--threshold --precision --upper-bound --search``, with option names in errors."""
    try:
        return SearchOptions(visibility_threshold=args.threshold, precision=args.precision,
                             upper_bound=args.upper_bound, search=args.search)
    except ValueError as exc:
        names = {"visibility_threshold": "--threshold", "precision": "--precision", "upper_bound": "--upper-bound",
                 "search": "--search"}
        message = str(exc)
        for field_name, option in names.items():
            if message.startswith(field_name + "="):
                message = option + " " + message[len(field_name) + 1:]
        raise JndlabError(message) from None


def profiler_from_args(args, mesh):
    """A :class:`jnd.profiler.Profiler` for ``mesh`` with the display, camera, model and light band of the
    options, the camera distance checked first (the model must span at least a pixel)."""
    from jnd.profiler import Profiler, check_camera_distance, check_geometry

    display = display_from_args(args)
    if getattr(args, "camera_distance", None) is not None:
        check_camera_distance(args.camera_distance, check_geometry(mesh), fov_deg=args.fov_deg,
                              viewport_height_px=display.resolution_px[1], name="--camera-distance")
    return Profiler(mesh, display=display, fov_deg=args.fov_deg, camera_distance=args.camera_distance,
                    model=model_from_args(args), light_band=getattr(args, "light_band", DEFAULT_LIGHT_BAND))


@contextlib.contextmanager
def progress_bar(desc: str, *, unit: str = "vtx", enabled: bool = True):
    """A ``progress(done, total)`` callback drawing a tqdm bar on stderr (after a second), closed on exit.

    tqdm itself is imported only when the work has lasted a second (its import is 40-50 ms, a twentieth of a
    short profile process)."""
    state = {"bar": None, "start": time.monotonic()}

    def update(done: int, total: int) -> None:
        if not enabled:
            return
        if state["bar"] is None:
            waited = time.monotonic() - state["start"]
            if waited < 1.0:
                return
            from tqdm import tqdm

            state["bar"] = tqdm(total=total, desc=desc, unit=unit, leave=False)
        state["bar"].update(done - state["bar"].n)

    try:
        yield update
    finally:
        if state["bar"] is not None:
            state["bar"].close()


def display_from_args(args) -> Display:
    if not (0 < args.diagonal_in < 1000):
        raise JndlabError(f"--diagonal-in {args.diagonal_in!r}: expected a screen diagonal in inches")
    return Display.from_diagonal_in(args.diagonal_in, resolution_px=args.screen, viewing_distance_cm=args.distance_cm)


def model_from_args(args) -> PerceptualModel:
    return load_params(args.params) if args.params else PerceptualModel()


def print_json(obj) -> None:
    """Print ``obj`` as strict JSON: NaN and infinities become ``null`` (JSON has no such numbers)."""
    json.dump(strict_json(obj), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


# --------------------------------------------------------------------------- mesh input (orientation)


def add_mesh_args(parser: argparse.ArgumentParser) -> None:
    """``--keep-orientation``, for every command that reads a mesh."""
    parser.add_argument("--keep-orientation", action="store_true",
                        help="keep the file's face winding (default: make it consistent and turn closed surfaces "
                        "outward, as the JND and the renderer read a face's outside from its winding)")


def load_mesh_arg(args, path=None, *, quiet: bool = False):
    """Load ``path`` (default ``args.mesh``), oriented unless ``--keep-orientation``.

    Prints what orienting changed (one line, on stdout) unless ``--json`` or ``quiet``; put
    :func:`orientation_json` of the mesh in the command's JSON.
    """
    from jnd.mesh import load_mesh

    mesh = load_mesh(args.mesh if path is None else path, orient=not getattr(args, "keep_orientation", False))
    line = mesh.orientation.describe()
    if line and not quiet and not getattr(args, "json", False):
        print(f"{mesh.source}: {line}")
    return mesh


def orientation_json(mesh) -> dict | None:
    """What orienting changed in ``mesh`` (:meth:`jnd.orientation.Orientation.to_dict`), for ``--json``."""
    return None if mesh.orientation is None else mesh.orientation.to_dict()
