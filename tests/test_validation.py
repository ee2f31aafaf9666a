"""The simulator against a real MPU-6050: Allan curves of simulated rest records vs the recording.

The recording (``mpu6050-rest-100hz``, 449 s at 100 Hz, DLPF_CFG 0, SMPLRT_DIV 79, +/-250
deg/s, +/-2 g) is compared with simulations of the same scenario: the sensor at rest, the
recording's chip settings through the MPU-6050 chain, records as long as the recording.

Why several simulated records and not one: a 449 s record's own Allan deviation scatters
by ``1 / sqrt(2 edf)``, about 10 % at tau = 10 s (edf 46) and 20 % at 28 s (edf 13). Two
independent 449 s records of the *same* process therefore differ by more than 20 % at some
tau of 0.1-30 s on some of the six axes most of the time: with the calibrated preset, 96
simulated runs each compared alone pass on all six axes 7 % of the time. A test of one run
would test the dice. The mean Allan variance of 12 independent 449 s runs is the curve a
449 s record of the model has on average (finite-length effects included, as in the
recording), with the simulation's scatter divided by 3.5; what is left is the recording's
own scatter and the model's error, which is what the 20 % bound judges. (Resampling those
96 runs: 12 runs pass on all six axes 86 % of the time, the gyro x axis being the limit: the
recording dips 17 % below its own white-noise line at 9-14 s, and no sum of non-negative
noise terms can dip.) Cost: ~1.1 s per run on an idle core, 15 runs in this file.
"""

from __future__ import annotations

import importlib.util
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from sim_core.allan import overlapping_adev
from sim_core.characterise import AXES, simulated_rest_allan
from sim_core.chip.chain import Mpu6050Chain, Mpu6050Settings
from sim_core.presets import load_preset
from sim_core.recordings import packaged_raw

ROOT = Path(__file__).resolve().parents[1]
#: The recording's chip settings (dataset README).
SETTINGS = Mpu6050Settings(dlpf_cfg=0, smplrt_div=79, fs_sel=0, afs_sel=0)
FS_HZ = 100.0
#: The issue's band: every tau of the default Allan grid from 0.1 s to 30 s.
TAU_MIN_S, TAU_MAX_S = 0.1, 30.0
BOUND = 0.20
N_RUNS_MEASURED = 12
N_RUNS_DATASHEET = 3  # reported, not asserted: 3 runs are enough to read a 15-120 % distance


def _recording() -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """taus (M,), recorded gyro ADEV (M, 3) rad/s, accel ADEV (M, 3) m/s^2, duration s."""
    raw = packaged_raw("mpu6050-rest-100hz")
    chain = Mpu6050Chain(settings=SETTINGS)
    gyro = raw.data[:, 3:] / chain.gyro_lsb_per_rad_s
    accel = raw.data[:, :3] / chain.accel_lsb_per_m_s2
    grid = overlapping_adev(gyro, FS_HZ).tau_s
    taus = grid[(grid >= TAU_MIN_S - 1e-9) & (grid <= TAU_MAX_S + 1e-9)]
    g = overlapping_adev(gyro, FS_HZ, taus_s=taus)
    a = overlapping_adev(accel, FS_HZ, taus_s=taus)
    return g.tau_s, g.adev, a.adev, raw.data.shape[0] / FS_HZ


def _deviation(preset: str, n_runs: int) -> dict[str, list[float]]:
    """Max over taus of |sim / recording - 1| per axis, for gyro and accel."""
    taus, rec_g, rec_a, duration = _recording()
    assert 449.0 <= duration < 450.0  # 44,930 samples
    sim = simulated_rest_allan(load_preset(preset).imu_model(), Mpu6050Chain(settings=SETTINGS),
                               duration_s=duration, seeds=tuple(range(n_runs)), taus_s=taus)
    np.testing.assert_allclose(sim.tau_s, taus)
    return {
        "gyro": np.max(np.abs(sim.gyro_adev_rad_s / rec_g - 1.0), axis=0).tolist(),
        "accel": np.max(np.abs(sim.accel_adev_m_s2 / rec_a - 1.0), axis=0).tolist(),
    }


