"""imutwin.client against a real ``imutwin serve`` (a subprocess on 127.0.0.1, started with an
API key so every call also proves the key travels: Bearer over HTTP, ``bearer.KEY`` as a
WebSocket subprotocol).

What the client returns is compared with what the service's own code computes in this
process: the batch with ``sim_core.simulation.run`` (the service's batch path is bit for
bit the core), the analysis with ``service.analyze.analyze_body``.
"""

from __future__ import annotations

import asyncio
import io
import json
import re
import sys
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from imutwin.client import AsyncClient, Client, Gap, ImutwinError
from imutwin.client.decode import decode_binary_frame, frame_dtype
from imutwin.client.http import multipart_body, recording_body, scenario_bytes, trajectory_file, ws_url
from imutwin.client.stream import StreamProtocol
from service.analyze import AnalyzeParams, analyze_body
from service.batch import convert
from service.convert import parse_scenario
from service.trajectory_files import split_parts
from service.ws.frames import FrameBuffer, wire_columns
from tests.served import ROOT, free_port, served
from tests.test_service_api import assert_columns_match, core_batch, expected_columns

KEY = "client-test-key-0123456789"  # >= 16 characters of the allowed set (service/settings.py)

SCENARIO: dict[str, Any] = {
    "version": 1, "duration_s": 2.0, "seed": 7,
    "sensor": {"chip": {"dlpf_cfg": 1, "smplrt_div": 0}},  # 1 kHz: 2000 samples
    "motion": {"attitude": {"type": "constant_rates", "heading_rate_dps": 10.0, "roll_rate_dps": -4.0}},
    "output": {"fields": ["si", "temperature", "truth", "counts"]},
}
# 100 Hz (DLPF_CFG 3: 1 kHz / (1 + 9)), 20 s at rest: 2000 samples, over the analysis' 10 s minimum
REST = {"version": 1, "duration_s": 20.0, "seed": 3, "sensor": {"chip": {"dlpf_cfg": 3, "smplrt_div": 9}},
        "motion": {"attitude": {"type": "static"}}, "output": {"fields": ["counts"]}}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with served(tmp_path_factory.mktemp("client"), env={"IMUTWIN_API_KEYS": KEY}) as sv:
        sv.healthz_s(timeout_s=10.0)
        yield sv.http


@pytest.fixture(scope="module")
def client(server: str) -> Iterator[Client]:
    with Client(server, api_key=KEY, timeout=30.0) as c:
        yield c


@pytest.fixture(scope="module")
def batch(client: Client) -> np.ndarray:
    return client.simulate(SCENARIO)


def assert_records_equal(got: np.ndarray, want: np.ndarray) -> None:
    """Same fields, dtypes and values, bit for bit."""
    assert got.dtype == want.dtype
    assert got.shape == want.shape
    for name in want.dtype.names:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)


# ----------------------------------------------------------------------------- batches

def test_simulate_is_the_core_batch(batch):
    core = core_batch(SCENARIO)
    assert batch.shape == (core.n,) == (2000,)
    assert batch.dtype.names[0] == "t_s" and batch.dtype["gyro_x_counts"] == np.dtype("<i2")
    want = expected_columns(core)
    # SI, counts and times are the core's arrays, copied: equal bit for bit
    for name in ("t_s", "gyro_x_rad_s", "accel_z_m_s2", "temp_degc", "q_w", "gyro_z_counts", "temp_counts"):
        np.testing.assert_array_equal(batch[name], want[name], err_msg=name)
    assert_columns_match({n: batch[n] for n in batch.dtype.names}, want)  # degrees: 1e-15 relative


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_csv_and_json_decode_to_the_npy_array(client, batch, fmt):
    # both write shortest round-trip floats, which parse back to the same float64: exact
    assert_records_equal(client.simulate(SCENARIO, format=fmt), batch)


