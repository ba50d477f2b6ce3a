"""The glfw window path renders what the offscreen path renders (under Xvfb, started by the fixture).

The window runs in a subprocess: on Mesa an EGL context created earlier in the same process (the
session's ``gl_context``) makes ``glXMakeCurrent`` fail, and an X error would abort pytest itself.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from stimuli.csf import csf_stimulus
from stimuli.masking import masking_stimulus
from stimuli.render import Renderer

pytestmark = pytest.mark.window

WINDOW_SCRIPT = textwrap.dedent(
    """
    import json, subprocess, sys, time
    import numpy as np
    from stimuli.csf import csf_stimulus
    from stimuli.masking import masking_stimulus
    from stimuli.render import Renderer
    from stimuli.window import Window

    out = sys.argv[1]
    report = {}
    with Window(fullscreen=True, title="jndlab test") as window:
        report["size"] = list(window.framebuffer_size_px)
        report["bits"] = window.bits_per_channel
        report["refresh_rate_hz"] = window.refresh_rate_hz
        renderer = Renderer(window)
        frames = {}
        for name, stimulus in (("csf", csf_stimulus(4.0, 0.05)), ("masking", masking_stimulus(0.03, 0.02))):
            renderer.draw_stimulus(stimulus)
            frames[name] = renderer.read_codes()
            shown = window.swap()
        renderer.show_uniform(0.5)
        frames["uniform"] = renderer.read_codes()
        window.swap()
        np.savez(out, **frames)
        # A key press reaches poll_events, stamped on the swap clock.
        window.poll_events()
        subprocess.run(["xdotool", "key", "y"], check=True)
        events, deadline = [], time.monotonic() + 5.0
        while not any(e.action == "press" for e in events) and time.monotonic() < deadline:
            events += window.wait_events(0.05)
        report["events"] = [[e.key, e.action, e.time_s - shown] for e in events]
        renderer.release()
    print(json.dumps(report))
    """
)


def test_window_renders_the_offscreen_image(xvfb_display, gl_context, tmp_path):
    assert shutil.which("xdotool"), "xdotool is needed to send a key to the window"
    out = tmp_path / "frames.npz"
    env = dict(os.environ, DISPLAY=xvfb_display)
    proc = subprocess.run([sys.executable, "-c", WINDOW_SCRIPT, str(out)], env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    import json

    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["size"] == [1920, 1080] and report["bits"] == 8
    assert report["refresh_rate_hz"] >= 0  # Xvfb reports 0: nothing relies on vsync
    frames = np.load(out)
    with Renderer(gl_context, (1920, 1080)) as offscreen:
        for name, stimulus in (("csf", csf_stimulus(4.0, 0.05)), ("masking", masking_stimulus(0.03, 0.02))):
            offscreen.draw_stimulus(stimulus)
            expected = offscreen.read_codes().astype(int)
            got = frames[name].astype(int)
            assert got.shape == expected.shape
            assert np.max(np.abs(got - expected)) <= 1  # the acceptance bar: within 1/255
            assert np.array_equal(got, expected)  # in fact identical (same llvmpipe, same dither phase)
        offscreen.show_uniform(0.5)
        assert np.array_equal(frames["uniform"], offscreen.read_codes())
    presses = [e for e in report["events"] if e[1] == "press"]
    assert presses and presses[0][0] == "y" and presses[0][2] >= 0.0


def test_window_without_a_display_fails_with_a_clear_message(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    script = "from stimuli.window import Window\nWindow((64, 64))\n"
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert "glfw.init() failed" in proc.stderr and "X display" in proc.stderr


TEN_BIT_SCRIPT = textwrap.dedent(
    """
    import sys
    import numpy as np
    from stimuli.csf import csf_stimulus
    from stimuli.render import Renderer
    from stimuli.window import Window

    with Window((1920, 1080), bits_per_channel=10) as window:
        assert window.bits_per_channel == 10, window.ctx.screen.bits
        renderer = Renderer(window)
        assert renderer.output_bits == 10
        renderer.draw_stimulus(csf_stimulus(2.0, 0.01))
        np.save(sys.argv[1], renderer.read_codes())
        window.swap()
        renderer.release()
    """
)


def test_ten_bit_window_renders_the_offscreen_ten_bit_image(xvfb_display_10bit, gl_context, tmp_path):
    out = tmp_path / "codes10.npy"
    env = dict(os.environ, DISPLAY=xvfb_display_10bit)
    proc = subprocess.run([sys.executable, "-c", TEN_BIT_SCRIPT, str(out)], env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = np.load(out).astype(int)
    with Renderer(gl_context, (1920, 1080), output_bits=10) as offscreen:
        offscreen.draw_stimulus(csf_stimulus(2.0, 0.01))
        expected = offscreen.read_codes().astype(int)
    assert got.max() > 255  # 10-bit codes
    assert np.max(np.abs(got - expected)) <= 1
    assert np.mean(got != expected) < 1e-3
