"""A catalogue of hand-made bad recording uploads and validate requests (issue 9): each row
says what is sent and which problem comes back (status, type, and the pointer or parameter
that names what is wrong). A row that gives a 500, or the wrong problem, fails."""

from __future__ import annotations

import io
import json
from typing import Any, NamedTuple

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.analyze import finite_report
from service.app import create_app
from service.settings import Settings

ANALYZE = "/v1/recordings/analyze"
VALIDATE = "/v1/scenarios/validate"
CSV = {"Content-Type": "text/csv"}
NPY = {"Content-Type": "application/x-npy"}
JSON = {"Content-Type": "application/json"}
RNG = np.random.default_rng(9)
GOOD = RNG.normal(size=(1200, 6)) * 50  # 12 s at 100 Hz: over the analysis' 10 s minimum
HEADER = "ax,ay,az,gx,gy,gz\n"
GOOD_CSV = (HEADER + "\n".join(",".join(f"{v:.3f}" for v in r) for r in GOOD) + "\n").encode()


def npy(a: np.ndarray, **kw: Any) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, **kw)
    return buf.getvalue()


GOOD_NPY = npy(GOOD)
# (10^12, 6) float64 declared in an otherwise valid file: 48 TB, the MemoryError 500 of defect 2
HUGE_NPY = GOOD_NPY.replace(b"(1200, 6)", b"(1000000000000, 6)")
GARBAGE = bytes(RNG.integers(0, 256, 4096, dtype=np.uint8))  # not UTF-8 (with near certainty; fixed seed)
NAN_ROWS = GOOD.copy()
NAN_ROWS[7, 4] = np.nan


class Case(NamedTuple):
    name: str
    method: str
    path: str
    query: dict[str, Any]
    headers: dict[str, str]
    body: bytes
    status: int
    problem: str  # type suffix after urn:imutwin:problem:
    where: str | None  # the first error's pointer or parameter; None: the problem has no errors list


def scenario(**kw: Any) -> bytes:
    return json.dumps({"version": 1, "duration_s": 1.0, **kw}).encode()


def trajectory(rows: int) -> dict[str, Any]:
    t = (np.arange(rows) * 0.01).tolist()
    return {"attitude": {"type": "recorded", "times_s": t, "q_nb": [[1.0, 0.0, 0.0, 0.0]] * rows}}


