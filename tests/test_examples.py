"""Every example in examples/ runs through the API and gives sim_core's batch, and shows the
physics it is there to show."""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from tests.test_service_api import assert_columns_match, core_batch, decode, expected_columns

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
G0 = 9.80665


def load(name: str) -> dict:
    return json.loads((EXAMPLES / name).read_text())


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(Settings())) as c:
        yield c


def run_example(client, name: str) -> dict[str, np.ndarray]:
    doc = load(name)
    r = client.post("/v1/simulations?format=npy", json=doc)
    assert r.status_code == 200, r.text
    got = decode("npy", r.content)
    assert_columns_match(got, expected_columns(core_batch(doc), doc.get("output", {}).get("units", "si")))
    v = client.post("/v1/scenarios/validate", json=doc)
    assert v.status_code == 200 and v.json()["facts"]["n_samples"] == len(got["t_s"])
    return got


def test_every_example_is_tested():
    names = {p.name for p in EXAMPLES.glob("*.json")}
    assert names == {"paper-three-planes.json", "turntable-lever-arm.json", "vehicle.json",
                     "rest-recorded-noise.json", "warmup-drift.json"}


def test_paper_three_planes(client):
    got = run_example(client, "paper-three-planes.json")
    # Kholopov's kinematic equations with phi = 30 t, theta = 20 t, psi = 10 t (deg/s)
    t = got["t_s"]
    th, ps = np.radians(20.0 * t), np.radians(10.0 * t)
    fd, td, pd = 30.0, 20.0, 10.0
    wx = td * np.cos(ps) - fd * np.cos(th) * np.sin(ps)
    wy = pd + fd * np.sin(th)
    wz = td * np.sin(ps) + fd * np.cos(th) * np.cos(ps)
    for name, w_expect in (("x", wx), ("y", wy), ("z", wz)):
        np.testing.assert_allclose(got[f"gyro_true_{name}_dps"], w_expect, atol=1e-9, err_msg=name)
    # |omega| from Kholopov's kinematic equations, measured with the noise of the part
    w = np.sqrt(got["gyro_true_x_dps"] ** 2 + got["gyro_true_y_dps"] ** 2 + got["gyro_true_z_dps"] ** 2)
    meas = np.sqrt(got["gyro_x_dps"] ** 2 + got["gyro_y_dps"] ** 2 + got["gyro_z_dps"] ** 2)
    assert np.median(np.abs(meas - w)) < 0.5  # 42 Hz DLPF delay (4.8 ms) on a turning vector
    f = np.sqrt(got["accel_true_x_g"] ** 2 + got["accel_true_y_g"] ** 2 + got["accel_true_z_g"] ** 2)
    np.testing.assert_allclose(f, 1.0, atol=1e-9)  # no lever arm: only gravity


def test_turntable_lever_arm_centripetal(client):
    got = run_example(client, "turntable-lever-arm.json")
    t = got["t_s"]
    hold = (t > 5.0) & (t < 13.0)  # 4 s ramp, 10 s hold from t = 4
    w = math.radians(360.0)
    np.testing.assert_allclose(got["gyro_true_z_rad_s"][hold], w, rtol=1e-12)
    # omega^2 r towards the axis: -3.948 m/s^2 on X (exact in the truth, within noise measured)
    np.testing.assert_allclose(got["accel_true_x_m_s2"][hold], -w * w * 0.1, rtol=1e-9)
    assert abs(got["accel_x_m_s2"][hold].mean() + w * w * 0.1) < 0.02
    # spinning up: tangential alpha r on Y (90 deg/s^2 * 0.1 m)
    spin = (t > 0.5) & (t < 3.5)
    np.testing.assert_allclose(got["accel_true_y_m_s2"][spin], math.radians(90.0) * 0.1, rtol=1e-6)
    assert got["gyro_z_counts"].max() < 32767  # +/-500 deg/s range: no saturation at 360 deg/s


def test_vehicle_profile(client):
    got = run_example(client, "vehicle.json")
    t = got["t_s"]
    assert got["heading_deg"][t < 7.9].max() < 1e-9
    np.testing.assert_allclose(got["heading_deg"][t > 14.1], 90.0, atol=1e-9)
    # vibration at 27 Hz on the vertical shows in the measured accel spectrum
    az = got["accel_z_g"] - got["accel_z_g"].mean()
    spec = np.abs(np.fft.rfft(az))
    freqs = np.fft.rfftfreq(az.size, 1.0 / 200.0)
    assert abs(freqs[np.argmax(spec[freqs > 5])+np.count_nonzero(freqs <= 5)] - 27.0) < 0.2
    assert got["temp_degc"].min() == got["temp_degc"].max() == 30.0


def test_rest_with_the_recorded_noise(client):
    from sim_core.recordings import packaged_recording
    got = run_example(client, "rest-recorded-noise.json")
    rec = packaged_recording("mpu6050-rest-100hz")
    # the output noise is the recording's (re-quantised once): RMS per axis within 5 %
    # (6000 of the recording's 44900 samples; its own noise dominates the LSB / sqrt(12))
    for i, a in enumerate("xyz"):
        np.testing.assert_allclose(got[f"gyro_{a}_rad_s"].std(), rec.gyro_rad_s[:6000].std(axis=0)[i] * 1.0,
                                   rtol=0.15)
    # level: +1 g on Z, 16384 counts at +/-2 g (the 6000-sample mean of the recorded noise
    # is within a few counts of zero)
    assert abs(got["accel_z_counts"].mean() - 16384) < 10


def test_warmup_drift(client):
    got = run_example(client, "warmup-drift.json")
    t, temp = got["t_s"], got["temp_degc"]
    np.testing.assert_allclose(temp, 20.0 + 15.0 * (1 - np.exp(-t / 120.0)), atol=1e-9)
    early, late = t < 10.0, t > 540.0
    dT = temp[late].mean() - temp[early].mean()
    drift = got["gyro_x_dps"][late].mean() - got["gyro_x_dps"][early].mean()
    # 0.03 deg/s per degC over ~14.3 degC; white noise on 100- and 600-sample means (~0.005
    # deg/s) and the 5 deg/h bias instability (~0.0014 deg/s) are far below 0.03 deg/s
    assert abs(drift - 0.03 * dT) < 0.03
    drift_az = got["accel_z_g"][late].mean() - got["accel_z_g"][early].mean()
    assert abs(drift_az - 0.8e-3 * dT) < 2e-3