def test_scenario_as_json_text_bytes_or_path(client, batch, tmp_path):
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(SCENARIO))
    for form in (json.dumps(SCENARIO), json.dumps(SCENARIO).encode(), path, str(path)):
        assert_records_equal(client.simulate(form), batch)


def test_simulate_as_pandas(client, batch):
    pd = pytest.importorskip("pandas")
    df = client.simulate(SCENARIO, as_="pandas")
    assert isinstance(df, pd.DataFrame) and list(df.columns) == list(batch.dtype.names)
    np.testing.assert_array_equal(df["gyro_y_rad_s"].to_numpy(), batch["gyro_y_rad_s"])


def test_validate_presets_and_preset(client):
    v = client.validate(SCENARIO)
    assert v["facts"]["n_samples"] == 2000 and v["facts"]["output_rate_hz"] == 1000.0
    assert v["scenario"]["seed"] == 7 and v["summarised"] == []
    names = [p["name"] for p in client.presets()]
    assert names and all(isinstance(n, str) for n in names)
    one = client.preset(names[0])
    assert one["name"] == names[0]
    with pytest.raises(ImutwinError) as e:
        client.preset("no-such-preset")
    assert e.value.status == 404 and e.value.kind == "not-found"


def test_analyze_array_bytes_and_path_equal_the_service_function(client, tmp_path):
    rec = client.simulate(REST)
    counts = np.stack([rec[f"{s}_{a}_counts"] for s in ("accel", "gyro") for a in "xyz"], axis=1)
    body, media = recording_body(counts)
    want = analyze_body(body, media, AnalyzeParams(fs_hz=100.0))  # the endpoint's own function, here
    assert client.analyze(counts, fs_hz=100.0) == json.loads(json.dumps(want))
    assert client.analyze(body, fs_hz=100.0) == json.loads(json.dumps(want))  # bytes: NPY by its magic
    csv = tmp_path / "rec.csv"
    csv.write_text("Fs,100\nax,ay,az,gx,gy,gz\n" + "\n".join(",".join(map(str, r)) for r in counts) + "\n")
    want_csv = analyze_body(csv.read_bytes(), "text/csv", AnalyzeParams())
    assert client.analyze(csv) == json.loads(json.dumps(want_csv))


def test_download_writes_any_format_the_service_offers(client, batch, tmp_path):
    """download() passes the body on untouched: an MCAP file read back by mcap's own reader
    carries one /imu message per sample of the NPY batch, with its gyro rates rotated to FLU
    (x = Y, y = -X: docs/conventions.md, "In ROS and Foxglove terms"); as bytes, the NPY body
    is the simulate() batch."""
    from tests.test_ros_formats import _flu, _vec, read_mcap
    path = client.download(SCENARIO, "mcap", tmp_path / "run.mcap")
    assert path == tmp_path / "run.mcap"
    imu = read_mcap(path.read_bytes())["/imu"]
    assert len(imu) == batch.size
    np.testing.assert_array_equal(_vec(imu, "angular_velocity"), _flu(batch, "gyro_{}_rad_s"))
    body = client.download(SCENARIO, "npy")
    assert isinstance(body, bytes)
    assert_records_equal(np.load(io.BytesIO(body), allow_pickle=False), batch)


def test_a_refused_download_raises_and_leaves_no_file(client, tmp_path):
    with pytest.raises(ImutwinError) as e:
        client.download({**SCENARIO, "duration_s": -1.0}, "mcap", tmp_path / "bad.mcap")
    assert e.value.status == 422 and e.value.pointer == "/duration_s"
    with pytest.raises(ImutwinError) as e:
        client.download(SCENARIO, "no-such-format", tmp_path / "bad.bin")
    assert e.value.status == 422 and "format" in (e.value.pointer or "") + str(e.value.errors)
    assert not list(tmp_path.iterdir())