FS = {"fs_hz": 100.0}
MR, IR, IP = "malformed-recording", "invalid-recording", "invalid-parameter"
CASES = [
    Case("npy-huge-declared-shape", "POST", ANALYZE, FS, NPY, HUGE_NPY, 400, MR, None),
    Case("npy-truncated", "POST", ANALYZE, FS, NPY, GOOD_NPY[:-100], 400, MR, None),
    Case("npy-bad-magic", "POST", ANALYZE, FS, NPY, b"\x93NUMPX" + GOOD_NPY[6:], 400, MR, None),
    Case("npy-header-only", "POST", ANALYZE, FS, NPY, GOOD_NPY[:128], 400, MR, None),
    Case("npy-version-3", "POST", ANALYZE, FS, NPY, b"\x93NUMPY\x03\x00" + GOOD_NPY[8:], 400,
         MR, None),
    Case("npy-pickled-objects", "POST", ANALYZE, FS, NPY,
         npy(np.array([[1, "x", None, 4, 5, 6]] * 20, dtype=object), allow_pickle=True), 422,
         IR, ""),
    Case("npy-3d", "POST", ANALYZE, FS, NPY, npy(GOOD.reshape(200, 6, 6)), 422, IR, ""),
    Case("npy-5-columns", "POST", ANALYZE, FS, NPY, npy(GOOD[:, :5]), 422, IR, ""),
    Case("npy-complex", "POST", ANALYZE, FS, NPY, npy(GOOD.astype(np.complex128)), 422, IR, ""),
    Case("npy-strings", "POST", ANALYZE, FS, NPY, npy(GOOD.astype("U8")), 422, IR, ""),
    Case("npy-structured-text-field", "POST", ANALYZE, FS, NPY,
         npy(np.zeros(1200, dtype=[("ax", "U3")] + [(c, "f8") for c in ("ay", "az", "gx", "gy", "gz")])),
         422, IR, ""),
    Case("npy-structured-missing-field", "POST", ANALYZE, FS, NPY,
         npy(np.zeros(1200, dtype=[(c, "f8") for c in ("ax", "ay", "az", "gx", "gy")])), 422,
         IR, ""),
    Case("npy-nan-row", "POST", ANALYZE, FS, NPY, npy(NAN_ROWS), 422, IR, ""),
    Case("npy-inf-row", "POST", ANALYZE, FS, NPY, npy(np.where(NAN_ROWS != NAN_ROWS, np.inf, GOOD)), 422,
         IR, ""),
    Case("npy-as-csv", "POST", ANALYZE, FS, CSV, GOOD_NPY, 400, MR, None),
    Case("csv-without-header", "POST", ANALYZE, FS, CSV, GOOD_CSV[len(HEADER):], 422, IR, ""),
    Case("csv-header-after-64-lines", "POST", ANALYZE, FS, CSV, b"note,x\n" * 64 + GOOD_CSV, 422,
         IR, ""),
    Case("csv-wrong-column-count", "POST", ANALYZE, FS, CSV, GOOD_CSV + b"1,2,3,4,5\n", 422,
         IR, ""),
    Case("csv-1mb-single-line", "POST", ANALYZE, FS, CSV, b"1," * 500_000, 422, IR, ""),
    Case("csv-1mb-data-line", "POST", ANALYZE, FS, CSV, GOOD_CSV + b"9" * 1_000_000 + b"\n", 422,
         IR, ""),
    Case("csv-nan-value", "POST", ANALYZE, FS, CSV, GOOD_CSV.replace(b"\n", b"\nnan,0,0,0,0,0\n", 1), 422,
         IR, ""),
    Case("csv-binary-garbage", "POST", ANALYZE, FS, CSV, GARBAGE, 400, MR, None),
    Case("csv-header-rate-nan", "POST", ANALYZE, {}, CSV, b"Fs,nan\n" + GOOD_CSV, 422, IR, ""),
    Case("csv-constant-recording", "POST", ANALYZE, FS, CSV, (HEADER + "1,2,3,4,5,6\n" * 1200).encode(), 422,
         IR, ""),
    Case("json-rows-5-wide", "POST", ANALYZE, FS, JSON, json.dumps({"rows": [[1, 2, 3, 4, 5]] * 3}).encode(),
         422, IR, "/rows/0/5"),  # the missing sixth value
    Case("json-rows-nan", "POST", ANALYZE, FS, JSON, b'{"rows": [[1,2,3,4,5,6],[1,2,NaN,4,5,6]]}', 422,
         IR, "/rows/1/2"),
    Case("json-malformed", "POST", ANALYZE, FS, JSON, b'{"rows": [[1,2', 400, "malformed-json", None),
    Case("content-type-text-plain", "POST", ANALYZE, FS, {"Content-Type": "text/plain"}, GOOD_CSV, 415,
         "unsupported-media-type", None),
    Case("content-type-missing", "POST", ANALYZE, FS, {}, GOOD_CSV, 415, "unsupported-media-type", None),
    Case("content-type-form", "POST", ANALYZE, FS, {"Content-Type": "application/x-www-form-urlencoded"},
         GOOD_CSV, 415, "unsupported-media-type", None),
    Case("csv-latin1-charset", "POST", ANALYZE, FS, {"Content-Type": "text/csv; charset=latin-1"}, GOOD_CSV,
         415, "unsupported-media-type", None),
    Case("empty-body", "POST", ANALYZE, FS, CSV, b"", 400, MR, None),
    Case("fs-zero", "POST", ANALYZE, {"fs_hz": 0}, CSV, GOOD_CSV, 422, IP, "fs_hz"),
    Case("fs-negative", "POST", ANALYZE, {"fs_hz": -1}, CSV, GOOD_CSV, 422, IP, "fs_hz"),
    Case("fs-nan", "POST", ANALYZE, {"fs_hz": "nan"}, CSV, GOOD_CSV, 422, IP, "fs_hz"),
    Case("fs-inf", "POST", ANALYZE, {"fs_hz": "inf"}, CSV, GOOD_CSV, 422, IP, "fs_hz"),
    Case("huge-source", "POST", ANALYZE, {**FS, "source": "s" * 10_000}, CSV, GOOD_CSV, 422,
         IP, "source"),
    Case("validate-echo-unknown", "POST", VALIDATE, {"echo": "all"}, JSON, scenario(), 422, IP,
         "echo"),
    Case("validate-trajectory-over-cap", "POST", VALIDATE, {}, JSON, scenario(motion=trajectory(2001)), 413,
         "trajectory-too-large", "/motion/attitude/times_s"),
    Case("validate-empty-body", "POST", VALIDATE, {}, JSON, b"", 400, "malformed-json", None),
]


