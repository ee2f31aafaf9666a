"""Scenario validation, independent of HTTP (``POST /v1/scenarios/validate`` and ``imutwin validate``).

The normalised document is echoed back, except that arrays longer than
:data:`ECHO_MAX_ITEMS` (recorded trajectories, inline noise rows, temperature tables) are
replaced by a summary (length, first and last items, per-column min and max) unless the
client asks for ``echo="full"``: a 6 MB trajectory otherwise comes back as 6 MB. No web
framework is imported here, so the CLI starts without FastAPI.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from service.batch import convert
from service.convert import parse_scenario
from service.facts import scenario_facts
from service.problems import escape_pointer_token
from service.schemas.responses import ValidateResponse

Echo = Literal["summary", "full"]

ECHO_MAX_ITEMS = 64  # an array longer than this is summarised (a few segments never are; a recording is)


def _column_range(items: list[Any]) -> tuple[Any, Any]:
    """Per-column (min, max) of a list of numbers or of equal-length rows of numbers; None if
    the items are not numeric (they are then left to ``first``/``last``)."""
    try:
        a = np.asarray(items, dtype=np.float64)
    except (TypeError, ValueError):
        return None, None
    if a.ndim == 1:
        return float(a.min()), float(a.max())
    if a.ndim == 2:
        return a.min(axis=0).tolist(), a.max(axis=0).tolist()
    return None, None


def summarise_long_arrays(
    node: Any, max_items: int = ECHO_MAX_ITEMS, path: str = ""
) -> tuple[Any, list[str]]:
    """``node`` (a JSON value) with every list longer than ``max_items`` replaced by
    ``{"summary": "array", "length", "first", "last", "min", "max"}``, and the JSON pointers
    of the replaced lists. Pure: ``node`` is not modified."""
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        where: list[str] = []
        for k, v in node.items():
            out[k], sub = summarise_long_arrays(v, max_items, f"{path}/{escape_pointer_token(k)}")
            where += sub
        return out, where
    if isinstance(node, list):
        if len(node) > max_items:
            lo, hi = _column_range(node)
            return ({"summary": "array", "length": len(node), "first": node[0], "last": node[-1],
                     "min": lo, "max": hi}, [path])
        items, where = [], []
        for i, v in enumerate(node):
            item, sub = summarise_long_arrays(v, max_items, f"{path}/{i}")
            items.append(item)
            where += sub
        return items, where
    return node, []


def validate_body(body: bytes, max_samples: int, *, echo: Echo = "summary",
                  max_trajectory_rows: int | None = None) -> ValidateResponse:
    doc = parse_scenario(body)
    conv = convert(doc, max_trajectory_rows=max_trajectory_rows)
    scenario = doc.model_dump(mode="json")
    summarised: list[str] = []
    if echo == "summary":
        scenario, summarised = summarise_long_arrays(scenario)
    return ValidateResponse(scenario=scenario, summarised=summarised,
                            facts=scenario_facts(conv, sampling=doc.sensor.sampling,
                                                 max_samples=max_samples))
