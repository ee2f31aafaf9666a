"""One router per resource: simulations, scenarios, presets, health."""

from __future__ import annotations

from typing import Any

PROBLEM_REF = {"$ref": "#/components/schemas/ProblemResponse"}

_DESCRIPTIONS = {
    400: "Malformed JSON or an empty body",
    404: "Not found",
    406: "None of the media types in Accept can be produced",
    408: "The request body did not arrive within the body timeout (the connection is closed)",
    413: "Too large (request body, or batch over the sample limit)",
    415: "The body's Content-Type is missing or not one this endpoint reads",
    422: "Invalid scenario or parameter; `errors` names every bad field by JSON pointer",
    429: "Too many concurrent streams or device sessions, server-wide or for this client (Retry-After)",
    503: "Not ready, or overloaded: no batch generation slot came free in time (see Retry-After)",
}


def problem_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for problem+json errors."""
    return {code: {"description": _DESCRIPTIONS[code],
                   "content": {"application/problem+json": {"schema": PROBLEM_REF}}} for code in codes}
