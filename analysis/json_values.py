"""Values for strict JSON: numpy scalars and arrays as Python ones, NaN and infinities as ``null``.

JSON has no NaN or infinity (``json.dumps(..., allow_nan=False)`` refuses them, and other readers
reject the ``NaN`` Python writes by default), so every JSON document the platform prints or writes
passes through :func:`strict_json` first.  The command line (``experiments.cli.common.print_json``)
and the ratings report both use it.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["strict_json"]


def strict_json(obj):
    """``obj`` with numpy values as Python ones, every non-finite float as None and every key as text.

    Parameters
    ----------
    obj : dict, list, tuple, numpy array or scalar, str, int, float, bool or None (nested)

    Raises
    ------
    TypeError
        For a value JSON cannot hold (a path, a set, an object), naming its type.

    Examples
    --------
    >>> strict_json({"a": float("nan"), 2: np.array([1.5, np.inf]), "n": np.int64(3)})
    {'a': None, '2': [1.5, None], 'n': 3}
    """
    if isinstance(obj, dict):
        return {k if isinstance(k, str) else str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict_json(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
