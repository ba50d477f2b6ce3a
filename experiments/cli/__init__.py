"""The ``jndlab`` command line: one sub-command per module in this package.

Each sub-command module defines ``register(subparsers)``, which adds its parser and sets
``func`` to a callable ``(args) -> int``.  Heavy imports happen inside those callables so that
``jndlab --help`` stays fast.

Errors a user can fix (a bad file, field or value) are printed as one line,
``jndlab <command>: error: <message>``, with exit status 2; nothing is printed as a traceback
unless ``JNDLAB_DEBUG=1`` is set.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import os
import signal
import sys
import threading

from jnd.errors import JndlabError

#: Sub-command modules, in the order ``jndlab --help`` lists them, with the one-line help each module's
#: ``register`` gives its parser (``tests/test_cli_startup.py`` checks that the two agree).
COMMAND_HELP: dict[str, str] = {
    "profile": "per-vertex JND of a mesh (PLY with a 'jnd' vertex property, or .npy/.csv); --trace V plots one vertex",
    "render": "flat-shaded PNG of a mesh, optionally coloured by a per-vertex value (e.g. a JND profile)",
    "run": "run or resume a session of a protocol (CSF, masking or validation), with a person or a simulated observer",
    "fit": "fit CSF (Eq. 6), masking (Eq. 7) and slope (Eq. 11) from BIDS session logs; write params.toml",
    "ratings": "analyse a validation study: screening, MOS with intervals, mixed model, agreement, metric "
               "correlations (Fig. 12); or plan one with --power",
    "noise": "add uniform, roughness- or JND-modulated random noise to a mesh (paper Eq. 13)",
    "mrms": "MRMS distance between two meshes (relative to the bounding-box diagonal)",
    "simplify": "simplify a mesh by edge collapses until the next one would be visible (paper §6.1)",
    "quantize": "JND score S (Eq. 19) of coordinate quantization versus bits, and the optimal level (paper §6.2); "
                "optionally the Draco encoding at that level",
    "stimulus-set": "generate the noisy meshes a validation stimulus list names (JND, roughness and uniform noise, "
                    "MRMS-matched) and write the list with its mrms column filled",
    "upgrade-data": "convert a data folder written before the BIDS layout (sub-*/ses-*/*_beh.*) in place; nothing is lost",
    "demo": "run the whole pipeline offscreen on an embedded default: simulated panel, fit, JND profile, "
            "heat map, quantization, simplification",
}
COMMANDS: tuple[str, ...] = tuple(COMMAND_HELP)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``jndlab <command>: error: ...``), exit status 2,
    like every other user error of the command line (argparse would print the whole usage first)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``jndlab`` parser.  With ``argv``, only the sub-command it names is registered in full (its
    module imported); the others get their one-line help only, so that start-up imports nothing
    heavy (``jndlab --help`` imports neither numpy nor any sub-command).  Without ``argv``, all are."""
    parser = OneLineParser(
        prog="jndlab",
        description="Just-noticeable vertex displacement on flat-shaded meshes: "
        "stimuli, lab sessions, fits, per-vertex JND and its applications.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser)
    wanted = None if argv is None else next((a for a in argv if not a.startswith("-")), "")
    for name in COMMANDS:
        if wanted is None or name == wanted:
            importlib.import_module(f"experiments.cli.{name.replace('-', '_')}").register(sub)
        else:
            sub.add_parser(name, help=COMMAND_HELP[name])
    return parser


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that it unwinds as Ctrl-C does: a running session is left
    aborted and resumable, worker processes are stopped."""


def _raise_terminated(signum, frame):
    raise _Terminated


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        return int(args.func(args) or 0)
    except _Terminated:
        print(f"jndlab {args.command}: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"jndlab {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (JndlabError, ValueError, OSError) as exc:
        if os.environ.get("JNDLAB_DEBUG") == "1":
            raise
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"jndlab {args.command}: error: {message}", file=sys.stderr)
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def console() -> int:
    """The ``jndlab`` command (and ``python -m experiments.cli``): :func:`main`, then ``gc.freeze()``.

    A process that ends walks every object still alive in the interpreter's last garbage collections,
    most of them numba's (types, templates, compiled functions: about 68,000 after ``jndlab profile
    horse.ply``, 0.044 s a collection): 0.13-0.21 s of that whole process (1.52 -> 1.39 s fastest, 1.74 ->
    1.53 s median of 8 alternated runs), 0.13-0.17 s of ``jndlab mrms bimba.off`` against its near copy
    (1.36 -> 1.23 s, 1.46 -> 1.29 s).  Frozen, those objects go with the rest of the process's memory to the
    operating system.  Everything else of the exit still happens: atexit handlers, buffered files flushed
    and closed, non-daemon threads joined.  A library caller of :func:`main` keeps its collector as it was.
    """
    status = main()
    gc.freeze()
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(console())
