"""POST /v1/scenarios/validate does not echo long arrays back unless asked (issue 9, defect 6)."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from service.validate import ECHO_MAX_ITEMS, summarise_long_arrays

ROWS = 500  # well over ECHO_MAX_ITEMS, small enough for a quick test


def _doc() -> dict:
    t = np.arange(ROWS) * 0.01
    h = 0.1 * np.sin(t)
    q = np.stack([np.cos(h / 2), 0 * t, 0 * t, np.sin(h / 2)], axis=1)
    return {"version": 1, "duration_s": 2.0, "seed": 3,
            "motion": {"attitude": {"type": "recorded", "times_s": t.tolist(), "q_nb": q.tolist()}}}


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(Settings())) as c:
        yield c


def test_summarise_is_pure_and_names_what_it_replaced():
    doc = {"a": list(range(100)), "b": [[1, 5], [3, 2]] * 40, "c": [1, 2], "d": [{"e": list(range(65))}]}
    out, where = summarise_long_arrays(doc)
    assert where == ["/a", "/b", "/d/0/e"]
    assert out["a"] == {"summary": "array", "length": 100, "first": 0, "last": 99, "min": 0.0, "max": 99.0}
    assert out["b"]["min"] == [1.0, 2.0] and out["b"]["max"] == [3.0, 5.0]  # per column
    assert out["c"] == [1, 2] and len(doc["a"]) == 100  # short arrays kept; the input untouched
    assert summarise_long_arrays({"x": list(range(ECHO_MAX_ITEMS))})[1] == []  # the limit itself is kept


def test_validate_summarises_a_trajectory_and_echoes_it_on_request(client):
    doc = _doc()
    r = client.post("/v1/scenarios/validate", json=doc)
    assert r.status_code == 200, r.text
    body = r.json()
    att, sent = body["scenario"]["motion"]["attitude"], doc["motion"]["attitude"]
    assert body["summarised"] == ["/motion/attitude/times_s", "/motion/attitude/q_nb"]
    assert att["times_s"]["length"] == ROWS and att["times_s"]["last"] == pytest.approx(sent["times_s"][-1])
    assert att["q_nb"]["min"][0] == pytest.approx(min(r[0] for r in sent["q_nb"]))
    assert len(r.content) < 10_000  # the summary, not the 500 rows (~30 kB as JSON)
    full = client.post("/v1/scenarios/validate", params={"echo": "full"}, json=doc).json()
    assert full["summarised"] == []
    np.testing.assert_allclose(full["scenario"]["motion"]["attitude"]["q_nb"], sent["q_nb"],
                               rtol=0, atol=0)  # echoed exactly (JSON round-trips float64)
    assert full["facts"] == body["facts"]


def test_trajectory_row_cap_applies_to_batches_too():
    with TestClient(create_app(Settings(max_trajectory_rows=ROWS - 1))) as c:
        for path in ("/v1/scenarios/validate", "/v1/simulations"):
            r = c.post(path, json=_doc())
            assert r.status_code == 413, r.text
            assert r.json()["pointer"] == "/motion/attitude/times_s"
            assert r.json()["max_trajectory_rows"] == ROWS - 1
