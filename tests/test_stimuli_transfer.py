"""Display transfer in numpy: gamma, calibration files, quantisation and dithering arithmetic."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stimuli.transfer import (Calibration, GammaTransfer, bayer_matrix, bayer_thresholds, decode_codes,
                              encode_codes)


def _calibration_dict(**changes):
    codes = [0, 32, 64, 96, 128, 160, 192, 224, 255]
    d = {
        "schema_version": 1,
        "format": "jndlab-display-calibration",
        "display": "synthetic: gamma 2.4, black 0.5 cd/m2",
        "bits": 8,
        "codes": codes,
        "luminance_cd_m2": [0.5 + 200.0 * (c / 255) ** 2.4 for c in codes],
    }
    d.update(changes)
    return d


def test_gamma_encode_and_table():
    g = GammaTransfer(2.2)
    lum = np.linspace(0, 1, 11)
    assert np.allclose(g.encode(lum), lum ** (1 / 2.2))
    assert np.allclose(g.decode(g.encode(lum)), lum)
    t = g.luminance_table(8)
    assert t.shape == (256,) and t[0] == 0 and t[-1] == 1 and np.isclose(t[128], (128 / 255) ** 2.2)
    assert GammaTransfer(1.0).luminance_table(10).shape == (1024,)
    with pytest.raises(ValueError, match="gamma=0.0"):
        GammaTransfer(0.0)
    with pytest.raises(ValueError, match="bits=9"):
        g.luminance_table(9)


def test_bayer_matrix_is_the_standard_one():
    assert bayer_matrix(2).tolist() == [[0, 2], [3, 1]]
    m = bayer_matrix(8)
    assert sorted(m.ravel().tolist()) == list(range(64))
    assert m[0].tolist() == [0, 32, 8, 40, 2, 34, 10, 42]  # the classic 8x8 Bayer first row
    t = bayer_thresholds(8)
    assert t.min() == 0.5 / 64 and t.max() == 63.5 / 64
    with pytest.raises(ValueError, match="power of two"):
        bayer_matrix(6)


def test_quantisation_without_dither():
    g = GammaTransfer(2.2)
    lum = np.linspace(0, 1, 1001)
    codes = encode_codes(lum, g, bits=8)
    assert np.array_equal(codes, np.floor(255 * lum ** (1 / 2.2) + 0.5).astype(int))
    assert np.max(np.abs(codes / 255 - lum ** (1 / 2.2))) <= 0.5 / 255 + 1e-12
    lin = encode_codes(lum, GammaTransfer(1.0), bits=10)
    assert np.max(np.abs(lin / 1023 - lum)) <= 0.5 / 1023 + 1e-12


@pytest.mark.parametrize("transfer", [GammaTransfer(1.0), GammaTransfer(2.2), Calibration.from_dict(_calibration_dict())])
def test_dithered_mean_luminance_is_exact_over_a_tile(transfer):
    tile = bayer_thresholds(8)
    for lum in (0.5 + 0.3 / 255, 0.01234, 0.3, 0.987):
        codes = encode_codes(np.full((8, 8), lum), transfer, bits=8, threshold=tile)
        mean = decode_codes(codes, transfer, bits=8).mean()
        step = np.diff(transfer.luminance_table(8)).max()
        assert abs(mean - lum) <= step / 128 + 1e-12
        assert np.ptp(codes) <= 1  # only the two codes around the luminance


def test_calibration_from_json_interpolates_and_normalises_above_black():
    cal = Calibration.from_json(json.dumps(_calibration_dict()))
    t = cal.luminance_table()
    assert t.shape == (256,) and t[0] == 0.0 and t[-1] == 1.0 and np.all(np.diff(t) > 0)
    y = np.array(_calibration_dict()["luminance_cd_m2"])
    assert np.isclose(t[128], (y[4] - y[0]) / (y[-1] - y[0]))
    # Linear between measured codes: code 16 is half-way between codes 0 and 32.
    assert np.isclose(t[16], 0.5 * t[32])
    assert np.allclose(cal.decode(cal.encode(np.linspace(0, 1, 50))), np.linspace(0, 1, 50))
    assert cal.black_cd_m2 == 0.5 and np.isclose(cal.white_cd_m2, 200.5)
    assert Calibration.from_dict(cal.to_dict()).to_dict() == cal.to_dict()
    every_code = _calibration_dict(luminance_cd_m2=list(np.linspace(1.0, 100.0, 256)))
    del every_code["codes"]  # one value per code
    full = Calibration.from_dict(every_code)
    assert np.allclose(full.luminance_table(), np.linspace(0, 1, 256))
    with pytest.raises(ValueError, match="measured at 8 bits"):
        cal.luminance_table(10)


@pytest.mark.parametrize("changes, match", [
    ({"schema_version": 2}, "schema_version=2"),
    ({"format": "other"}, "format='other'"),
    ({"bits": 12}, "bits=12"),
    ({"colour": "red"}, "unknown field 'colour'"),
    ({"codes": [0, 64, 32, 255]}, "strictly increasing"),
    ({"codes": [1, 255], "luminance_cd_m2": [1.0, 2.0]}, "must start at 0 and end at 255"),
    ({"codes": [0, 255], "luminance_cd_m2": [1.0]}, "has 1 values for 2 codes"),
    ({"codes": [0, 128, 255], "luminance_cd_m2": [1.0, 1.0, 2.0]}, r"luminance_cd_m2\[1\]=1.0: must be strictly increasing"),
    ({"codes": [0, 255], "luminance_cd_m2": ["a", 2]}, "lists of numbers"),
    ({"codes": [0, 255], "luminance_cd_m2": [float("nan"), 2.0]}, "finite"),
])
def test_bad_calibration_files_name_the_field(changes, match):
    data = _calibration_dict(**changes)
    with pytest.raises(ValueError, match=match):
        Calibration.from_dict(data, source="cal.json")


def test_bad_calibration_json_and_missing_fields():
    with pytest.raises(ValueError, match="cal.json: not valid JSON"):
        Calibration.from_json("{", source="cal.json")
    d = _calibration_dict()
    del d["bits"]
    with pytest.raises(ValueError, match="missing field 'bits'"):
        Calibration.from_dict(d)
    d = _calibration_dict()
    del d["codes"]
    with pytest.raises(ValueError, match="needs one per code"):
        Calibration.from_dict(d)
