"""Content negotiation: the batch format from ``?format=`` or the Accept header."""

from __future__ import annotations

from service.formats import FORMATS, Format
from service.problems import ProblemError

MAX_ECHO_CHARS = 200  # of the client's Accept header quoted back in a 406 (it may be 20 KB)

# media range -> format; the first entry for a format is its canonical type.
ACCEPTED: dict[str, Format] = {
    "application/json": "json",
    "text/csv": "csv",
    "application/x-ndjson": "ndjson",
    "application/ndjson": "ndjson",
    "application/jsonl": "ndjson",
    "application/x-jsonlines": "ndjson",
    "application/x-npy": "npy",
    "application/octet-stream": "npy",
    "application/*": "json",
    "text/*": "csv",
    "*/*": "json",
}


def _q(params: list[str]) -> float:
    for p in params:
        k, _, v = p.partition("=")
        if k.strip().lower() == "q":
            try:
                return max(0.0, min(1.0, float(v)))
            except ValueError:
                return 0.0
    return 1.0


def negotiate(format_param: str | None, accept: str | None) -> Format:
    """``format_param`` wins; else the acceptable media range with the highest q (the
    first listed among equals); no Accept header means JSON; nothing producible is a 406."""
    if format_param is not None:
        return format_param  # type: ignore[return-value]  # validated as a Format by FastAPI
    if accept is None or not accept.strip():
        return "json"
    best: tuple[float, int, Format] | None = None
    for i, item in enumerate(accept.split(",")):
        media, *params = [x.strip() for x in item.split(";")]
        fmt = ACCEPTED.get(media.lower())
        q = _q(params)
        if fmt is None or q <= 0:
            continue
        if best is None or q > best[0]:
            best = (q, i, fmt)
    if best is None:
        shown = accept if len(accept) <= MAX_ECHO_CHARS else accept[:MAX_ECHO_CHARS] + "..."
        raise ProblemError(406, "not-acceptable",
                           f"cannot produce any of {shown!r}; this endpoint produces "
                           + ", ".join(sorted({m for m, f in ACCEPTED.items() if '*' not in m}))
                           + f" (or ?format= one of {', '.join(FORMATS)})")
    return best[2]
