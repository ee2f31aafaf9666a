"""POST /v1/recordings/analyze and `imutwin analyze`: a real recording in, its characterisation out."""

import io
import json
from importlib import resources

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.cli import main
from service.settings import Settings
from sim_core.recordings import COLUMNS, packaged_raw

REST_CSV = resources.files("sim_core").joinpath("data", "mpu6050-rest-100hz", "rest-449s.csv").read_bytes()
CHIP = {"dlpf_cfg": 0, "smplrt_div": 79}  # the recording's settings (dataset README)
# dataset README: ARW 0.45 / 0.67 / 0.55 deg/sqrt(h) from the same file
README_ARW = [0.45, 0.67, 0.55]


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(Settings(max_message_bytes=4 * 1024 * 1024))) as c:
        yield c


@pytest.fixture(scope="module")
def csv_report(client):
    r = client.post("/v1/recordings/analyze", params=CHIP, content=REST_CSV,
                    headers={"Content-Type": "text/csv"})
    assert r.status_code == 200, r.text
    return r.json()


def test_csv_report_matches_the_dataset_figures(csv_report):
    assert csv_report["fs_hz"] == 100.0 and csv_report["n_samples"] == 44930
    arw = [csv_report["gyro"]["noise_terms"][a]["arw_deg_rth"]["value"] for a in "xyz"]
    np.testing.assert_allclose(arw, README_ARW, atol=0.015)  # README gives 2 digits
    # a 449 s record cannot resolve bias instability: flagged, with an upper bound
    bi = csv_report["gyro"]["noise_terms"]["x"]["bias_instability_deg_h"]
    assert bi["resolved"] is False and bi["upper_bound"] > 0 and bi["reason"]
    # data the dashboard can draw
    allan = csv_report["gyro"]["allan"]
    assert len(allan["tau_s"]) > 10 and set(allan) >= {"tau_s"}


def test_scenario_section_simulates(client, csv_report):
    # "simulate my chip": the report's sensor section is a valid scenario sensor
    doc = {"version": 1, "duration_s": 10.0, "seed": 1, "sensor": csv_report["scenario"]["sensor"]}
    r = client.post("/v1/scenarios/validate", json=doc)
    assert r.status_code == 200, r.text
    assert r.json()["facts"]["output_rate_hz"] == pytest.approx(100.0)


def test_npy_upload_gives_the_same_report(client, csv_report):
    raw = packaged_raw("mpu6050-rest-100hz")
    for arr in (raw.data, np.rec.fromarrays(raw.data.T, names=",".join(COLUMNS))):
        buf = io.BytesIO()
        np.save(buf, arr)
        r = client.post("/v1/recordings/analyze", params={**CHIP, "fs_hz": 100.0}, content=buf.getvalue(),
                        headers={"Content-Type": "application/x-npy"})
        assert r.status_code == 200, r.text
        for sensor, term in (("gyro", "arw_deg_rth"), ("accel", "vrw_m_s_rth")):
            got = [r.json()[sensor]["noise_terms"][a][term]["value"] for a in "xyz"]
            want = [csv_report[sensor]["noise_terms"][a][term]["value"] for a in "xyz"]
            np.testing.assert_allclose(got, want, rtol=1e-12)  # same numbers, other memory layout


@pytest.mark.parametrize(("params", "body", "status", "where"), [
    (CHIP, b"", 400, None),
    (CHIP, b"a,b,c\n1,2,3\n", 422, ""),
    ({}, b"ax,ay,az,gx,gy,gz\n" + b"1,2,3,4,5,6\n" * 2000, 422, "fs_hz"),
    ({"dlpf_cfg": 0}, REST_CSV, 422, "smplrt_div"),
    ({"dlpf_cfg": 0, "smplrt_div": 9}, REST_CSV, 422, "fs_hz"),  # 800 Hz chip, 100 Hz file
    ({"fs_sel": 5, **CHIP}, REST_CSV, 422, "fs_sel"),
    ({"units": "volts"}, REST_CSV, 422, "units"),
])
def test_bad_uploads_are_problems_naming_the_field(client, params, body, status, where):
    r = client.post("/v1/recordings/analyze", params=params, content=body,
                    headers={"Content-Type": "text/csv"})
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    p = r.json()
    if where is not None:
        e = p["errors"][0]
        assert e.get("parameter", e.get("pointer")) == where, p


def test_too_large_upload_is_413():
    with TestClient(create_app(Settings(max_message_bytes=1024 * 1024))) as c:
        r = c.post("/v1/recordings/analyze", params=CHIP, content=REST_CSV,
                   headers={"Content-Type": "text/csv"})
    assert r.status_code == 413


def test_cli_analyze_writes_report_plot_and_scenario(tmp_path, capsys):
    out, png, sc = tmp_path / "r.json", tmp_path / "allan.png", tmp_path / "sensor.json"
    rc = main(["analyze", "packaged:mpu6050-rest-100hz", "--dlpf-cfg", "0", "--smplrt-div", "79",
               "-o", str(out), "--plot", str(png), "--scenario-out", str(sc)])
    assert rc == 0
    report = json.loads(out.read_text())
    assert report["gyro"]["noise_terms"]["y"]["arw_deg_rth"]["value"] == pytest.approx(0.67, abs=0.015)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert json.loads(sc.read_text())["sensor"]["chip"]["smplrt_div"] == 79
    # a file on disk, and an error that names what is wrong
    csv = tmp_path / "rec.csv"
    csv.write_bytes(REST_CSV)
    assert main(["analyze", str(csv), "--kind", "rest", "-o", str(out)]) == 0
    assert main(["analyze", str(csv), "--dlpf-cfg", "0"]) == 2
    assert "smplrt_div" in capsys.readouterr().err


def test_the_documented_upload_examples_analyse(client):
    """The OpenAPI examples of the analyze body (shown in /docs, and the valid uploads the fuzzer's
    examples phase sends: generated ones are mostly constant columns) are recordings the service
    analyses, and they match their own schema (the CSV's pattern)."""
    import re

    operation = client.get("/openapi.json").json()["paths"]["/v1/recordings/analyze"]["post"]
    content = operation["requestBody"]["content"]
    csv_media = content["text/csv"]
    assert re.fullmatch(csv_media["schema"]["pattern"], csv_media["example"])
    r = client.post("/v1/recordings/analyze", content=csv_media["example"],
                    headers={"Content-Type": "text/csv"})
    assert r.status_code == 200, r.text
    r = client.post("/v1/recordings/analyze", json=content["application/json"]["example"])
    assert r.status_code == 200, r.text
