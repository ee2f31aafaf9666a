"""Giving memory back when the service goes quiet.

A batch holds tens of megabytes while it streams (its prefetched blocks and encoded chunks);
when it ends, Python frees them, but glibc's allocator keeps the freed pages in the process
(RSS stays at the peak: bench/soak.py measured 300 MB -> 500 MB after stalled and aborted
downloads had all gone, with Python's own heap back at its start). :func:`trim_heap` hands
free pages back to the kernel (``malloc_trim(0)``); :class:`IdleTrimmer` calls it once the
batches have been idle for a while, at most every ``min_interval_s``, so a busy server never
pays for it and a quiet one does not keep its peak.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import time
from collections.abc import Callable
from functools import cache


@cache
def _malloc_trim() -> Callable[[int], int] | None:
    name = ctypes.util.find_library("c")
    if name is None:  # pragma: no cover - not a glibc system
        return None
    fn = getattr(ctypes.CDLL(name), "malloc_trim", None)  # glibc only (musl has none)
    if fn is None:  # pragma: no cover
        return None
    fn.argtypes, fn.restype = [ctypes.c_size_t], ctypes.c_int
    return fn


def trim_heap() -> bool:
    """Collect reference cycles (aborted responses leave some), then return the allocator's
    free pages to the kernel. True if the C library can (glibc), else only the collection ran."""
    gc.collect()
    return release_free_pages()


def release_free_pages() -> bool:
    """Return the allocator's free pages to the kernel, without a collection (none of the
    GIL-holding pause a full collection over many live streams takes). True on glibc."""
    fn = _malloc_trim()
    if fn is None:  # pragma: no cover - not glibc
        return False
    fn(0)  # a ctypes call: the GIL is released while glibc walks its arenas
    return True


class IdleTrimmer:
    """Calls ``trim`` when told the service went idle, at most every ``min_interval_s``."""

    def __init__(self, trim: Callable[[], object] = trim_heap, min_interval_s: float = 10.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.trim, self.min_interval_s, self.clock = trim, min_interval_s, clock
        self._last = -float("inf")
        self.runs = 0

    def idle(self) -> None:
        now = self.clock()
        if now - self._last >= self.min_interval_s:
            self._last = now
            self.runs += 1
            self.trim()
