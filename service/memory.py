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


# The young generation's threshold in a serving process (Python's default: 700). Each
# stream frame allocates about one tracked container, and with the default a full collection
# - over every stream's objects, 140-190 ms at 500 streams on one worker - came every ~7 s:
# frames due during it arrive that late (enough for the p99 of 1,000 streams). Measured
# (bench/bench_streams.py's scenario, one worker, 500 streams of 40 s, alternating):
# 700 -> 908-927 collections (6 full), 0.87-0.94 s of collection, p99 12.6-25.4 ms;
# 10,000 -> 53 (none full), 0.21 s, p99 15.4 ms; the older generations keep their default
# cadence relative to it (a full collection every ~1M allocations, ~80 s at that load), so
# cyclic garbage (~32 kB a finished stream session, measured: exceptions' tracebacks) is
# still collected within minutes. docs/adr/0008, "Revised (2026-12-17, third)".
SERVING_GC_THRESHOLD = 10_000


def settle_for_serving() -> None:
    """Before a serving process takes connections: everything alive at startup (modules,
    numpy, scipy, the app) out of the collector's reach (``gc.freeze``: full collections over
    it took 44-257 ms at 500 streams), and the young generation's threshold raised to
    ``SERVING_GC_THRESHOLD``. ``imutwin serve`` and each of its workers call it; a library
    user's process (and the test suite) keeps Python's defaults."""
    gc.freeze()
    _, older, oldest = gc.get_threshold()
    gc.set_threshold(SERVING_GC_THRESHOLD, older, oldest)

