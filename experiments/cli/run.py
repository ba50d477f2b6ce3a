"""``jndlab run PROTOCOL --participant ID --session N --data-dir DIR``: run or resume a lab session.

Exit status: 0 when the session is completed, 3 when it was aborted from the pause screen (the log
is kept and the same command resumes it), 2 for an error a user can fix (one line on stderr),
130 on Ctrl-C (the sidecar then says ``aborted``; the same command resumes).
"""

from __future__ import annotations

import argparse

import checks

from .common import parse_argument, positive_int

EXIT_ABORTED = 3


def _seed(text: str) -> int:
    """``--seed``: what :func:`experiments.session.check_seed` accepts, given as text."""
    return parse_argument(text, lambda t: checks.integer("--seed", t, lo=0, hi=2**63 - 1),
                          "a whole number from 0 to 2**63 - 1")


def register(sub) -> None:
    p = sub.add_parser(
        "run",
        help="run or resume a session of a protocol (CSF, masking or validation), with a person or a simulated observer",
        description="Run one session of PROTOCOL (protocols/csf.toml, masking.toml, validation.toml) and log every "
        "trial as it happens to DIR/sub-ID/ses-N/beh/sub-ID_ses-N_task-TASK_beh.tsv with a _beh.json sidecar (DIR is a "
        "BIDS dataset). "
        "Rerunning the same command after a crash or an abort continues with the next trial; a completed session is "
        "never overwritten (--new-session starts the next free session number). Human sessions open a glfw window "
        "(full screen unless --windowed); Esc pauses. Exit status 0: completed, 3: aborted (resumable), 2: error.",
    )
    p.add_argument("protocol", help="protocol file (TOML)")
    p.add_argument("--participant", required=True, metavar="ID", help="participant label: ASCII letters and digits")
    p.add_argument("--session", type=positive_int, default=1, metavar="N", help="session number (default 1)")
    p.add_argument("--data-dir", required=True, metavar="DIR", help="BIDS data folder (created if missing)")
    p.add_argument("--observer", choices=("human", "simulated"), default="human",
                   help="a person at the window (default), or the protocol's simulated observer, offscreen")
    p.add_argument("--params", default=None, metavar="PARAMS.toml",
                   help="perceptual model of the simulated observer, and of the masking protocol's CSF threshold when "
                        "its source is 'params' (default: the paper's)")
    p.add_argument("--false-alarm-rate", type=float, default=None, metavar="P",
                   help="simulated Yes/No observer: its false-alarm rate (default: the protocol's [simulation])")
    p.add_argument("--lapse-rate", type=float, default=None, metavar="P",
                   help="simulated Yes/No observer: its lapse rate (default: the protocol's [simulation])")
    p.add_argument("--seed", type=_seed, default=0, help="mixed into the session's randomisation (default 0)")
    p.add_argument("--windowed", action="store_true", help="a window of the protocol's resolution, not full screen")
    p.add_argument("--new-session", action="store_true",
                   help="start the next free session number (from --session) instead of resuming")
    p.add_argument("--quiet", action="store_true", help="print only the final summary line")
    p.set_defaults(func=run)


def _printer(quiet: bool, observer: str):
    def report(event: str, info: dict) -> None:
        if quiet:
            return
        if event in ("start", "resume"):
            what = "starting" if event == "start" else "resuming at"
            print(f"{what} trial {info['next_trial']}/{info['n_trials']}: {info['tsv']}", flush=True)
        elif event == "instructions":
            print("instructions shown", flush=True)
        elif event == "shown":
            print(f"shown: trial {info['trial']}", flush=True)
        elif event == "logged" and observer == "human":
            answer = f"response={info['response']}" if "response" in info else f"rating={info['rating']}"
            rt = info.get("rt_s", info.get("interaction_s"))
            print(f"logged: trial {info['trial']}/{info['n_trials']} {answer} key={info['key']} "
                  f"t={rt:.3f} s", flush=True)
        elif event in ("pause", "continue"):
            print(event, flush=True)
        elif event == "abort":
            print(f"aborted after {info['trials_logged']}/{info['n_trials']} trials: rerun the same command to resume",
                  flush=True)
    return report


def _observer(args):
    """``args.observer``, or a SimulatedObserver when its rates are given on the command line."""
    if args.false_alarm_rate is None and args.lapse_rate is None:
        return args.observer
    from jnd.params import load_params
    from jnd.perception import PerceptualModel

    from ..observers import SimulatedObserver
    from ..protocol import RatingProtocol, load_protocol

    if args.observer != "simulated":
        raise ValueError("--false-alarm-rate/--lapse-rate: only with --observer simulated")
    protocol = load_protocol(args.protocol)
    if isinstance(protocol, RatingProtocol):
        raise ValueError("--false-alarm-rate/--lapse-rate: only for Yes/No protocols (csf, masking)")
    sim = protocol.simulation
    return SimulatedObserver(load_params(args.params) if args.params else PerceptualModel(),
                             false_alarm_rate=sim.false_alarm_rate if args.false_alarm_rate is None else args.false_alarm_rate,
                             lapse_rate=sim.lapse_rate if args.lapse_rate is None else args.lapse_rate,
                             params_file=args.params)


def run(args: argparse.Namespace) -> int:
    from ..session import run_session, summary_line

    if not args.data_dir.strip():
        raise ValueError(f"--data-dir {args.data_dir!r}: must name a folder (the path is empty)")

    result = run_session(args.protocol, participant=args.participant, data_dir=args.data_dir,
                         observer=_observer(args), session=args.session, seed=args.seed, params=args.params,
                         new_session=args.new_session, windowed=args.windowed,
                         progress=_printer(args.quiet, args.observer))
    print(summary_line(result), flush=True)
    return 0 if result.state == "completed" else EXIT_ABORTED