def test_a_download_with_no_server_leaves_a_file_already_at_path(tmp_path):
    """No answer at all: the file a caller already had at ``path`` is not truncated or removed
    (the sink opens it only once the service answered with a success)."""
    old = tmp_path / "run.mcap"
    old.write_bytes(b"an earlier run")
    with Client(f"http://127.0.0.1:{free_port()}", timeout=5.0) as c, pytest.raises(ImutwinError) as e:
        c.download(SCENARIO, "mcap", old)
    assert e.value.status is None and old.read_bytes() == b"an earlier run"


def test_async_download(server, batch, tmp_path):
    async def main() -> bytes:
        async with AsyncClient(server, api_key=KEY, timeout=30.0) as c:
            await c.download(SCENARIO, "csv", tmp_path / "run.csv")
            body = await c.download(SCENARIO, "npy")
            assert isinstance(body, bytes)
            return body
    assert_records_equal(np.load(io.BytesIO(asyncio.run(main())), allow_pickle=False), batch)
    assert (tmp_path / "run.csv").read_text().count("\n") == batch.size + 1  # header + one row a sample


# ----------------------------------------------------------------------------- trajectory files

# a recorded turn (a coning motion: heading and roll at once, 200 Hz, 1.2 s) for a 1 s run at
# 100 Hz; the file's columns are the truth columns' names (docs/trajectories.md)
_T = np.arange(241) / 200.0
_HALF = 0.5 * np.stack([0.9 * _T, 0.3 * np.sin(2 * np.pi * 1.5 * _T), 0.2 * _T], axis=1)  # rotvec / 2
_ANG = np.linalg.norm(_HALF, axis=1, keepdims=True)
_Q = np.concatenate([np.cos(_ANG), np.sin(_ANG) * _HALF / np.where(_ANG > 0, _ANG, 1.0)], axis=1)
TRAJ_COLUMNS = {"t_s": _T, "q_w": _Q[:, 0], "q_x": _Q[:, 1], "q_y": _Q[:, 2], "q_z": _Q[:, 3]}
TRAJ_SCENARIO: dict[str, Any] = {
    "version": 1, "duration_s": 1.0, "seed": 4, "sensor": {"chip": {"dlpf_cfg": 3, "smplrt_div": 9}},
    "motion": {"attitude": {"type": "recorded", "smoothing": {"bandwidth_hz": 20.0}}},
    "output": {"fields": ["si", "truth"]},
}


def _inline() -> dict[str, Any]:
    att = {**TRAJ_SCENARIO["motion"]["attitude"], "times_s": _T.tolist(), "q_nb": _Q.tolist()}
    return {**TRAJ_SCENARIO, "motion": {"attitude": att}}


@pytest.fixture(scope="module")
def traj_batch(client: Client) -> np.ndarray:
    # the same table sent inline as JSON (shortest round-trip floats: the same float64s)
    return client.simulate(_inline())


def _files(tmp_path) -> dict[str, Any]:
    arr = np.empty(_T.size, dtype=[(k, "<f8") for k in TRAJ_COLUMNS])
    for k, v in TRAJ_COLUMNS.items():
        arr[k] = v
    csv_path = tmp_path / "trial 1.csv"  # a space travels in the quoted filename
    csv_path.write_text(",".join(TRAJ_COLUMNS) + "\n" + "".join(
        ",".join(repr(float(v)) for v in row) + "\n" for row in zip(*TRAJ_COLUMNS.values(), strict=True)))
    npy_path = tmp_path / "trial.npy"
    np.save(npy_path, arr)
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq_path = tmp_path / "trial.parquet"
    pq.write_table(pa.table(dict(TRAJ_COLUMNS)), pq_path)
    return {"csv path": csv_path, "npy path": str(npy_path), "parquet path": pq_path,
            "csv bytes": csv_path.read_bytes(), "npy bytes": npy_path.read_bytes(),
            "parquet bytes": pq_path.read_bytes(), "columns": TRAJ_COLUMNS, "array": arr}


