"""Renderer frame times on this machine's GL (Mesa llvmpipe here): the lab's 1920x1080 side-by-side CSF
stimulus, and a ~100k-face mesh (``../shared/meshes/horse.ply``, 96,966 faces) over the full frame.

A frame is the scene pass, the encode pass (gamma 2.2, dithered, 8 bits) and ``ctx.finish()``; meshes
are already uploaded (the renderer caches them), as in a session where each stimulus is drawn until
the observer answers.  Building a stimulus and its first upload are timed separately.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
MESHES = Path(os.environ.get("JNDLAB_MESHES", HERE.parent.parent / "shared" / "meshes"))
FRAMES = 10


def _frame_times(draw, finish, frames: int = FRAMES) -> np.ndarray:
    draw()
    finish()  # warm-up: shader variants, uploads
    times = []
    for _ in range(frames):
        start = time.perf_counter()
        draw()
        finish()
        times.append(time.perf_counter() - start)
    return np.asarray(times)


def _report(label: str, times: np.ndarray) -> None:
    print(f"{label:<58} median {np.median(times) * 1e3:7.1f} ms   min {times.min() * 1e3:7.1f} ms"
          f"   ({1.0 / np.median(times):5.1f} fps)", flush=True)


def main() -> None:
    import moderngl

    from jnd.display import Camera
    from jnd.mesh import load_mesh
    from stimuli.csf import csf_stimulus
    from stimuli.render import Renderer

    ctx = moderngl.create_standalone_context(backend="egl")
    print(f"GL: {ctx.info['GL_RENDERER']} ({ctx.info['GL_VERSION']}), {os.cpu_count()} CPU cores", flush=True)
    renderer = Renderer(ctx, (1920, 1080))  # gamma 2.2, dithering, 8 bits: the lab configuration
    for frequency in (2.0, 16.0):
        start = time.perf_counter()
        stimulus = csf_stimulus(frequency, 0.05)
        build_s = time.perf_counter() - start
        start = time.perf_counter()
        renderer.draw_stimulus(stimulus)
        renderer.finish()
        first_s = time.perf_counter() - start
        faces = 2 * stimulus.test.n_faces
        print(f"CSF stimulus {frequency:g} cpd: {faces:,} faces in the pair; build {build_s * 1e3:.0f} ms, "
              f"first frame (upload) {first_s * 1e3:.0f} ms", flush=True)
        _report(f"  1920x1080 side-by-side CSF {frequency:g} cpd, frame", _frame_times(
            lambda: renderer.draw_stimulus(stimulus), renderer.finish))
    start = time.perf_counter()
    lum = renderer.read_luminance()
    codes = renderer.read_codes()
    print(f"  read-back of the full frame (float luminance + codes): {(time.perf_counter() - start) * 1e3:.0f} ms "
          f"({lum.shape[1]}x{lum.shape[0]}, {int(codes.max())} max code)", flush=True)

    horse_path = MESHES / "horse.ply"
    if not horse_path.is_file():
        print(f"{horse_path}: missing, skipping the 100k-face mesh")
    else:
        horse = load_mesh(horse_path)
        camera = Camera.framing(horse.bounds(), viewport_px=(1920, 1080))
        _report(f"horse.ply ({horse.n_faces:,} faces) 1920x1080, frame",
                _frame_times(lambda: renderer.draw(horse, camera, "front"), renderer.finish))
        with Renderer(ctx, (1920, 1080), samples=4) as msaa:
            _report(f"horse.ply ({horse.n_faces:,} faces) 1920x1080, 4x MSAA, frame",
                    _frame_times(lambda: msaa.draw(horse, camera, "front"), msaa.finish))
    renderer.release()
    ctx.release()


if __name__ == "__main__":
    main()
