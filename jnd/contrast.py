"""Local contrast between adjacent flat-shaded faces (paper §3.1, Eqs. 1-3).

A face lit by a white directional light has luminance ``L = max(l . n, 0)`` (Eq. 1), with ``n`` its
unit normal and ``l`` the unit direction *towards* the light.  The contrast of two adjacent faces is
their Michelson contrast (Eq. 2).  Where both faces are lit it equals Eq. (3),
``|cos(alpha) * tan(theta) * tan(phi / 2)|``, with ``(theta, alpha)`` the polar and azimuthal angles
of ``l`` in the frame whose z axis is ``n1 + n2`` and whose x axis is ``n1 - n2``, and ``phi`` the
angle between the normals (derivation in :func:`pair_contrast_eq3`).

When neither face is lit both luminances are 0 and Eq. (2) is 0/0; we define the contrast as 0
(two black faces cannot be told apart).
"""

from __future__ import annotations

import numpy as np


def luminance(normals, light) -> np.ndarray:
    """Eq. (1): ``max(l . n, 0)``.

    Parameters
    ----------
    normals : (..., 3) float64
        Unit face normals.
    light : (3,) or (..., 3) float64
        Unit direction towards the light (broadcast against ``normals``).
    """
    return np.maximum(np.sum(np.asarray(normals) * np.asarray(light), axis=-1), 0.0)


def michelson(l1, l2) -> np.ndarray:
    """``|L1 - L2| / (L1 + L2)``, and 0 where both luminances are 0."""
    l1 = np.asarray(l1, dtype=np.float64)
    l2 = np.asarray(l2, dtype=np.float64)
    total = l1 + l2
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.abs(l1 - l2) / total
    return np.where(total > 0, c, 0.0)


def pair_contrast(n1, n2, light) -> np.ndarray:
    """Eq. (2): Michelson contrast of two faces with unit normals ``n1``, ``n2`` ((..., 3)) under ``light``."""
    return michelson(luminance(n1, light), luminance(n2, light))


def pair_contrast_eq3(n1, n2, light) -> np.ndarray:
    """Eq. (3): ``|cos(alpha) tan(theta) tan(phi/2)|``, valid where both faces are lit.

    Derivation.  Let ``z = (n1 + n2)/|n1 + n2|``, ``x = (n1 - n2)/|n1 - n2|`` (orthogonal to ``z``
    because ``|n1| = |n2|``) and ``y = z x x``.  Then ``n1 = cos(phi/2) z + sin(phi/2) x`` and
    ``n2 = cos(phi/2) z - sin(phi/2) x``.  With ``l = (sin t cos a, sin t sin a, cos t)`` in that
    frame, ``l.n1 = cos t cos(phi/2) + sin t cos a sin(phi/2)`` and ``l.n2`` the same with a minus,
    so ``(L1 - L2) / (L1 + L2) = tan t cos a tan(phi/2)``.

    Coplanar faces (``n1 == n2``) have contrast 0.
    """
    n1 = np.asarray(n1, dtype=np.float64)
    n2 = np.asarray(n2, dtype=np.float64)
    light = np.broadcast_to(np.asarray(light, dtype=np.float64), np.broadcast_shapes(n1.shape, np.shape(light)))
    s = n1 + n2
    d = n1 - n2
    sn = np.linalg.norm(s, axis=-1)
    dn = np.linalg.norm(d, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = s / sn[..., None]
        x = d / dn[..., None]
        y = np.cross(z, x)
        lz = np.sum(light * z, axis=-1)
        lx = np.sum(light * x, axis=-1)
        ly = np.sum(light * y, axis=-1)
        theta = np.arctan2(np.hypot(lx, ly), lz)
        alpha = np.arctan2(ly, lx)
        phi = 2.0 * np.arctan2(dn, sn)  # angle between unit n1 and n2
        c = np.abs(np.cos(alpha) * np.tan(theta) * np.tan(phi / 2.0))
    return np.where(dn > 0, c, 0.0)