def test_trajectory_file_in_every_form_is_the_inline_table(client, traj_batch, tmp_path):
    # path (csv, npy, parquet), bytes (recognised by their start), a mapping of columns, a
    # structured array: each is uploaded as multipart/related and filled into /motion/attitude,
    # so the batch is the inline table's, bit for bit
    for form, traj in _files(tmp_path).items():
        got = client.simulate(TRAJ_SCENARIO, trajectory=traj)
        assert_records_equal(got, traj_batch)
        assert form and np.ptp(got["gyro_x_rad_s"]) > 0.1  # it turns (not a held attitude)
    facts = client.validate(TRAJ_SCENARIO, trajectory=TRAJ_COLUMNS)["facts"]["trajectories"]
    assert facts[0]["pointer"] == "/motion/attitude" and facts[0]["rows"] == _T.size
    assert facts[0]["smoothing_bandwidth_hz"] == 20.0 and facts[0]["covers_simulation"] is True
    body = client.download(TRAJ_SCENARIO, "npy", trajectory=tmp_path / "trial.npy")
    assert isinstance(body, bytes)
    assert_records_equal(np.load(io.BytesIO(body), allow_pickle=False), traj_batch)


def test_a_bad_trajectory_file_is_a_problem_naming_it(client, tmp_path):
    with pytest.raises(ImutwinError) as e:
        client.simulate(TRAJ_SCENARIO, trajectory={**TRAJ_COLUMNS, "speed_m_s": _T})
    assert e.value.status == 422 and e.value.pointer == "/motion/attitude"
    assert "speed_m_s" in str(e.value.detail) and "trajectory.npy" in str(e.value.detail)
    with pytest.raises(ImutwinError) as e:  # arrays inline and in the file: which would count?
        client.validate(_inline(), trajectory=TRAJ_COLUMNS)
    assert e.value.status == 422 and e.value.pointer == "/motion/attitude/q_nb"
    with pytest.raises(ValueError, match="format"):
        client.simulate(TRAJ_SCENARIO, trajectory=tmp_path / "trial.txt")


def test_async_trajectory_upload(server, traj_batch, tmp_path):
    files = _files(tmp_path)

    async def main() -> None:
        async with AsyncClient(server, api_key=KEY, timeout=30.0) as c:
            got = await c.simulate(TRAJ_SCENARIO, trajectory=files["parquet path"])
            assert_records_equal(got, traj_batch)
            v = await c.validate(TRAJ_SCENARIO, trajectory=files["csv bytes"], trajectory_format="csv")
            assert v["facts"]["trajectories"][0]["rows"] == _T.size
            out = await c.download(TRAJ_SCENARIO, "npy", tmp_path / "run.npy", trajectory=files["array"])
            assert_records_equal(np.load(out, allow_pickle=False), traj_batch)

    asyncio.run(main())


def test_multipart_body_is_what_the_service_reads():
    # the client's upload through the service's own parser (service/trajectory_files.py)
    scenario = json.dumps(TRAJ_SCENARIO).encode()
    data, name = trajectory_file(TRAJ_COLUMNS)
    body, ctype = multipart_body(scenario, data, name)
    assert ctype.startswith("multipart/related; boundary=")
    parts = split_parts(body, ctype)
    assert parts == {"scenario": (scenario, None), "trajectory": (data, "trajectory.npy")}
    # a boundary that occurs in a part is never used: a given one is refused, a random one redrawn
    with pytest.raises(ValueError, match="occurs"):
        multipart_body(b'{"x": "--abc"}', data, name, boundary="abc")
    assert trajectory_file(b"PAR1...")[1] == "trajectory.parquet"
    assert trajectory_file(b"t_s,q_w\n")[1] == "trajectory.csv"
    assert trajectory_file(data)[1] == "trajectory.npy"
    with pytest.raises(ValueError, match="1-D"):
        trajectory_file({"t_s": np.zeros((3, 2))})


