import numpy as np
import pytest

from sim_core.temperature import (
    ConstantTemperature,
    LinearRampTemperature,
    TableTemperature,
    WarmupTemperature,
)

T = np.array([0.0, 10.0, 100.0, 1000.0])


def test_profiles():
    np.testing.assert_allclose(ConstantTemperature(temp_degc=30).at(T), 30)
    np.testing.assert_allclose(LinearRampTemperature(start_degc=20, rate_degc_s=0.1, end_degc=40).at(T),
                               [20, 21, 30, 40])
    w = WarmupTemperature(ambient_degc=25, rise_degc=10, tau_s=100).at(T)
    # T_amb + dT (1 - exp(-t / tau)): one time constant reaches 63.2 % of the rise
    assert w[0] == 25 and w[2] == pytest.approx(25 + 10 * (1 - np.exp(-1)))
    np.testing.assert_allclose(TableTemperature(times_s=(0, 100), temps_degc=(20, 30)).at(T),
                               [20, 21, 30, 30])


def test_bad_profiles():
    with pytest.raises(ValueError, match="tau_s"):
        WarmupTemperature(ambient_degc=25, rise_degc=10, tau_s=0)
    with pytest.raises(ValueError, match="strictly increasing"):
        TableTemperature(times_s=(0, 0), temps_degc=(20, 30))
    with pytest.raises(ValueError, match="temp_degc"):
        ConstantTemperature(temp_degc=float("nan"))
