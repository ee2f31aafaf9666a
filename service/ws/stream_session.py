"""One stream connection after ``accept``: the start message, the plan, the control loop.

Timeline: the client sends ``start`` (scenario + options) within ``START_TIMEOUT_S``; the
server validates it, converts the scenario, generates the first block and the first queue
of frames in an admission thread (``StreamEngine.admit``), answers ``start`` and sends
``data`` frames on schedule (:class:`~service.ws.engine.Stream`) while a second task
reads ``pause``/``resume``/``stop``/``ping``, and a watchdog gives up on a client whose
socket has not taken a message for ``STALL_TIMEOUT_S``. The stream ends with ``end`` and
close 1000, or an ``error`` message and close 1008/1009/1011; a client that disconnects just
frees everything.
"""

from __future__ import annotations

import logging
import math
import uuid
from functools import partial
from typing import Any

import anyio
import orjson
from starlette.websockets import WebSocket

from service.convert import start_simulation
from service.metrics import Metrics
from service.problems import FieldError, ProblemError, ScenarioError, escape_pointer_token, scenario_problem
from service.schemas.scenario import SCENARIO_VERSION, Scenario
from service.settings import Settings
from service.ws.common import (
    CONTROL_MESSAGE_BYTES,
    NORMAL,
    STALL_TIMEOUT_S,
    CloseRequest,
    GoingAway,
    Gone,
    Sender,
    ShutdownMessage,
    close_with,
    first_message,
    parse_object,
    receive,
    run_session,
    watchdog,
)
from service.ws.engine import FrameSource, ScenarioCache, Stream, StreamEngine, StreamPlan
from service.ws.frames import Frame, binary_layout, wire_columns
from service.ws.messages import (
    DEFAULT_QUEUE_SPAN_S,
    MAX_FRAME_BYTES,
    MAX_QUEUE_BYTES,
    MAX_QUEUE_FRAMES,
    MIN_FRAME_INTERVAL_S,
    MIN_QUEUE_FRAMES,
    StreamOptions,
    nest_problem,
    parse_start,
)
from sim_core import MODEL_VERSION

log = logging.getLogger("imutwin.streams")

_JSON_FLOAT_BYTES = 25  # longest shortest-round-trip float64 text, plus its comma
_JSON_INT_BYTES = 7


def _option_error(name: str, detail: str) -> CloseRequest:
    return CloseRequest.from_problem(ProblemError(422, "invalid-options", f"/options/{name}: {detail}",
                                                  [FieldError(detail=detail, pointer=f"/options/{name}")]))


def frame_bytes_estimate(columns: Any, fmt: str, n: int) -> int:
    if fmt == "binary":
        return 32 + n * sum({"<f8": 8, "<f4": 4, "<i2": 2}[c.dtype] for c in columns)
    per = sum(_JSON_INT_BYTES if c.dtype == "<i2" else _JSON_FLOAT_BYTES for c in columns)
    return 96 + 8 * len(columns) + sum(len(c.name) for c in columns) + n * per


