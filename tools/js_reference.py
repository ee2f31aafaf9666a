"""What the JavaScript client's tests (clients/js/test) compare with, computed here by the
service's own code: the core's batch of a scenario, binary and JSON stream frames as
service/ws/frames.py encodes them, NPY files as numpy writes them, and numpy's reading of an
NPY file the JavaScript client wrote. Generated at test time, never committed.

    python tools/js_reference.py batch SCENARIO.json OUT.json     # the core's columns
    python tools/js_reference.py frames SCENARIO.json OUT_DIR N   # frames of N samples
    python tools/js_reference.py npy SCENARIO.json OUT_DIR        # numpy's .npy (1.0, 2.0)
    python tools/js_reference.py all SCENARIO.json OUT_DIR N      # the three above, in OUT_DIR
    python tools/js_reference.py load-npy FILE.npy OUT.json       # numpy reads a file

JSON floats are Python's repr (shortest round trip): JavaScript's JSON.parse gives the same
doubles, so the tests compare bit for bit.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from sim_core.simulation import SampleBlock


def core(path: str) -> tuple[Any, SampleBlock]:
    """The scenario converted as the service converts it, and the core's batch of it."""
    from service.batch import convert  # imported here: load-npy needs numpy only
    from service.convert import parse_scenario
    from sim_core.simulation import run

    conv = convert(parse_scenario(Path(path).read_text()))
    return conv, run(conv.config, seed=conv.seed, fields=conv.output.block_fields)


def records(conv: Any, block: SampleBlock) -> np.ndarray:
    """The NPY batch's records (service.formats.NpyEncoder)."""
    out = np.empty(block.n, dtype=conv.output.numpy_dtype())
    for c in conv.output.columns:
        out[c.name] = c.get(block)
    return out


def columns_json(arr: np.ndarray) -> dict[str, Any]:
    names = list(arr.dtype.names or ())
    return {"names": names, "dtypes": [arr.dtype[n].str for n in names],
            "columns": {n: arr[n].tolist() for n in names}}


def cmd_batch(scenario: str, out: str) -> None:
    conv, block = core(scenario)
    doc = columns_json(records(conv, block))
    doc["seed"] = conv.seed
    doc["output_rate_hz"] = float(conv.config.output_rate_hz)
    Path(out).write_text(json.dumps(doc))


def cmd_frames(scenario: str, out_dir: str, per_frame: str) -> None:
    from service.ws.frames import FrameBuffer, wire_columns

    conv, block = core(scenario)
    n, k = block.n, int(per_frame)
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    manifest: dict[str, Any] = {}
    for fmt, float_type in (("binary", "float64"), ("binary", "float32"), ("json", "float64")):
        cols = wire_columns(conv.output, fmt, float_type)
        buf = FrameBuffer(cols, fmt, k, n)  # the frames a stream of this run sends
        buf.append(block)
        frames = []
        while buf.frames:
            seq, first, m, payload = buf.take()
            last = first + m == n
            name = f"{fmt}-{float_type}-{seq}.{'bin' if fmt == 'binary' else 'json'}"
            if isinstance(payload, bytes):
                (root / name).write_bytes(payload)
            else:
                (root / name).write_text(payload)
            frames.append({"file": name, "seq": seq, "first_sample": first, "n": m, "last": last})
        # what each column is on the wire: the core's values in the wire dtype, as Python floats
        expected = {c.name: c.source.get(block).astype(c.dtype).tolist() for c in cols}
        manifest[f"{fmt}-{float_type}"] = {"columns": [c.describe() for c in cols], "frames": frames,
                                           "expected": expected}
    (root / "manifest.json").write_text(json.dumps(manifest))


def cmd_npy(scenario: str, out_dir: str) -> None:
    conv, block = core(scenario)
    rec = records(conv, block)
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    for version in ((1, 0), (2, 0)):
        with (root / f"batch-v{version[0]}.npy").open("wb") as f:
            np.lib.format.write_array(f, rec, version=version, allow_pickle=False)
    # a plain (N, 6) counts matrix, big-endian: what analyze also reads
    counts = np.stack([rec[f"{s}_{a}_counts"] for s in ("accel", "gyro") for a in "xyz"], axis=1)
    np.save(root / "counts-be.npy", counts.astype(">i2"), allow_pickle=False)
    (root / "expected.json").write_text(json.dumps({**columns_json(rec), "counts": counts.tolist()}))


def cmd_load_npy(path: str, out: str) -> None:
    arr = np.load(path, allow_pickle=False)
    Path(out).write_text(json.dumps(columns_json(arr)))


def cmd_all(scenario: str, out_dir: str, per_frame: str) -> None:
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    cmd_batch(scenario, str(Path(out_dir) / "batch.json"))
    cmd_frames(scenario, str(Path(out_dir) / "frames"), per_frame)
    cmd_npy(scenario, str(Path(out_dir) / "npy"))


COMMANDS = {"all": cmd_all, "batch": cmd_batch, "frames": cmd_frames, "npy": cmd_npy,
            "load-npy": cmd_load_npy}

if __name__ == "__main__":
    COMMANDS[sys.argv[1]](*sys.argv[2:])
