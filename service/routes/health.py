"""Liveness, readiness and Prometheus metrics."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends
from fastapi.responses import PlainTextResponse

from service.metrics import CONTENT_TYPE
from service.problems import ProblemError
from service.routes import problem_responses
from service.schemas.responses import HealthResponse, ReadyResponse
from service.state import ServiceState, get_state
from sim_core import MODEL_VERSION

router = APIRouter(tags=["health"])
State = Annotated[ServiceState, Depends(get_state)]


@router.get("/healthz", operation_id="getHealth", summary="Liveness: the process serves")
def healthz() -> HealthResponse:
    return HealthResponse(status="ok")


@router.get("/readyz", operation_id="getReadiness", summary="Readiness: started and not shutting down",
            responses=problem_responses(503))
def readyz(state: State) -> ReadyResponse:
    if not state.ready:
        raise ProblemError(503, "not-ready", "the service is starting or shutting down",
                           headers={"Retry-After": "1"})
    return ReadyResponse(status="ready", model_version=MODEL_VERSION)


@router.get("/metrics", operation_id="getMetrics", summary="Prometheus metrics (text exposition 0.0.4)",
            response_class=PlainTextResponse,
            responses={200: {"content": {CONTENT_TYPE: {"schema": {"type": "string"}}}}})
def metrics(state: State) -> PlainTextResponse:
    return PlainTextResponse(state.metrics.render(), media_type=CONTENT_TYPE)
