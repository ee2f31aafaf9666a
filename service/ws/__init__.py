"""The WebSocket side of the service: sample streams (``/v1/streams``) and register-level
devices (``/v1/devices/{chip}``); the routes are ``service.routes.streams`` and
``service.routes.devices``.

* :mod:`service.ws.messages` - the first messages (``start``, ``open``) and their validation;
* :mod:`service.ws.frames` - the wire layout of stream frames (binary header, columns, JSON);
* :mod:`service.ws.engine` - block generation shared by all streams, and the paced sender;
* :mod:`service.ws.stream_session` - one stream connection after ``accept``;
* :mod:`service.ws.devices` - a device session's requests (JSON and compact binary);
* :mod:`service.ws.common` - close codes, error messages, handshake checks, message limits;
* :mod:`service.ws.server` - the uvicorn WebSocket options (per-message deflate on request).

The protocols are documented in ``openapi/asyncapi.yaml`` and ``docs/websocket.md``.
Nothing here runs at import.
"""