def prepare(
    scenario: Scenario, options: StreamOptions, settings: Settings, metrics: Metrics,
    scenarios: ScenarioCache,
) -> tuple[StreamPlan, FrameSource, list[Frame]]:
    """Validate against the limits, convert the scenario, set up its simulation and make its
    first block and first queue of frames (an admission thread of the engine runs this; the
    pump takes over from there)."""
    if scenario.duration_s > settings.max_stream_duration_s:
        detail = f"{scenario.duration_s:g} s; streams last at most {settings.max_stream_duration_s:g} s here"
        raise CloseRequest.from_problem(ProblemError(
            422, "invalid-scenario", f"/scenario/duration_s: {detail}",
            [FieldError(detail=detail, pointer="/scenario/duration_s", code="too_long")]))
    try:
        conv = scenarios.convert(scenario)
    except ProblemError as exc:
        raise CloseRequest.from_problem(nest_problem(exc, "/scenario")) from None
    rate = float(conv.config.output_rate_hz)
    f = options.samples_per_frame
    speed = options.speed if options.pace == "realtime" else 1.0
    columns = wire_columns(conv.output, options.format, options.binary_float)
    fbytes = frame_bytes_estimate(columns, options.format, f)
    if fbytes > MAX_FRAME_BYTES:
        raise _option_error("samples_per_frame", f"frames of {f} samples would have about {fbytes} bytes; "
                                                 f"at most {MAX_FRAME_BYTES} (fewer samples or columns)")
    interval = f / (rate * speed)
    if options.pace == "realtime" and interval < MIN_FRAME_INTERVAL_S:
        need = math.ceil(MIN_FRAME_INTERVAL_S * rate * speed)
        raise _option_error("samples_per_frame", f"a frame every {interval * 1e3:.3g} ms at {rate:g} Hz x "
                                                 f"{speed:g}; real-time frames are at least "
                                                 f"{MIN_FRAME_INTERVAL_S * 1e3:g} ms apart: use >= {need}")
    by_bytes = max(2, MAX_QUEUE_BYTES // fbytes)
    if options.queue_frames is not None:
        if options.queue_frames > by_bytes:
            detail = (f"{options.queue_frames} frames of about {fbytes} bytes exceed the "
                      f"{MAX_QUEUE_BYTES}-byte queue; at most {by_bytes}")
            raise _option_error("queue_frames", detail)
        queue = options.queue_frames
    else:
        span = math.ceil(DEFAULT_QUEUE_SPAN_S * rate / f)  # one second of stream time
        queue = max(2, min(MAX_QUEUE_FRAMES, by_bytes, max(MIN_QUEUE_FRAMES, span)))
    try:
        # a crowd of one scenario (ScenarioCache: one conversion for every seed) computes each
        # block's motion once
        sim = start_simulation(conv, share_motion=True)
    except ScenarioError as exc:
        raise CloseRequest.from_problem(nest_problem(scenario_problem(exc), "/scenario")) from None
    source = FrameSource(sim, columns, options.format, f, metrics.samples.inc)
    plan = StreamPlan(stream_id=uuid.uuid4().hex, converted=conv, options=options, columns=columns,
                      n_samples=sim.n_samples, rate_hz=rate, n_frames=source.n_frames, queue_frames=queue,
                      frame_bytes=fbytes)
    return plan, source, source.prime(queue)


def start_message(plan: StreamPlan) -> dict[str, Any]:
    o = plan.options
    msg: dict[str, Any] = {
        "type": "start", "stream_id": plan.stream_id, "model_version": MODEL_VERSION,
        "scenario_version": SCENARIO_VERSION, "seed": plan.converted.seed, "output_rate_hz": plan.rate_hz,
        "n_samples": plan.n_samples, "n_frames": plan.n_frames, "samples_per_frame": o.samples_per_frame,
        "frame_period_s": plan.frame_period_s, "format": o.format, "pace": o.pace,
        "speed": plan.speed if plan.realtime else None,
        "frame_interval_s": plan.frame_interval_s if plan.realtime else None,
        "deadline": "t0 + paused + (first_sample + n) / (output_rate_hz * speed)" if plan.realtime else None,
        "policy": o.policy if plan.realtime else "backpressure",
        "queue_frames": plan.queue_frames, "max_lag_s": plan.max_lag_s if plan.realtime else None,
        "heartbeat_s": o.heartbeat_s,
        "columns": [c.describe() for c in plan.columns],
    }
    if o.format == "binary":
        msg["binary"] = binary_layout(plan.columns)
    return msg


async def _control(websocket: WebSocket, stream: Stream) -> None:
    """Read control messages until the client goes (Gone) or breaks the protocol."""
    while True:
        doc = parse_object(await receive(websocket, CONTROL_MESSAGE_BYTES), "a control message")
        kind = doc.get("type")
        extra = sorted(set(doc) - {"type", "id"})
        if extra or kind not in ("pause", "resume", "stop", "ping"):
            # the type first: which members are known depends on it
            bad_type = kind not in ("pause", "resume", "stop", "ping")
            if not bad_type:
                what = f"unknown member {extra[0]!r}"
            elif kind == "start":
                what = "the stream has started already"
            else:
                what = f"unknown control message type {kind!r}"
            pointer = "/type" if bad_type else f"/{escape_pointer_token(extra[0])}"
            detail = f"{what}; control messages are pause, resume, stop and ping (with an optional id)"
            raise CloseRequest.from_problem(ProblemError(422, "invalid-message", f"{pointer}: {detail}",
                                                         [FieldError(detail=detail, pointer=pointer)]))
        if kind == "pause":
            await stream.pause()
        elif kind == "resume":
            await stream.resume()
        elif kind == "stop":
            stream.stop()
        else:
            await stream.send_json({"type": "pong", "id": doc.get("id"), "samples_sent": stream.samples_sent})


async def serve_stream(
    websocket: WebSocket, settings: Settings, metrics: Metrics, engine: StreamEngine, going_away: GoingAway
) -> None:
    """Everything after ``accept`` (the caller holds the stream slot)."""
    farewell: ShutdownMessage = {}
    await run_session(websocket, _serve(websocket, settings, metrics, engine, farewell), log, "stream",
                      going_away, farewell)


async def _serve(websocket: WebSocket, settings: Settings, metrics: Metrics, engine: StreamEngine,
                 farewell: ShutdownMessage) -> None:
    first = await first_message(websocket, settings.max_message_bytes, "start message")
    scenario, options = parse_start(parse_object(first, "the start message"))
    plan, source, first_frames = await engine.admit(partial(prepare, scenario, options, settings, metrics,
                                                                  engine.scenarios))
    # this frame lives as long as the stream: it keeps no reference to the start message, its
    # parsed scenario or the first queue's frames (once sent, ~57 kB a 1 kHz stream held to its end)
    del first, scenario
    send = Sender(websocket)
    stream = Stream(plan, source, send, metrics, engine.request, engine.dispatcher(), send.nowait)
    outcome: dict[str, Any] = {}
    try:
        engine.start(stream, first_frames)  # the pump keeps it going from here
        del first_frames
        await send(orjson.dumps(start_message(plan)).decode())
        farewell["end"] = lambda: orjson.dumps(stream.end_message("shutdown")).decode()
        async with anyio.create_task_group() as tg:
            async def run_sender() -> None:
                try:
                    outcome["reason"] = await stream.run()
                except (CloseRequest, Gone) as exc:
                    outcome["exc"] = exc
                finally:
                    tg.cancel_scope.cancel()

            async def run_receiver() -> None:
                try:
                    await _control(websocket, stream)
                except (CloseRequest, Gone) as exc:
                    outcome.setdefault("exc", exc)
                    tg.cancel_scope.cancel()

            def give_up() -> None:
                log.info("stream %s: the client took no message for %g s; giving up", plan.stream_id,
                         STALL_TIMEOUT_S)
                outcome.setdefault("exc", Gone())
                tg.cancel_scope.cancel()

            tg.start_soon(run_receiver)
            tg.start_soon(watchdog, send, give_up)
            tg.start_soon(run_sender)
    finally:
        engine.remove(stream)
    exc = outcome.get("exc")
    if exc is not None:
        raise exc
    await close_with(websocket, CloseRequest(NORMAL, outcome["reason"]),
                     orjson.dumps(stream.end_message(outcome["reason"])).decode())
