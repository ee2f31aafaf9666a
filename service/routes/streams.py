"""``/v1/streams`` (WebSocket): a scenario's samples in frames, paced in real time (or N
times it), or as fast as the client reads. Protocol: openapi/asyncapi.yaml, docs/websocket.md."""

from __future__ import annotations

from fastapi import APIRouter
from starlette.websockets import WebSocket

from service.auth import client_id, subprotocol
from service.problems import ProblemError
from service.state import get_state
from service.ws.common import GoingAway, origin_problem, refuse, shutting_down
from service.ws.engine import StreamEngine
from service.ws.stream_session import serve_stream

router = APIRouter(tags=["streams"])


@router.websocket("/v1/streams")
async def stream_socket(websocket: WebSocket) -> None:
    state = get_state(websocket)
    client = client_id(websocket)  # the per-client slot count: API key name, else peer address
    engine: StreamEngine = websocket.app.state.stream_engine
    await websocket.receive()  # websocket.connect: the handshake request, not yet answered
    going_away: GoingAway = websocket.app.state.going_away
    problem = origin_problem(websocket, state.settings) or shutting_down(going_away)
    if problem is None:
        try:
            state.streams.acquire(client)
        except ProblemError as exc:
            problem = exc
    if problem is not None:
        await refuse(websocket, problem)
        return
    try:
        await websocket.accept(subprotocol=subprotocol(websocket))
        await serve_stream(websocket, state.settings, state.metrics, engine, going_away)
    finally:
        state.streams.release(client)