# ----------------------------------------------------------------------------- errors

def test_invalid_scenario_raises_with_the_pointer(client):
    bad = {**SCENARIO, "duration_s": -1.0}
    with pytest.raises(ImutwinError) as e:
        client.simulate(bad)
    err = e.value
    assert err.status == 422 and err.kind == "invalid-scenario"
    assert err.type == "urn:imutwin:problem:invalid-scenario"
    assert err.pointer == "/duration_s" and err.errors[0]["pointer"] == "/duration_s"
    assert err.title and err.detail and err.instance == "/v1/simulations"
    with pytest.raises(ImutwinError) as e:
        client.validate(bad)
    assert e.value.pointer == "/duration_s"


def test_a_missing_key_is_a_401(server):
    with Client(server) as anon, pytest.raises(ImutwinError) as e:
        anon.presets()
    assert e.value.status == 401 and e.value.kind == "unauthorized"
    with Client(server) as anon, pytest.raises(ImutwinError) as e:
        next(iter(anon.stream(SCENARIO, pace="max")))
    assert e.value.status == 401 and e.value.kind == "unauthorized"  # refused before the upgrade


def test_no_server_is_a_transport_error():
    with Client(f"http://127.0.0.1:{free_port()}", timeout=5.0) as c, pytest.raises(ImutwinError) as e:
        c.presets()
    assert e.value.status is None and e.value.type is None
    assert "ConnectError" in str(e.value) and e.value.__cause__ is not None


# ----------------------------------------------------------------------------- streams

@pytest.mark.parametrize("fmt", ["binary", "json"])
def test_stream_frames_concatenate_to_the_batch(client, batch, fmt):
    with client.stream(SCENARIO, samples_per_frame=300, format=fmt, pace="max") as s:
        assert s.start["seed"] == 7 and s.start["n_samples"] == 2000
        frames = list(s.frames())
    assert [f.first_sample for f in frames] == list(range(0, 2000, 300))  # 300 a frame, the last shorter
    assert frames[-1].last and s.end is not None and s.end["reason"] == "complete" and s.gaps == []
    assert_records_equal(np.concatenate([f.data for f in frames]), batch)


def test_stream_pause_resume_stop(client, batch):
    # real time, 100 frames of 20 samples (20 ms apart): pause after 3 frames for 1 s, then
    # stop after 3 more
    with client.stream(SCENARIO, samples_per_frame=20, pace="realtime", heartbeat_s=0.2) as s:
        blocks = []
        for block in s:
            blocks.append(block)
            if len(blocks) == 3:
                s.pause()
                time.sleep(1.0)
                s.resume()
            if len(blocks) == 6:
                s.stop()
    assert s.end is not None and s.end["reason"] == "stopped" and not s.paused
    # the server's clock was stopped for about the 1 s between the two messages; each can be
    # delayed by a busy machine, but not by 0.5 s more than the other
    assert s.end["paused_total_s"] > 0.5
    got = np.concatenate(blocks)
    assert 6 <= len(blocks) < 100 and got.shape[0] == 20 * len(blocks)  # frames in flight still come
    assert_records_equal(got, batch[:got.shape[0]])


def test_stream_error_raises_with_the_pointer(client):
    with pytest.raises(ImutwinError) as e:
        client.stream({**SCENARIO, "duration_s": -1.0}, pace="max").open()
    assert e.value.status == 422 and e.value.pointer == "/scenario/duration_s"
    with pytest.raises(ImutwinError) as e:
        client.stream(SCENARIO, samples_per_frame=0, pace="max").open()
    assert e.value.kind == "invalid-options" and e.value.pointer == "/options/samples_per_frame"


def test_restart_with_skip_samples_continues_bit_for_bit(client, batch):
    s = client.stream(SCENARIO, samples_per_frame=300, pace="max", skip_samples=1000)
    got = np.concatenate(list(s))
    assert_records_equal(got, batch[1000:])  # the frame starting at 900 is cut at 1000


