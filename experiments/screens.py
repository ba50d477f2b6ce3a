"""Text screens (instructions, pause, end) drawn with Pillow into a linear-luminance image for ``Renderer.show_image``."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np


@lru_cache(maxsize=8)
def _font(size_px: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=size_px)


def text_image(text: str, frame_px: tuple[int, int], *, font_px: int = 36, luminance: float = 0.8,
               background: float = 0.0, margin_px: int = 40) -> np.ndarray:
    """``text`` (lines separated by ``\\n``), centred, as an ``(h, w)`` float32 image of linear luminance.

    Parameters
    ----------
    text : str
    frame_px : (int, int)
        Width and height of the frame; the image is at most this size.
    font_px : int
        Font size (Pillow's default FreeType font).
    luminance, background : float in [0, 1], linear luminance
        Of the glyphs and of the rest.
    """
    from PIL import Image, ImageDraw

    w, h = int(frame_px[0]), int(frame_px[1])
    font = _font(int(font_px))
    probe = ImageDraw.Draw(Image.new("L", (1, 1)))
    box = probe.multiline_textbbox((0, 0), text, font=font, spacing=font_px // 2, align="center")
    tw, th = math.ceil(box[2] - box[0]), math.ceil(box[3] - box[1])
    iw, ih = min(w, tw + 2 * margin_px), min(h, th + 2 * margin_px)
    img = Image.new("L", (max(iw, 1), max(ih, 1)), 0)
    ImageDraw.Draw(img).multiline_text(((iw - tw) / 2 - box[0], (ih - th) / 2 - box[1]), text, fill=255, font=font,
                                       spacing=font_px // 2, align="center")
    coverage = np.asarray(img, dtype=np.float32) / 255.0
    return (background + (luminance - background) * coverage).astype(np.float32)


def fill(template: str, names: dict[str, str]) -> str:
    """``template`` with ``{name}`` replaced by the key names (unknown fields left as they are)."""
    out = template
    for k, v in names.items():
        out = out.replace("{" + k + "}", v)
    return out
