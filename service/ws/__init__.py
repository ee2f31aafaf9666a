"""The WebSocket side of the service: sample streams (``/v1/streams``) and register-level
devices (``/v1/devices/{chip}``).

* :mod:`service.ws.frames` - the wire layout of stream frames (binary header, columns, JSON);
* :mod:`service.ws.engine` - block generation shared by all streams, and the paced sender;
* :mod:`service.ws.devices` - a device session's messages (JSON and compact binary);
* :mod:`service.ws.common` - close codes, error messages, handshake checks, message limits;
* :mod:`service.ws.server` - the uvicorn WebSocket options (per-message deflate opt-in).

The protocols are documented in ``openapi/asyncapi.yaml`` and ``docs/websocket.md``.
Nothing here runs at import.
"""
