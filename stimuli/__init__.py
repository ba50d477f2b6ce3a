"""Stimulus geometry (plain numpy) and the moderngl flat-shading renderer.

- :mod:`stimuli.lab`: the paper's set-up (display at 1 m, frequencies, mask contrasts) and the
  stimulus camera.
- :mod:`stimuli.csf`, :mod:`stimuli.masking`: the two stimuli of §3.3 (geometry + metadata).
- :mod:`stimuli.geometry`: lattice, icosphere, face pairs, contrast and frequency helpers.
- :mod:`stimuli.transfer`: gamma / calibration transfer, quantisation and dithering (numpy).
- :mod:`stimuli.render`: the :class:`Renderer` (moderngl; offscreen or in a window).
- :mod:`stimuli.window`: the glfw :class:`Window`.

Importing :mod:`stimuli` does not import moderngl or glfw; ``stimuli.Renderer`` and
``stimuli.Window`` load them on first use.
"""

from .csf import CSFStimulus, csf_stimulus
from .lab import LAB_DISPLAY, PAPER_CSF_FREQUENCIES_CPD, paper_mask_contrasts, stimulus_camera
from .masking import MaskingStimulus, masking_stimulus
from .transfer import Calibration, GammaTransfer

__all__ = [
    "CSFStimulus", "csf_stimulus", "MaskingStimulus", "masking_stimulus",
    "LAB_DISPLAY", "PAPER_CSF_FREQUENCIES_CPD", "paper_mask_contrasts", "stimulus_camera",
    "Calibration", "GammaTransfer", "Renderer", "Window",
]


def __getattr__(name: str):
    if name == "Renderer":
        from .render import Renderer

        return Renderer
    if name == "Window":
        from .window import Window

        return Window
    raise AttributeError(f"module 'stimuli' has no attribute {name!r}")
