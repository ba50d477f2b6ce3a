"""The kernel's compiled perceptual formulas give the numbers of jnd.perception's, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from jnd import kernel, perception
from jnd._numba import numba

# Eq. (7) compiled as jnd.perception writes it (the kernel compiled it so before it skipped x**s at s = 1).
_masking_of_power = numba.njit(perception.masking_of_power)


@numba.njit
def _masking_as_written(c_norm, k1, k2, s, b):
    return _masking_of_power((k2 * c_norm) ** s, k1, b)


@pytest.mark.parametrize("s", [1.0, 0.8, 1.3])
def test_masking_equals_eq7_bit_for_bit(s):
    rng = np.random.default_rng(7)
    # CSF-normalised contrasts over the masking experiment's range and beyond (0 to 40), the paper's k1, k2, b
    # and random ones around them.
    c = np.concatenate([[0.0, 1e-300, 1.0], rng.uniform(0, 40, 2000), 10 ** rng.uniform(-8, 2, 2000)])
    for k1, k2, b in [(0.0078, 88.29, 4.207), *zip(rng.uniform(1e-3, 0.1, 20), rng.uniform(10, 400, 20),
                                                     rng.uniform(1.5, 6, 20))]:
        got = np.array([kernel._masking(x, k1, k2, s, b) for x in c])
        want = np.array([_masking_as_written(x, k1, k2, s, b) for x in c])
        assert np.array_equal(got, want)
        np.testing.assert_array_equal(got, perception.masking_formula(c, k1, k2, s, b))
