import numpy as np
import pytest

from sim_core.recordings import packaged_raw, parse_recording_csv, to_noise_recording


def test_packaged_recording_header_and_scale():
    raw = packaged_raw("mpu6050-rest-100hz")
    assert raw.fs_hz == 100.0 and raw.data.shape == (44930, 6)
    rec = to_noise_recording(raw.data, fs_hz=100.0, units="counts")
    # dataset README: gyro std 0.075 / 0.111 / 0.094 deg/s (131 LSB per deg/s)
    np.testing.assert_allclose(np.degrees(rec.gyro_rad_s.std(axis=0)), [0.075, 0.111, 0.094], atol=0.001)


def test_parse_rejects_bad_csv():
    with pytest.raises(ValueError, match="no column header"):
        parse_recording_csv("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not numeric"):
        parse_recording_csv("ax,ay,az,gx,gy,gz\n1,2,3,4,5,x\n1,2,3,4,5,6\n")
    with pytest.raises(ValueError, match="fewer than 2"):
        parse_recording_csv("ax,ay,az,gx,gy,gz\n1,2,3,4,5,6\n")
    with pytest.raises(ValueError, match=r"shape \(M, 6\)"):
        to_noise_recording(np.zeros((5, 3)), fs_hz=100, units="si")
    with pytest.raises(ValueError, match="NaN"):
        to_noise_recording(np.array([[0, 0, 0, 0, 0, np.nan]] * 3), fs_hz=100, units="si")


def test_parse_column_order_and_rate():
    raw = parse_recording_csv("fs_hz,50\ngz,gy,gx,az,ay,ax\n6,5,4,3,2,1\n6,5,4,3,2,1\n")
    assert raw.fs_hz == 50.0
    np.testing.assert_array_equal(raw.data[0], [1, 2, 3, 4, 5, 6])