@pytest.fixture(scope="module")
def client():
    # 2 MiB bodies, 2,000 trajectory rows: small enough to build the over-limit cases cheaply
    settings = Settings(max_message_bytes=2 * 1024 * 1024, max_trajectory_rows=2000)
    with TestClient(create_app(settings)) as c:
        yield c


def test_the_catalogue_is_large_enough():
    assert len(CASES) >= 20 and len({c.name for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_request_gives_its_problem(client, case):
    r = client.request(case.method, case.path, params=case.query, headers=case.headers, content=case.body)
    assert r.status_code == case.status, r.text[:500]
    assert r.headers["content-type"].startswith("application/problem+json")
    p = r.json()
    assert p["type"] == f"urn:imutwin:problem:{case.problem}", p
    assert p["status"] == case.status and p["detail"]
    if case.where is not None:
        e = p["errors"][0]
        assert e.get("parameter", e.get("pointer")) == case.where, p
    if case.status == 415:
        assert "text/csv" in r.headers["accept-post"]


def test_the_good_uploads_are_accepted(client):
    """The catalogue's bad rows differ from these by the one defect they name."""
    octet = {"Content-Type": "application/octet-stream"}
    for headers, body in ((CSV, GOOD_CSV), (NPY, GOOD_NPY), (octet, GOOD_NPY),
                          (NPY, npy(np.asfortranarray(GOOD))), (NPY, npy(GOOD.astype(">f4"))),
                          (JSON, json.dumps({"fs_hz": 100.0, "rows": GOOD.tolist()}).encode())):
        r = client.post(ANALYZE, params=FS if headers is not JSON else {}, headers=headers, content=body)
        assert r.status_code == 200, r.text[:300]
        assert r.json()["n_samples"] == 1200


def test_problems_name_the_header_row_and_column(client):
    r = client.post(ANALYZE, params=FS, headers=NPY, content=HUGE_NPY)
    assert "(1000000000000, 6)" in r.json()["detail"]  # the declared shape, not a MemoryError
    r = client.post(ANALYZE, params=FS, headers=NPY, content=npy(NAN_ROWS))
    assert "row 7, column gy" in r.json()["detail"]
    r = client.post(ANALYZE, params=FS, headers=CSV, content=b"")
    assert "recording" in r.json()["detail"] and "scenario" not in r.json()["detail"]


def test_finite_report_nulls_and_lists_non_finite_terms():
    report = {"a": {"b": [1.0, float("nan")], "c": np.float64(np.inf)}, "d": "text", "e": 2}
    out, where = finite_report(report)
    assert out == {"a": {"b": [1.0, None], "c": None}, "d": "text", "e": 2}
    assert where == ["/a/b/1", "/a/c"] and report["a"]["b"][1] != report["a"]["b"][1]  # input untouched


def test_warmup_with_the_smallest_tau_simulates(client):
    # found by the fuzzer: tau_s = 5e-324 overflowed t / tau_s with a RuntimeWarning (an error under
    # this suite's filterwarnings). The schema now bounds tau_s below by 1e-6 s (schemas/scenario.py);
    # the smallest allowed value must simulate, fully warm (exp(-t / tau) = 0), and 5e-324 is a 422 there.
    doc = scenario(temperature={"type": "warmup", "ambient_degc": 20.0, "rise_degc": 5.0, "tau_s": 1e-6},
                   output={"fields": ["temperature"]})
    r = client.post("/v1/simulations", params={"format": "json"}, headers=JSON, content=doc)
    assert r.status_code == 200, r.text[:300]
    assert r.json()["columns"]["temp_degc"][-1] == pytest.approx(25.0)
    doc = scenario(temperature={"type": "warmup", "ambient_degc": 20.0, "rise_degc": 5.0, "tau_s": 5e-324},
                   output={"fields": ["temperature"]})
    r = client.post("/v1/simulations", params={"format": "json"}, headers=JSON, content=doc)
    assert r.status_code == 422 and r.json()["pointer"] == "/temperature/tau_s", r.text[:300]
