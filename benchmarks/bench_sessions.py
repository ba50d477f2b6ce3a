"""Simulated lab sessions: trial rate of the real runner offscreen, and where a trial's time goes.

1. One simulated CSF session of ``protocols/csf.toml`` (9 conditions x 20 trials) with a cold
   stimulus cache, then the same protocol for a second participant with the cache warm; one masking
   session (8 x 20) of the first participant (its mask contrasts from that participant's CSF).
   Target: a 180-trial simulated CSF session in a few seconds, rendering included.
2. A trial's parts: building the CSF stimulus at 16 cpd with the full 8-degree plane for a
   1920x1080 screen against the compact plane for the simulated 160x180 viewports, drawing it at
   both sizes, and one fsynced TSV row.
3. A panel like the analysis tests and the demo run: 5 simulated observers x 4 sessions of CSF and
   masking, in 2 processes.

Run with ``python benchmarks/run.py sessions``.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CSF = REPO / "protocols" / "csf.toml"
MASKING = REPO / "protocols" / "masking.toml"


def _time(fn, repeat: int) -> float:
    fn()
    start = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - start) / repeat


def main() -> None:
    from experiments.protocol import load_protocol
    from experiments.session import run_session, simulate_panel
    from experiments.yesno import StimulusCache, StimulusFactory, plan_conditions, simulation_renderer
    from stimuli.render import Renderer

    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp)
        cache = StimulusCache()
        protocol = load_protocol(CSF)
        renderer = simulation_renderer(protocol)
        try:
            print("1. simulated sessions (real runner, offscreen EGL, 2x160x180 frame)")
            for participant, what in (("b01", "CSF, cold cache"), ("b02", "CSF, warm cache")):
                r = run_session(protocol, participant=participant, data_dir=data, observer="simulated",
                                renderer=renderer, stimulus_cache=cache)
                print(f"   {what:<18} {r.n_run} trials in {r.seconds:5.2f} s: {r.n_run / r.seconds:6.1f} trials/s")
            r = run_session(MASKING, participant="b01", data_dir=data, observer="simulated", renderer=renderer,
                            stimulus_cache=cache)
            print(f"   {'masking, cold':<18} {r.n_run} trials in {r.seconds:5.2f} s: {r.n_run / r.seconds:6.1f} trials/s")
            print(f"   stimulus cache: {cache.hits} hits, {cache.misses} builds")
        finally:
            renderer.release()

        print("2. one CSF trial at 16 cpd, by part (ms)")
        display = protocol.display.display()
        plan = [c for c in plan_conditions(protocol) if c.frequency_cpd == 16.0][0]
        full = StimulusFactory(protocol, display, viewport_px=(960, 1080), compact=False)
        compact = StimulusFactory(protocol, display, viewport_px=(160, 180), compact=True)
        s_full, s_compact = full.build(plan, 0.2), compact.build(plan, 0.2)
        t_full = _time(lambda: full.build(plan, 0.2), 3)
        t_compact = _time(lambda: compact.build(plan, 0.2), 10)
        print(f"   {'build, full plane (%d faces):' % s_full.test.n_faces:<41}{1e3 * t_full:7.1f}")
        print(f"   {'build, compact plane (%d faces):' % s_compact.test.n_faces:<41}{1e3 * t_compact:7.1f}")
        with Renderer.offscreen((1920, 1080)) as big, Renderer.offscreen((320, 180)) as small:
            # Each trial draws a new stimulus: the time includes uploading its meshes.
            for r, factory, name in ((big, full, "1920x1080, full plane"), (small, compact, "320x180, compact plane")):
                stims = [factory.build(plan, 0.2 + 1e-3 * k) for k in range(4)]
                r.draw_stimulus(stims[0])
                r.finish()
                start = time.perf_counter()
                for s in stims[1:]:
                    r.draw_stimulus(s)
                    r.finish()
                print(f"   draw {name + ' (new meshes):':<36}{1e3 * (time.perf_counter() - start) / 3:7.1f}")
        fd = os.open(data / "fsync.tsv", os.O_WRONLY | os.O_CREAT | os.O_APPEND)
        try:
            def row():
                os.write(fd, b"x" * 400 + b"\n")
                os.fsync(fd)
            print(f"   {'one TSV row, written and fsynced:':<41}{1e3 * _time(row, 50):7.2f}")
        finally:
            os.close(fd)

        print("3. panel: 5 simulated observers x 4 sessions x (CSF + masking), 2 processes")
        start = time.perf_counter()
        results = simulate_panel([CSF, MASKING], data_dir=data / "panel", participants=5, processes=2)
        seconds = time.perf_counter() - start
        trials = sum(r.n_run for r in results)
        print(f"   {len(results)} sessions, {trials} trials in {seconds:.1f} s: {trials / seconds:.0f} trials/s")


if __name__ == "__main__":
    main()
