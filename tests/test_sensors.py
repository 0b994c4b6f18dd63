"""Sensor models: the HDL-64E's two laser blocks, the mean vertical resolution, the scene.yaml round trip."""

import numpy as np
import pytest

from fact.errors import FactError
from fact.sensors import HDL32E, HDL64E, SensorModel


def test_hdl64_has_two_blocks_of_32_lasers():
    el = np.rad2deg(HDL64E.elevations())
    assert len(el) == 64 and (np.diff(el) > 0).all()
    np.testing.assert_allclose(np.diff(el[:32]), (24.8 - 8.83) / 31)  # lower block ~1/2 deg
    np.testing.assert_allclose(np.diff(el[32:]), (8.33 + 2.0) / 31)  # upper block ~1/3 deg
    assert el[0] == pytest.approx(-24.8) and el[-1] == pytest.approx(2.0)
    assert np.rad2deg(HDL64E.vertical_resolution_rad) == pytest.approx(26.8 / 63)  # alpha: the mean spacing


def test_even_sensor_and_round_trip():
    np.testing.assert_allclose(np.diff(HDL32E.elevations()), HDL32E.vertical_resolution_rad)
    for s in (HDL32E, HDL64E):
        d = s.to_dict()
        assert SensorModel.from_dict(d) == s
    assert "blocks" not in HDL32E.to_dict()  # an even sensor's scene.yaml reads as before


def test_bad_blocks_are_refused():
    with pytest.raises(FactError, match="blocks hold 3 beams"):
        SensorModel("x", beams=4, elevation_min_rad=-0.1, elevation_max_rad=0.1, blocks=((3, -0.1, 0.1),))
    with pytest.raises(FactError, match="do not span"):
        SensorModel("x", beams=4, elevation_min_rad=-0.1, elevation_max_rad=0.1, blocks=((4, -0.2, 0.1),))
