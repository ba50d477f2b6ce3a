"""Stopping a long command: ``kill`` (SIGTERM) or Ctrl-C on ``jndlab demo`` stops its worker processes too.

The demo simulates its panel in 2 spawned worker processes.  Before, SIGTERM killed the parent alone
and each worker went on with its whole share of the panel (minutes) with nobody to collect it.  Here
the real command runs in its own process group; once its workers have started logging trials, the
parent (``kill PID``) or the whole group (Ctrl-C in a terminal) gets the signal: the parent must exit
143 or 130 with one line, no process of the group may survive it, and every trial file already
written must still be there.  (Whether the workers' sessions end ``aborted`` or stay ``running``
depends on timing: a fresh-clone CI run had them ``running`` in all three cases; either is resumable.)
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from analysis.log_format import METADATA_KEY

REPO = Path(__file__).resolve().parents[1]


def _as_in_a_terminal() -> None:
    """Run in the child before exec: SIGINT back to its default.  A process started with SIGINT ignored
    (a background job of a non-interactive shell, as `nohup ... &` CI runs are) passes that on, and
    Python then keeps it ignored: the demo would never see the signal this test sends (what hung the
    SIGINT cases in fresh-clone CI runs, reproduced by running this file with SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _group(pgid: int) -> list[int]:
    """Live (not zombie) processes of process group ``pgid``, read from /proc."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) ": state, ppid, pgrp, ...
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(d.name))
    return out


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc")
@pytest.mark.parametrize("sig, group, code, word", [(signal.SIGTERM, False, 143, "terminated"),
                                                   (signal.SIGINT, False, 130, "interrupted"),
                                                   (signal.SIGINT, True, 130, "interrupted")])
def test_stopping_the_demo_stops_its_workers(tmp_path, sig, group, code, word):
    out = tmp_path / "demo"
    proc = subprocess.Popen([sys.executable, "-m", "experiments.cli", "demo", "-o", str(out)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_as_in_a_terminal)
    try:
        deadline = time.monotonic() + 300
        logged = []
        while time.monotonic() < deadline and proc.poll() is None:
            logged = [p for p in out.rglob("*_beh.tsv") if p.stat().st_size > 0]
            if logged:  # the workers are logging trials
                break
            time.sleep(0.2)
        assert proc.poll() is None and logged, "the demo's workers never started logging"
        time.sleep(1.0)  # the workers are inside their sessions
        sizes = {p: p.stat().st_size for p in out.rglob("*_beh.tsv")}
        if group:
            os.killpg(proc.pid, sig)  # the whole group, as Ctrl-C in a terminal does
        else:
            os.kill(proc.pid, sig)  # the parent only, as `kill PID` does
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == code, err
        assert err.strip().splitlines()[-1] == f"jndlab demo: {word}", err
        left = _group(proc.pid)
        for _ in range(50):  # terminate() has been sent; give the kernel a moment to reap them
            if not left:
                break
            time.sleep(0.1)
            left = _group(proc.pid)
        assert left == [], f"worker processes still running after the demo stopped: {left}"
        for tsv, size in sizes.items():  # nothing already written is lost
            assert tsv.exists() and tsv.stat().st_size >= size, tsv
    finally:
        if proc.poll() is None:
            proc.kill()
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.mark.slow
def test_sigterm_leaves_a_running_session_aborted_and_resumable(tmp_path):
    """SIGTERM during ``jndlab run`` unwinds like Ctrl-C: the sidecar says aborted (an ``interrupted``
    event with the trials logged), not an error, and rerunning the command resumes from the log."""
    data = tmp_path / "data"
    cmd = [sys.executable, "-m", "experiments.cli", "run", str(REPO / "protocols" / "csf.toml"), "--participant", "t01",
           "--session", "1", "--data-dir", str(data), "--observer", "simulated", "--seed", "3", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        tsv = []
        while time.monotonic() < deadline and proc.poll() is None:
            tsv = [p for p in data.rglob("*_beh.tsv") if p.read_bytes().count(b"\n") > 5]
            if tsv:
                break
            time.sleep(0.05)
        assert proc.poll() is None and tsv, "the session never logged 5 trials"
        os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143 and err.strip().splitlines()[-1] == "jndlab run: terminated", err
    meta = json.loads(next(data.rglob("*_beh.json")).read_text())[METADATA_KEY]
    n_rows = tsv[0].read_bytes().count(b"\n") - 1
    assert meta["state"] == "aborted" and meta["history"][-1]["event"] == "interrupted", meta["history"][-1]
    assert meta["history"][-1]["trials_logged"] == meta["n_trials_logged"] == n_rows  # every logged trial counted
    again = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    meta = json.loads(next(data.rglob("*_beh.json")).read_text())[METADATA_KEY]
    assert meta["state"] == "completed" and any(e["event"] == "resume" for e in meta["history"])