# ----------------------------------------------------------------------------- async

def test_async_client(server, batch):
    async def main() -> None:
        async with AsyncClient(server, api_key=KEY, timeout=30.0) as c:
            assert_records_equal(await c.simulate(SCENARIO), batch)
            assert_records_equal(await c.simulate(SCENARIO, format="csv"), batch)
            assert (await c.validate(SCENARIO))["facts"]["n_samples"] == 2000
            assert await c.presets()
            with pytest.raises(ImutwinError) as e:
                await c.simulate({**SCENARIO, "duration_s": -1.0})
            assert e.value.pointer == "/duration_s"
            async with c.stream(SCENARIO, samples_per_frame=500, pace="max") as s:
                blocks = [b async for b in s]
            assert s.end is not None and s.end["reason"] == "complete"
            assert_records_equal(np.concatenate(blocks), batch)
            s2 = c.stream(SCENARIO, samples_per_frame=20, pace="realtime")
            n = 0
            async for _ in s2:  # opens on first use
                n += 1
                if n == 2:
                    await s2.stop()
            assert s2.end is not None and s2.end["reason"] == "stopped"

    asyncio.run(main())


# ----------------------------------------------------------------------------- pure pieces

def test_binary_frames_decode_as_the_service_encodes_them():
    core = core_batch(SCENARIO)
    conv = convert(parse_scenario(json.dumps(SCENARIO)))
    for binary_float in ("float64", "float32"):
        cols = wire_columns(conv.output, "binary", binary_float)
        buf = FrameBuffer(cols, "binary", core.n, core.n)  # the whole run: one frame
        buf.append(core)
        data = buf.take()[3]
        assert isinstance(data, bytes)
        frame = decode_binary_frame(data, frame_dtype([c.describe() for c in cols]))
        assert frame.seq == 0 and frame.first_sample == 0 and frame.last and frame.n == core.n
        for c in cols:
            want = c.source.get(core).astype(c.dtype)
            np.testing.assert_array_equal(frame.data[c.name], want, err_msg=c.name)


def test_gaps_are_recorded_and_passed_on():
    seen: list[Gap] = []
    p = StreamProtocol(seen.append, skip_samples=0)
    p.on_start(json.dumps({"type": "start", "columns": [{"name": "t_s", "unit": "s", "dtype": "float64"}]}))
    gap = {"type": "gap", "first_seq": 3, "last_seq": 5, "first_sample": 150, "n_samples": 150}
    assert p.on_message(json.dumps(gap)) is None
    assert p.gaps == seen == [Gap(first_seq=3, last_seq=5, first_sample=150, n_samples=150)]
    frame = p.on_message(json.dumps({"type": "data", "seq": 6, "first_sample": 300, "n": 2, "last": False,
                                     "columns": {"t_s": [3.0, 3.01]}}))
    assert frame is not None and frame.first_sample == 300 and p.next_sample == 302
    with pytest.raises(ImutwinError) as e:
        problem = {"type": "urn:imutwin:problem:client-too-slow", "status": 408, "title": "t", "detail": "d"}
        p.on_message(json.dumps({"type": "error", "problem": problem}))
    assert e.value.kind == "client-too-slow" and e.value.status == 408


def test_small_helpers():
    assert ws_url("https://h.example:8443/imu/", "/v1/streams") == "wss://h.example:8443/imu/v1/streams"
    assert scenario_bytes({"a": 1}) == b'{"a": 1}'
    assert recording_body(b"ax,ay\n1,2\n")[1] == "text/csv"
    assert recording_body(b'{"rows": []}')[1] == "application/json"


