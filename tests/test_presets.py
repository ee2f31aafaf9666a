"""Presets are data with provenance; unit draws stay inside the datasheet tolerances."""

import math

import numpy as np
import pytest

from sim_core.edge import DEG, sensor_from_edge
from sim_core.environment import STANDARD_GRAVITY_M_S2 as G0
from sim_core.presets import load_preset, preset_names


def test_catalogue():
    assert {"mpu6050", "ideal"} <= set(preset_names())
    with pytest.raises(KeyError, match="unknown preset 'nope'"):
        load_preset("nope")


def test_mpu6050_typical_values_come_from_datasheet():
    p = load_preset("mpu6050")
    m = p.imu_model()
    # PS-MPU-6000A 6.1: 0.005 deg/s/rtHz; 6.2: 400 ug/rtHz
    assert m.gyro_noise.density_rad_s_rthz == pytest.approx((0.005 * DEG,) * 3)
    assert m.accel_noise.density_m_s2_rthz == pytest.approx((400e-6 * G0,) * 3)
    assert "gyro.noise_density_dps_rthz" in p.provenance
    for sensor, fields in p.tolerances.items():
        for name, tol in fields.items():
            assert tol.get("source"), f"{sensor}.{name} has no source"


def test_ideal_preset_has_no_errors():
    m = load_preset("ideal").imu_model()
    assert m.gyro_noise.params.is_zero and m.accel_noise.params.is_zero
    assert m.gyro.bias_rad_s == (0.0, 0.0, 0.0)


def test_hundred_units_within_tolerance_and_reproducible():
    p = load_preset("mpu6050")
    biases = np.array([p.imu_model(unit_seed=s).gyro.bias_rad_s for s in range(100)]) / DEG
    zg = np.array([p.imu_model(unit_seed=s).accel.bias_m_s2 for s in range(100)]) / G0 * 1000
    assert np.all(np.abs(biases) <= 20.0)  # ZRO +/-20 deg/s
    assert np.all(np.abs(zg[:, :2]) <= 50.0) and np.all(np.abs(zg[:, 2]) <= 80.0)
    # limit read as 3 sigma: sample std of 300 draws near 20/3
    assert np.std(biases) == pytest.approx(20 / 3, rel=0.2)
    assert len({tuple(b) for b in biases}) == 100  # distinct units
    assert p.imu_model(unit_seed=7) == p.imu_model(unit_seed=7)


def test_overrides_replace_fields_and_white_noise_names_swap():
    p = load_preset("mpu6050")
    m = p.imu_model(overrides={"gyro": {"arw_deg_rth": [0.6, 0.6, 0.6]}})
    # deg/sqrt(h) -> rad/sqrt(s): / 60
    assert m.gyro_noise.arw_rad_rts[0] == pytest.approx(0.6 * DEG / 60)
    assert m.gyro_noise.density_rad_s_rthz == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="gyro.bias_degps is not a gyro error term"):
        p.imu_model(overrides={"gyro": {"bias_degps": [1, 2, 3]}})
    with pytest.raises(ValueError, match="unknown sections"):
        p.imu_model(overrides={"magnetometer": {}})


def test_edge_conversions():
    err, noise = sensor_from_edge("gyro", {"bias_dps": [1, 0, 0], "rrw_deg_h_rth": [3600 * 60, 0, 0],
                                           "bias_instability_deg_h": [3600, 0, 0]})
    assert err.bias_rad_s[0] == pytest.approx(DEG)
    assert noise.rrw_rad_s_rts[0] == pytest.approx(DEG)  # 1 deg/s/sqrt(s)
    assert noise.bias_instability_rad_s[0] == pytest.approx(DEG)
    err, noise = sensor_from_edge("accel", {"vrw_m_s_rth": [60, 60, 60], "bias_mg": [1000, 0, 0]})
    assert noise.vrw_m_s_rts[0] == pytest.approx(1.0)
    assert err.bias_m_s2[0] == pytest.approx(G0)
    with pytest.raises(ValueError, match=r"gyro.bias_dps\[1\] must be a finite number"):
        sensor_from_edge("gyro", {"bias_dps": [1, math.nan, 0]})
    with pytest.raises(ValueError, match="list of 3"):
        sensor_from_edge("gyro", {"bias_dps": [1, 0]})


def test_other_chip_presets_name_their_chip_and_mark_unverified_figures():
    from sim_core.chip.spec import chip_spec

    for name in ("icm42688p", "bmi160", "lsm6dso"):
        p = load_preset(name)
        assert chip_spec(p.chip).name == name
        p.imu_model(unit_seed=1)
    # ICM-42688-P figures are primary ([P]); BMI160 / LSM6DSO ones are [U] in the figures' sources
    assert load_preset("icm42688p").unverified == ()
    assert "gyro.noise_density_dps_rthz" in load_preset("bmi160").unverified
    assert load_preset("icm42688p").imu_model().gyro_noise.density_rad_s_rthz[0] == pytest.approx(
        0.0028 * DEG)
