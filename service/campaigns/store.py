"""A campaign's files, in its output folder (a local path or any fsspec URL).

    <root>/_manifest.json  the spec, the model version, every unit's seeds, sweep values and
                           drawn parameters (the truth), and each unit's status
    <root>/_status.json    the live state: running/complete/cancelled/failed, progress, the
                           owner's heartbeat, errors (rewritten atomically, a few times a second)
    <root>/_cancel         present: cancel requested (any process may create it; the owner polls)
    <root>/unit=K/part-PPPPP.parquet   the dataset (hive-partitioned by unit)

Names starting with ``_`` are not part of the dataset for pyarrow, pandas, polars and
Spark (the ``_SUCCESS``/``_metadata`` convention), so the folder reads as a dataset as is.
The state lives in files, not in one process's memory, so any service worker process (or a
CLI in another shell) reads the same status and can cancel a campaign it does not run.
Every JSON file is written to a temporary name and renamed: a reader sees the old or the new
document, never half of one.
"""

from __future__ import annotations

import json
import secrets
import time
from collections.abc import Mapping
from typing import Any

MANIFEST = "_manifest.json"
STATUS = "_status.json"
CANCEL = "_cancel"
HEARTBEAT_S = 2.0  # the owner rewrites _status.json at least this often while it runs
STALE_S = 30.0  # a running status whose heartbeat is older than this has lost its owner
ACTIVE_STATES = ("queued", "running")


class CampaignStore:
    """Reading and writing one campaign's folder ``root`` (fsspec)."""

    def __init__(self, root: str, storage_options: Mapping[str, Any] | None = None) -> None:
        import fsspec

        self.root = root.rstrip("/")
        self.storage_options = dict(storage_options or {})
        self.fs, self.path = fsspec.core.url_to_fs(self.root, **self.storage_options)

    def _p(self, name: str) -> str:
        return f"{self.path}/{name}"

    def write_json(self, name: str, doc: Any) -> None:
        self.fs.makedirs(self.path, exist_ok=True)
        tmp = self._p(f".tmp-{secrets.token_hex(6)}-{name}")
        with self.fs.open(tmp, "wb") as f:
            f.write(json.dumps(doc, indent=1, allow_nan=False).encode())
        self.fs.mv(tmp, self._p(name))

    def read_json(self, name: str) -> Any | None:
        try:
            with self.fs.open(self._p(name), "rb") as f:
                return json.loads(f.read())
        except FileNotFoundError:
            return None

    def exists(self, name: str = MANIFEST) -> bool:
        return bool(self.fs.exists(self._p(name)))

    def request_cancel(self) -> None:
        self.fs.makedirs(self.path, exist_ok=True)
        with self.fs.open(self._p(CANCEL), "wb") as f:
            f.write(b"cancel requested\n")

    def clear_cancel(self) -> None:
        if self.cancel_requested():
            self.fs.rm(self._p(CANCEL))

    def cancel_requested(self) -> bool:
        return self.exists(CANCEL)

    def remove_unit(self, unit_dir: str) -> None:
        """Delete a unit's folder (an unfinished unit of a cancelled or failed campaign)."""
        import fsspec

        _, p = fsspec.core.url_to_fs(unit_dir, **self.storage_options)
        if self.fs.exists(p):
            self.fs.rm(p, recursive=True)

    def status(self, now: float | None = None) -> dict[str, Any] | None:
        """The status document, with ``state`` ``interrupted`` when the owner stopped
        beating (a process killed mid-campaign: nobody will finish it)."""
        doc = self.read_json(STATUS)
        if doc is None:
            return None
        now = time.time() if now is None else now
        if doc.get("state") in ACTIVE_STATES and now - float(doc.get("heartbeat_unix", 0)) > STALE_S:
            doc = {**doc, "state": "interrupted"}
        return dict(doc)