def test_the_docs_examples_run(server, monkeypatch, capsys, tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "client.md").read_text(), re.S)
    monkeypatch.chdir(tmp_path)  # the files the examples write (and remove)
    # batches, a trajectory file, analyze, asyncio, streams, reconnecting, remote chip
    assert len(blocks) == 7
    monkeypatch.setenv("IMUTWIN_API_KEY", KEY)
    drivers = ("mpu6050", "mpu6050.mpu6050")  # the remote chip block imports it under its shim
    saved = {n: sys.modules.pop(n, None) for n in drivers}
    try:
        for i, code in enumerate(blocks):
            exec(compile(code.replace("http://127.0.0.1:8000", server), f"docs/client.md block {i}", "exec"),
                 {"__name__": "__main__"})
    finally:
        for n, mod in saved.items():
            sys.modules.pop(n, None)
            if mod is not None:
                sys.modules[n] = mod
    out = capsys.readouterr().out
    assert "422 invalid-scenario /duration_s" in out and "stopped" in out and "2000 samples" in out
    # the trajectory file: 500 rows at 5 ms, the same batch from the CSV file and from the
    # columns (%.17g round-trips every float64), and the gyro the turn's 0.5 rad/s about z
    # (the default preset's bias and scale error: well under 0.05 rad/s)
    assert "500 rows, median step 0.005 s" in out and "same batch: True gyro z 0.5 rad/s" in out, out
    # the remote chip: each driver decoded the counts its sample's pre-ADC value rounds to (half
    # an LSB; plus the printed digits), and the truth is near (the default preset's noise and
    # bias: a few deg/s, tens of mg at most; 10 deg/s and 1.5 m/s^2 bounds)
    rpi = re.search(r"rpi driver: gyro z (\S+) deg/s, truth (\S+) deg/s, pre-ADC (\S+) LSB", out)
    ada = re.search(r"adafruit driver: accel z (\S+) m/s\^2, truth (\S+), pre-ADC (\S+) LSB", out)
    assert rpi and ada, out
    gz, gz_true, gz_pre = map(float, rpi.groups())
    assert abs(gz - gz_pre / 131) <= (0.5 + 0.01) / 131 and abs(gz - gz_true) < 10
    az, az_true, az_pre = map(float, ada.groups())
    assert abs(az - az_pre / 16384 * 9.80665) <= (0.5 + 0.01) / 16384 * 9.80665 + 1e-4
    assert abs(az - az_true) < 1.5


# 8 kHz, every column, 8x real time in binary frames of 256 samples: about 12 MB/s, so a reader
# that stops for 2 s leaves ~24 MB unread, more than the kernel's socket buffers and the
# client's message queue hold (a few MB each on Linux): the server's sends block, the stream
# falls past its 0.1 s lag limit (queue_frames 16) and skips
FAST = {"version": 1, "duration_s": 16.0, "seed": 9,
        "output": {"fields": ["si", "counts", "temperature", "truth"]}}


def test_a_slow_reader_gets_gaps_and_the_frames_around_them_are_in_place(client):
    seen: list[Gap] = []
    with client.stream(FAST, samples_per_frame=256, speed=8.0, queue_frames=16, policy="skip",
                       on_gap=seen.append) as s:
        frames = []
        for frame in s.frames():
            frames.append(frame)
            if len(frames) == 1:
                time.sleep(2.0)
    assert s.gaps and s.gaps == seen, "a reader 2 s behind a 0.1 s queue must be skipped ahead"
    spans = sorted([(f.first_sample, f.n) for f in frames] + [(g.first_sample, g.n_samples) for g in s.gaps])
    pos = 0
    for first, n in spans:  # frames and gaps tile the stream: no overlap, no hole
        assert first == pos, (first, pos)
        pos += n
    assert pos == s.start["n_samples"] == 128_000
    assert s.end is not None and s.end["samples_skipped"] == sum(g.n_samples for g in s.gaps)
    rate = s.start["output_rate_hz"]
    for f in frames:  # each frame holds its own samples: t_s is the stream index over the rate
        np.testing.assert_array_equal(f.data["t_s"], np.arange(f.first_sample, f.first_sample + f.n) / rate)
