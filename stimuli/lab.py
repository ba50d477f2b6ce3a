"""The paper's laboratory set-up (§3.3) and the camera every stimulus is seen through.

- Display: the Asus 23-inch 1920x1080 screen seen from 1 m (:data:`LAB_DISPLAY`).
- CSF frequencies: 1.12, 2, 2.83, 4, 5.66, 8, 11.30 and 16 cpd (Modelfest).
- Mask contrasts: 7 values log-spaced from 0.6 to 4 times the CSF threshold at the masking
  stimulus' frequency (:func:`paper_mask_contrasts`).

The stimulus camera (:func:`stimulus_camera`) is the choice the paper leaves open about perspective.
We put the centre of projection at the observer's eye: model units are centimetres, the camera sits
``viewing_distance_cm`` in front of the stimulus (which is centred on the model origin), and the
vertical field of view is the angle the screen's height subtends at the eye,
``2 * atan(screen_height_cm / 2 / viewing_distance_cm)`` (16.3 deg for the paper's set-up; for a
smaller viewport, the angle its physical height subtends).  A
stimulus then has on screen the size it would have as a real object at the screen's distance, and
its perspective is the one the observer would see.  Each stimulus is drawn in half of the screen
(reference on the left, test on the right), with the camera's axis through the centre of that half.
"""

from __future__ import annotations

import numpy as np

import checks
from jnd.display import LAB_VIEWING_DISTANCE_CM, Camera, Display
from jnd.perception import CSF

#: The paper's lab display: 23-inch 1920x1080 screen, observer at 1 m (§3.3).
LAB_DISPLAY = Display(viewing_distance_cm=LAB_VIEWING_DISTANCE_CM)

#: The 8 frequencies of the CSF experiment, cycles per degree (§3.3.1).
PAPER_CSF_FREQUENCIES_CPD: tuple[float, ...] = (1.12, 2.0, 2.83, 4.0, 5.66, 8.0, 11.30, 16.0)

#: Frequency of the masking stimulus' face pairs, cycles per degree ("about 2 cpd", §3.3.2).
PAPER_MASKING_FREQUENCY_CPD = 2.0

#: Range of the 7 mask contrasts, in multiples of the CSF threshold (§3.3.2).
PAPER_MASK_RANGE = (0.6, 4.0)
PAPER_N_MASK_CONTRASTS = 7


def paper_mask_contrasts(frequency_cpd: float = PAPER_MASKING_FREQUENCY_CPD, *, csf: CSF | None = None) -> np.ndarray:
    """The 7 mask contrasts of §3.3.2: ``geomspace(0.6, 4, 7) / csf(frequency_cpd)`` ((7,) float64, Michelson).

    Parameters
    ----------
    frequency_cpd : float, cycles per degree
        Frequency of the masking stimulus.
    csf : jnd.perception.CSF, optional
        Default: the paper's fit (Eq. 6), whose threshold at 2 cpd is 0.0212.
    """
    checks.number("frequency_cpd", frequency_cpd, lo=0, lo_open=True, text=False)
    csf = CSF() if csf is None else csf
    lo, hi = PAPER_MASK_RANGE
    return np.geomspace(lo, hi, PAPER_N_MASK_CONTRASTS) / float(csf(frequency_cpd))


def half_viewport_px(display: Display) -> tuple[int, int]:
    """Viewport of one of the two side-by-side stimuli: half the screen's width, its full height."""
    w, h = display.resolution_px
    if w % 2:
        raise ValueError(f"display.resolution_px={display.resolution_px!r}: the width must be even to split it in two halves")
    return (w // 2, h)


def stimulus_camera(display: Display = LAB_DISPLAY, *, viewport_px: tuple[int, int] | None = None) -> Camera:
    """The camera at the observer's eye (module docstring), looking at the model origin along ``-z``.

    Parameters
    ----------
    display : jnd.display.Display
        Screen and observer distance; the camera distance is ``display.viewing_distance_cm``
        (model units are cm).
    viewport_px : (int, int), optional
        Default: half the screen (:func:`half_viewport_px`).  The vertical field of view is the
        angle the viewport's physical height (``viewport_px[1] / display.pixels_per_cm``) subtends
        at the eye, so the focal length is ``viewing_distance_cm * pixels_per_cm`` pixels whatever
        the viewport: one centimetre at the screen's distance spans one centimetre of screen.

    Returns
    -------
    jnd.display.Camera
        Its basis is the model's: camera-space and model-space directions coincide.
    """
    if viewport_px is None:
        viewport_px = half_viewport_px(display)
    height_cm = viewport_px[1] / display.pixels_per_cm
    d = display.viewing_distance_cm
    fov_deg = float(np.rad2deg(2.0 * np.arctan(height_cm / 2.0 / d)))
    return Camera(
        position=(0.0, 0.0, d),
        target=(0.0, 0.0, 0.0),
        up=(0.0, 1.0, 0.0),
        fov_deg=fov_deg,
        viewport_px=tuple(viewport_px),
        near=d * 0.5,
        far=d * 2.0,
    )
