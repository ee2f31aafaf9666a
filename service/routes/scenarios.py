"""``POST /v1/scenarios/validate``: the normalised scenario and what it implies."""

from __future__ import annotations

from typing import Annotated

import anyio.to_thread
from fastapi import APIRouter, Depends, Request

from service.batch import convert
from service.convert import parse_scenario
from service.facts import scenario_facts
from service.limits import JSON_BODY_TYPES, read_body, require_content_type
from service.routes import problem_responses
from service.routes.simulations import SCENARIO_BODY
from service.schemas.responses import ValidateResponse
from service.state import ServiceState, get_state

router = APIRouter(prefix="/v1/scenarios", tags=["scenarios"])
State = Annotated[ServiceState, Depends(get_state)]


def validate_body(body: bytes, max_samples: int) -> ValidateResponse:
    doc = parse_scenario(body)
    conv = convert(doc)
    return ValidateResponse(scenario=doc.model_dump(mode="json"),
                            facts=scenario_facts(conv, sampling=doc.sensor.sampling,
                                                  max_samples=max_samples))


@router.post(
    "/validate",
    summary="Validate a scenario: the normalised document, sample count, rates, expected noise",
    responses=problem_responses(400, 408, 413, 415, 422, 503),
    openapi_extra=SCENARIO_BODY,
)
async def validate_scenario(request: Request, state: State) -> ValidateResponse:
    require_content_type(request, JSON_BODY_TYPES)
    body = await read_body(request, state.settings.max_message_bytes, timeout_s=state.settings.body_timeout_s)
    async with state.batches.slot():
        return await anyio.to_thread.run_sync(validate_body, body, state.settings.max_samples_per_batch)
