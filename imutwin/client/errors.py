"""The one exception of the client: an RFC 9457 problem (or the lack of any answer)."""

from __future__ import annotations

import json
from typing import Any

PROBLEM_JSON = "application/problem+json"


class ImutwinError(Exception):
    """An error the service reported, or a failure to reach it.

    From a problem details answer (``application/problem+json``, RFC 9457; the types are the
    table in docs/api.md): ``status``, ``type`` (``urn:imutwin:problem:...``), ``title``,
    ``detail``, ``instance``, ``pointer`` (a JSON pointer into what was sent, for validation
    errors: the first of ``errors``), ``errors`` (every bad field: ``{"pointer" or
    "parameter", "detail", "code"}``) and ``problem`` (the whole document, extra members
    included). Another answer (a proxy's HTML page) gets ``type`` ``about:blank`` and the
    start of its body as ``detail``.

    No answer at all (connection refused, a timeout, a WebSocket dropped mid-stream):
    ``status`` is None, ``type`` is None and ``__cause__`` is the transport's exception.
    """

    def __init__(self, status: int | None, type: str | None, title: str, detail: str = "", *,
                 instance: str | None = None, pointer: str | None = None,
                 errors: list[dict[str, Any]] | None = None, problem: dict[str, Any] | None = None) -> None:
        self.status = status
        self.type = type
        self.title = title
        self.detail = detail
        self.instance = instance
        self.pointer = pointer
        self.errors = list(errors or [])
        self.problem = dict(problem or {})
        super().__init__(str(self))

    def __str__(self) -> str:
        head = f"{self.status} {self.title}" if self.status is not None else self.title
        return f"{head}: {self.detail}" if self.detail else head

    @property
    def kind(self) -> str | None:
        """The problem type's last part (``invalid-scenario``), None if not an imutwin type."""
        prefix = "urn:imutwin:problem:"
        return self.type[len(prefix):] if self.type and self.type.startswith(prefix) else None

    @classmethod
    def from_problem(cls, doc: dict[str, Any], status: int | None = None) -> ImutwinError:
        """From a problem details document (an HTTP body, or a WebSocket ``error`` message's
        ``problem``)."""
        st = doc.get("status", status)
        return cls(int(st) if isinstance(st, int) else status, str(doc.get("type", "about:blank")),
                   str(doc.get("title", "")), str(doc.get("detail", "")), instance=doc.get("instance"),
                   pointer=doc.get("pointer"), errors=doc.get("errors") if isinstance(doc.get("errors"), list)
                   else None, problem=doc)

    @classmethod
    def from_response(cls, status: int, reason: str, content_type: str, body: bytes) -> ImutwinError:
        """From an HTTP error answer: its problem details if it is one, else what it says."""
        if content_type.split(";")[0].strip().lower() in (PROBLEM_JSON, "application/json"):
            try:
                doc = json.loads(body)
            except ValueError:
                doc = None
            if isinstance(doc, dict) and ("type" in doc or "title" in doc):
                return cls.from_problem(doc, status)
        text = body[:500].decode("utf-8", "replace").strip()
        return cls(status, "about:blank", reason or "HTTP error", text)

    @classmethod
    def transport(cls, what: str, exc: BaseException) -> ImutwinError:
        """No (complete) answer: ``what`` was being done; chain it ``from exc``."""
        return cls(None, None, f"{what} failed", f"{type(exc).__name__}: {exc}")
