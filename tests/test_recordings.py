import numpy as np
import pytest

from sim_core.recordings import (
    HEADER_SEARCH_LINES,
    UnreadableRecording,
    packaged_raw,
    parse_recording_csv,
    parse_recording_npy,
    to_noise_recording,
)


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


def _npy(a, **kw):
    import io

    buf = io.BytesIO()
    np.save(buf, a, **kw)
    return buf.getvalue()


def test_npy_header_is_checked_before_allocating():
    good = np.arange(60, dtype=np.float64).reshape(10, 6)
    np.testing.assert_array_equal(parse_recording_npy(_npy(good)).data, good)
    np.testing.assert_array_equal(parse_recording_npy(_npy(np.asfortranarray(good))).data, good)
    np.testing.assert_array_equal(parse_recording_npy(_npy(good.astype(">i2"))).data, good)
    # 10^12 rows declared, 480 bytes sent: refused from the header, nothing allocated
    huge = _npy(good).replace(b"(10, 6)", b"(1000000000000, 6)")
    with pytest.raises(UnreadableRecording, match=r"declares shape \(1000000000000, 6\)"):
        parse_recording_npy(huge)
    with pytest.raises(UnreadableRecording, match="body holds"):
        parse_recording_npy(_npy(good)[:-1])
    with pytest.raises(ValueError, match="Python objects"):
        parse_recording_npy(_npy(np.array([[1, "a"]] * 3, dtype=object), allow_pickle=True))
    bad = good.copy()
    bad[4, 3] = np.inf
    with pytest.raises(ValueError, match="row 4, column gx"):
        parse_recording_npy(_npy(bad))


def test_csv_header_is_looked_for_in_the_first_lines_only():
    rows = "1,2,3,4,5,6\n" * 3
    last_chance = "k,v\n" * (HEADER_SEARCH_LINES - 1) + "ax,ay,az,gx,gy,gz\n" + rows
    assert parse_recording_csv(last_chance).data.shape == (3, 6)
    with pytest.raises(ValueError, match=f"first {HEADER_SEARCH_LINES} lines"):
        parse_recording_csv("k,v\n" * HEADER_SEARCH_LINES + "ax,ay,az,gx,gy,gz\n" + rows)
    with pytest.raises(ValueError, match="row 1 .*column az"):
        parse_recording_csv("ax,ay,az,gx,gy,gz\n1,2,3,4,5,6\n1,2,nan,4,5,6\n")
