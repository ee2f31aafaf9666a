"""service.memory: freed pages go back to the kernel when the batches go idle."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import anyio
import pytest

from service.limits import BatchGate
from service.memory import IdleTrimmer

# Run in a fresh interpreter: in a long test session the heap already has free holes that the
# allocations below would reuse, so what a trim returns depends on the tests that ran before.
_PROBE = """
import re, sys
from service.memory import trim_heap

def rss_mb():
    with open("/proc/self/status") as f:
        return int(re.search(r"VmRSS:\\s+(\\d+)", f.read()).group(1)) / 1024

# 3000 x 64 KiB (under glibc's mmap threshold, so on the heap), each followed by a small object
# that stays alive: freeing the big ones leaves holes the heap cannot shrink past (the pattern
# of a batch's chunks among long-lived objects). RSS keeps them until trimmed.
big, keep = [], []
for _ in range(3000):
    big.append(bytearray(64 * 1024))
    keep.append(bytearray(64))
del big
held = rss_mb()
ok = trim_heap() if sys.argv[1] == "trim" else True
print(ok, held, rss_mb(), len(keep))
"""


def _probe(mode: str) -> tuple[bool, float, float]:
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True, timeout=120,
                         check=True, cwd=Path(__file__).resolve().parents[1]).stdout.split()
    return out[0] == "True", float(out[1]), float(out[2])


def test_trim_heap_returns_freed_pages_to_the_kernel():
    ok, held, after = _probe("trim")
    assert ok, "not glibc: malloc_trim is missing"
    # ~190 MB were freed; at least half of it must leave the process (measured: all but ~1 MB)
    assert held - after > 90, (held, after)
    _, held, after = _probe("none")  # the control: without the trim the freed pages stay
    assert held - after < 20, (held, after)


def test_idle_trimmer_runs_at_most_once_per_interval():
    now = [100.0]
    calls = []
    t = IdleTrimmer(trim=lambda: calls.append(now[0]), min_interval_s=10.0, clock=lambda: now[0])
    t.idle()
    now[0] += 3.0
    t.idle()  # too soon
    now[0] += 7.0
    t.idle()
    assert calls == [100.0, 110.0] and t.runs == 2


@pytest.mark.parametrize("slots", [1, 2])
def test_the_gate_calls_on_idle_when_its_last_batch_ends(slots):
    idle = []

    async def main() -> None:
        gate = BatchGate(slots, 0.1, on_idle=lambda: idle.append(gate.held))
        for _ in range(slots):
            await gate.acquire()
        for _ in range(slots - 1):
            gate.release()
        assert idle == []  # batches still running
        gate.release()

    anyio.run(main)
    assert idle == [0]


def test_a_serving_process_freezes_startup_and_collects_the_young_less_often():
    # in a fresh interpreter: the settings are process-wide (the test session keeps Python's)
    probe = ("import gc, json; from service.memory import settle_for_serving; before = gc.get_threshold(); "
             "settle_for_serving(); print(json.dumps([before, gc.get_threshold(), gc.get_freeze_count()]))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120,
                         cwd=Path(__file__).resolve().parent.parent, check=True)
    import json

    from service.memory import SERVING_GC_THRESHOLD

    before, after, frozen = json.loads(out.stdout)
    assert before[0] == 700 and after == [SERVING_GC_THRESHOLD, *before[1:]]
    assert frozen > 10_000  # what was alive (the interpreter's and the imported modules' objects) is frozen
