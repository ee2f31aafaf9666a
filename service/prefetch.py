"""Generate simulation blocks ahead of the encoder, in a thread of their own.

The encoder (and the socket writes behind it) then overlap with the simulation instead of
waiting for it: numpy and scipy release the GIL in their loops, so on two cores the two
stages run largely in parallel. The queue is bounded (``depth`` blocks), so memory stays
bounded however slowly the client reads; :meth:`close` (or garbage collection of the
consumer) stops the producer: it finishes the item it is computing, drops the queued
ones and exits (the REST response closes it when it ends, whichever way it ends:
service/routes/simulations.py).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import Generic, TypeVar

T = TypeVar("T")
_END = object()
_PUT_POLL_S = 0.1
_ABANDON_S = 600.0  # a consumer that takes nothing for this long has gone away


class _Failure:
    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


class Prefetch(Generic[T]):
    """An iterator over ``source`` whose items are produced by a background thread."""

    def __init__(self, source: Iterable[T], depth: int = 8, name: str = "imutwin-prefetch") -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._source = source
        self._queue: queue.Queue[object] = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._done = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _put(self, item: object) -> bool:
        waited = 0.0
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=_PUT_POLL_S)
                return True
            except queue.Full:
                waited += _PUT_POLL_S
                if waited >= _ABANDON_S:
                    self._stop.set()
        return False

    def _run(self) -> None:
        try:
            for item in self._source:
                if not self._put(item):
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            self._put(_Failure(exc))
            return
        finally:
            # the source (a simulation: its state and precomputed arrays) goes with the thread,
            # not with whatever still refers to this object (a response in a reference cycle)
            self._source = ()
            if self._stop.is_set():
                self._drain()
                self._queue.put_nowait(_END)  # a consumer blocked in get() ends too (just drained)
        self._put(_END)

    def _drain(self) -> None:
        """Drop the queued items (their memory), from either side."""
        while True:
            try:
                self._queue.get_nowait()
            except queue.Empty:
                return

    def __iter__(self) -> Iterator[T]:
        return self

    def __next__(self) -> T:
        if self._done:
            raise StopIteration
        item = self._queue.get()
        if item is _END:
            self._done = True
            raise StopIteration
        if isinstance(item, _Failure):
            self._done = True
            raise item.exc
        return item  # type: ignore[return-value]

    def close(self) -> None:
        """Stop the producer (it finishes the item it is computing, then exits) and drop the
        queued items. Safe from any thread, more than once."""
        self._stop.set()
        self._done = True
        self._drain()

    @property
    def running(self) -> bool:
        """True while the producer thread is alive."""
        return self._thread.is_alive()

    def __del__(self) -> None:
        stop = getattr(self, "_stop", None)  # absent if __init__ refused its arguments
        if stop is not None:
            stop.set()