def _show(preset: str, dev: dict[str, list[float]]) -> str:
    return f"{preset}: max |sim/rec - 1| over {TAU_MIN_S}-{TAU_MAX_S} s: " + ", ".join(
        f"{s} {a} {100 * v:.1f} %" for s in ("gyro", "accel") for a, v in zip(AXES, dev[s], strict=True))


@pytest.mark.slow  # ~18 s: many realisations of a 449 s recording's Allan curve
def test_measured_preset_reproduces_the_recording(record_property: Callable[[str, object], None]) -> None:
    dev = _deviation("mpu6050-measured", N_RUNS_MEASURED)
    record_property("deviation_mpu6050_measured", json.dumps(dev))
    print(_show("mpu6050-measured", dev))
    for sensor in ("gyro", "accel"):
        for axis, v in zip(AXES, dev[sensor], strict=True):
            assert v <= BOUND, f"{sensor} {axis}: {100 * v:.1f} % > {100 * BOUND:.0f} %"


@pytest.mark.slow  # ~5 s
def test_datasheet_preset_distance_is_reported(record_property: Callable[[str, object], None]) -> None:
    # Not asserted: how far the datasheet's typical part is from this real one. Expected
    # direction (docs/validation.md): gyro a little below (0.005 deg/s/sqrt(Hz) vs a mean
    # of 0.0054 measured), accel well above (400 ug/sqrt(Hz) vs 190-290).
    dev = _deviation("mpu6050", N_RUNS_DATASHEET)
    record_property("deviation_mpu6050_datasheet", json.dumps(dev))
    print(_show("mpu6050", dev))
    assert all(math.isfinite(v) for s in dev.values() for v in s)


def test_measured_preset_is_what_the_tool_computes() -> None:
    # tools/calibrate_preset.py regenerates the shipped file; it must not have drifted from
    # the code (all but the date).
    spec = importlib.util.spec_from_file_location("calibrate_preset", ROOT / "tools" / "calibrate_preset.py")
    assert spec is not None and spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    shipped = json.loads((ROOT / "sim_core" / "presets" / "mpu6050-measured.json").read_text())
    assert tool._strip_date(tool.build_preset()) == tool._strip_date(shipped)
    prov = shipped["provenance"]
    for key in ("recording", "chip settings", "date", "command"):
        assert prov.get(key), key
    assert "SMPLRT_DIV 79" in prov["chip settings"] and "DLPF_CFG 0" in prov["chip settings"]
    assert "tools/calibrate_preset.py" in prov["command"]
    for sensor in ("gyro", "accel"):
        for name in shipped[sensor]:
            if not name.endswith("_tau_min_s") and not name.endswith("_tau_max_s"):
                assert f"{sensor}.{name}" in prov, f"{sensor}.{name} has no provenance"


def test_measured_preset_loads_and_differs_from_the_datasheet() -> None:
    m = load_preset("mpu6050-measured").imu_model()
    d = load_preset("mpu6050").imu_model()
    # pre-filter densities: the gyro's near the datasheet's 0.005 deg/s/sqrt(Hz) (the real
    # part: 0.0042-0.0066), the accelerometer's about half of 400 ug/sqrt(Hz)
    ratio_g = np.array(m.gyro_noise.density_rad_s_rthz) / np.array(d.gyro_noise.density_rad_s_rthz)
    ratio_a = np.array(m.accel_noise.density_m_s2_rthz) / np.array(d.accel_noise.density_m_s2_rthz)
    assert np.all((ratio_g > 0.7) & (ratio_g < 1.5))
    assert np.all((ratio_a > 0.4) & (ratio_a < 0.8))
