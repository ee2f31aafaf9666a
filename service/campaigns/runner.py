"""Running a campaign plan on Dask distributed (docs/adr/0006-campaigns-on-dask.md).

The driver (this module: the CLI process, or a thread of the service worker that accepted
the campaign) submits one task per piece, :func:`sim_core.campaign.run_piece`; a unit's
pieces form a chain (each takes the previous one's result, the carried state at its first
block), so different units run side by side and one unit moves from worker to worker with
its state. Workers write the Parquet files; only the small piece results come back. When a
unit's last piece is done the driver publishes it (hidden piece names -> ``part-*``) and only
then records it complete in ``_status.json``; the manifest is written at the start (every
unit pending) and at the end (every unit's final status).

A worker that dies mid-piece is Dask's business: the scheduler runs the piece again on
another worker (and any piece whose result died with it), up to
``distributed.scheduler.allowed-failures`` times; the same inputs write the same file.
Cancelling (the ``cancel`` marker, or ``should_cancel``) releases every task not yet run,
deletes the unfinished units' folders and leaves every published unit as it is.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from service.campaigns.plan import CampaignPlan
from service.campaigns.store import HEARTBEAT_S, MANIFEST, STATUS, CampaignStore
from service.schemas.campaign import CAMPAIGN_VERSION
from service.schemas.scenario import SCENARIO_VERSION
from sim_core import MODEL_VERSION
from sim_core.campaign import PieceResult, PieceTask, part_path, publish_unit, run_piece, unit_dir

PieceFn = Callable[[PieceTask, PieceResult | None], PieceResult]
UNITS_IN_FLIGHT_MIN = 16
UNITS_IN_FLIGHT_PER_THREAD = 4
STATUS_EVERY_S = 0.5  # progress is written at most this often (and at every state change)
CANCEL_POLL_S = 0.25


def _now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


@contextmanager
def dask_client(scheduler: str | None = None, n_workers: int | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: of the scheduler at ``scheduler`` (``tcp://host:8786``), or
    of an in-process ``LocalCluster`` of ``n_workers`` single-threaded worker processes
    (default: one per core), closed on exit."""
    from distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler, timeout="30s")
        try:
            yield client
        finally:
            client.close()
        return
    n = n_workers or os.cpu_count() or 1
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0",
                      silence_logs=40) as cluster, Client(cluster) as client:
        yield client


def manifest(plan: CampaignPlan, campaign_id: str, root: str,
             unit_status: Mapping[int, str]) -> dict[str, Any]:
    """The manifest document: everything needed to interpret (and reproduce) the dataset."""
    spec = plan.spec
    return {
        "campaign": campaign_id,
        "campaign_version": CAMPAIGN_VERSION,
        "scenario_version": SCENARIO_VERSION,
        "model_version": MODEL_VERSION,
        "created": _now_iso(),
        "output": root,
        "spec": plan.document,
        "sweep": spec.sweep.model_dump(mode="json"),
        "dataset": {"format": "parquet", "partitioning": "hive", "partition": "unit",
                    "dtype": spec.output.dtype, "compression": spec.output.compression,
                    "columns": [{"name": "sample", "unit": "1", "type": "int64"}]
                    + [{"name": c.name, "unit": plan.column_units[c.name]} for c in plan.columns]
                    + [{"name": p.name, "type": p.arrow_type, "sweep": True} for p in plan.params]},
        "variants": [{"variant": v.index, "params": v.params,
                      "overrides": [{"pointer": o.pointer, "value": o.value} for o in v.overrides],
                      "scenario": plan.variant_scenarios[v.index]} for v in plan.variants],
        "units": [{"unit": u.spec.unit, "variant": u.spec.variant, "unit_seed": u.spec.unit_seed,
                   "seed": u.spec.seed, "params": u.params, "n_samples": u.n_samples,
                   "output_rate_hz": float(u.converted.config.output_rate_hz), "pieces": len(u.pieces),
                   "path": f"unit={u.spec.unit}", "drawn": u.drawn,
                   "status": unit_status.get(u.spec.unit, "pending")} for u in plan.units],
    }


@dataclass
class Progress:
    """What _status.json says, kept by the driver."""

    campaign_id: str
    root: str
    units_total: int
    pieces_total: int
    samples_total: int
    state: str = "running"
    units_done: int = 0
    pieces_done: int = 0
    samples_done: int = 0
    complete: list[int] = field(default_factory=list)
    failed: list[int] = field(default_factory=list)
    errors: list[dict[str, Any]] = field(default_factory=list)
    started: str = field(default_factory=_now_iso)
    finished: str | None = None

    def document(self) -> dict[str, Any]:
        return {"id": self.campaign_id, "state": self.state, "output": self.root,
                "units_total": self.units_total, "units_done": self.units_done,
                "units_failed": len(self.failed), "pieces_total": self.pieces_total,
                "pieces_done": self.pieces_done, "samples_total": self.samples_total,
                "samples_done": self.samples_done, "complete_units": sorted(self.complete),
                "errors": self.errors[:100], "started": self.started, "finished": self.finished,
                "updated": _now_iso(), "heartbeat_unix": time.time(),
                "owner": {"host": socket.gethostname(), "pid": os.getpid()},
                "model_version": MODEL_VERSION}


class StatusWriter:
    """_status.json, rewritten when asked (at most every ``STATUS_EVERY_S`` unless forced) and
    at least every ``HEARTBEAT_S`` by a thread, which also polls the cancel marker."""

    def __init__(self, store: CampaignStore, progress: Progress,
                 on_write: Callable[[dict[str, Any]], None] | None,
                 should_cancel: Callable[[], bool] | None, on_cancel: Callable[[], None]) -> None:
        self.store, self.progress = store, progress
        self._on_write, self._should_cancel, self._on_cancel = on_write, should_cancel, on_cancel
        self._lock = threading.Lock()
        self._last = 0.0
        self.cancelled = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name=f"campaign-{progress.campaign_id}",
                                        daemon=True)

    def start(self) -> None:
        self.write(force=True)
        self._thread.start()

    def write(self, force: bool = False) -> None:
        with self._lock:
            now = time.monotonic()
            if not force and now - self._last < STATUS_EVERY_S:
                return
            doc = self.progress.document()
            self.store.write_json(STATUS, doc)
            self._last = now
        if self._on_write is not None:
            self._on_write(doc)

    def _beat(self) -> None:
        next_beat = time.monotonic() + HEARTBEAT_S
        while not self._stop.wait(CANCEL_POLL_S):
            asked = self._should_cancel is not None and self._should_cancel()
            if not self.cancelled.is_set() and (asked or self.store.cancel_requested()):
                self.cancelled.set()
                self._on_cancel()
            if time.monotonic() >= next_beat:
                self.write(force=True)
                next_beat = time.monotonic() + HEARTBEAT_S

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def run_campaign(
    plan: CampaignPlan,
    root: str,
    *,
    client: Any,
    campaign_id: str,
    storage_options: Mapping[str, Any] | None = None,
    on_status: Callable[[dict[str, Any]], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
    piece_fn: PieceFn = run_piece,
    resume: bool = False,
) -> dict[str, Any]:
    """Run every unit of ``plan`` into the dataset at ``root`` on the Dask ``client``; the
    final status document. ``on_status`` sees every status written (progress);
    ``piece_fn`` is the task each piece runs (``run_piece``; a test wraps it). With
    ``resume``, a folder holding the same campaign (same spec and model version) goes on
    where it stopped: units whose every piece is published are kept, the others run again."""
    from distributed import as_completed

    so = dict(storage_options or {})
    store = CampaignStore(root, so)
    done_before: set[int] = set()
    if store.exists(MANIFEST):
        if not resume:
            raise FileExistsError(f"{root} already holds a campaign (_manifest.json); choose another folder "
                                  "(or resume it)")
        old = store.read_json(MANIFEST) or {}
        if old.get("spec") != plan.document or old.get("model_version") != MODEL_VERSION:
            raise FileExistsError(f"{root} holds another campaign (a different spec or model version "
                                  f"{old.get('model_version')}); it cannot be resumed with this one")
        campaign_id = str(old.get("campaign", campaign_id))
        store.clear_cancel()
        done_before = published_units(plan, root, so)
    store.write_json(MANIFEST, manifest(plan, campaign_id, root, {u: "complete" for u in done_before}))
    out = plan.spec.output
    progress = Progress(campaign_id=campaign_id, root=root, units_total=len(plan.units),
                        pieces_total=plan.n_pieces, samples_total=plan.n_samples)
    for kept in sorted(done_before):
        progress.complete.append(kept)
        progress.units_done += 1
        progress.pieces_done += len(plan.units[kept].pieces)
        progress.samples_done += plan.units[kept].n_samples
    futures: dict[str, Any] = {}  # key -> future, held until its unit is done
    unit_keys: dict[int, list[str]] = {}
    lock = threading.Lock()

    def cancel_all() -> None:
        with lock:
            pending = list(futures.values())
        client.cancel(pending)

    writer = StatusWriter(store, progress, on_status, should_cancel, cancel_all)
    writer.start()
    ac = as_completed()
    todo = iter([u for u in plan.units if u.spec.unit not in done_before])
    submitted: set[int] = set()
    # units in flight at once: enough to keep every worker busy with whole chains, few enough
    # that a 100,000-unit campaign does not put every task (and its config) in the scheduler
    window = max(UNITS_IN_FLIGHT_MIN, UNITS_IN_FLIGHT_PER_THREAD * sum(client.nthreads().values()))

    def submit_next() -> None:
        if writer.cancelled.is_set():
            return
        u = next(todo, None)
        if u is None:
            return
        submitted.add(u.spec.unit)
        if resume:  # a unit not published starts again from block 0
            store.remove_unit(unit_dir(root, u.spec.unit))
        prev = None
        keys = unit_keys[u.spec.unit] = []
        for p, (first, n_blocks) in enumerate(u.pieces):
            task = PieceTask(root=root, unit=u.spec.unit, piece=p, n_pieces=len(u.pieces),
                             config=u.converted.config, seed=u.converted.seed, first_block=first,
                             n_blocks=n_blocks, columns=plan.columns, params=tuple(plan.params),
                             values=u.params, dtype=out.dtype, compression=out.compression,
                             storage_options=so)
            key = f"campaign-{campaign_id}-unit-{u.spec.unit}-piece-{p}"
            fut = client.submit(piece_fn, task, prev, key=key, pure=False)
            with lock:
                futures[key] = fut
            keys.append(key)
            ac.add(fut)
            prev = fut

    try:
        for _ in range(window):
            submit_next()
        for fut in ac:
            if fut.status == "cancelled" or writer.cancelled.is_set():
                continue
            unit, piece = _unit_piece(fut.key)
            if unit in progress.failed:
                continue
            if fut.status == "error":
                progress.failed.append(unit)
                progress.errors.append({"unit": unit, "piece": piece, "detail": _error_text(fut.exception())})
                client.cancel([futures[k] for k in unit_keys[unit]])
                writer.write(force=True)
                submit_next()
                continue
            res: PieceResult = fut.result()
            progress.pieces_done += 1
            progress.samples_done += res.rows
            if res.checkpoint is None:  # the unit's last piece: all of them are written
                publish_unit(root, unit, len(plan.units[unit].pieces), so)
                progress.units_done += 1
                progress.complete.append(unit)
                with lock:
                    for k in unit_keys.pop(unit):
                        futures.pop(k, None)
                writer.write(force=True)
                submit_next()
            else:
                writer.write()
    except KeyboardInterrupt:
        writer.cancelled.set()
        raise
    except BaseException as exc:
        progress.errors.append({"detail": _error_text(exc)})
        raise
    finally:
        writer.stop()
        if writer.cancelled.is_set():
            cancel_all()
        done = set(progress.complete)
        for unit in sorted(submitted - done):
            store.remove_unit(unit_dir(root, unit))
        failed = set(progress.failed)
        status = {u.spec.unit: "complete" if u.spec.unit in done else
                  "failed" if u.spec.unit in failed else "cancelled" for u in plan.units}
        progress.state = ("cancelled" if writer.cancelled.is_set() else
                          "complete" if len(done) == len(plan.units) else "failed")
        if progress.state == "failed" and not progress.errors:
            progress.errors.append({"detail": "the campaign stopped before every unit was written"})
        progress.finished = _now_iso()
        store.write_json(MANIFEST, {**manifest(plan, campaign_id, root, status), "state": progress.state})
        writer.write(force=True)
    return progress.document()


def published_units(plan: CampaignPlan, root: str, storage_options: Mapping[str, Any]) -> set[int]:
    """Units all of whose pieces are in the dataset under their published names (the files
    are the truth: a driver that died between publishing and writing its status loses
    nothing, one that died mid-publish leaves a unit that runs again)."""
    import fsspec

    fs, _ = fsspec.core.url_to_fs(root, **storage_options)
    have = {str(p).rstrip("/") for p in fs.find(fsspec.core.url_to_fs(root, **storage_options)[1])}
    out = set()
    for u in plan.units:
        paths = [fsspec.core.url_to_fs(part_path(root, u.spec.unit, p), **storage_options)[1]
                 for p in range(len(u.pieces))]
        if all(p in have for p in paths):
            out.add(u.spec.unit)
    return out


def _unit_piece(key: str) -> tuple[int, int]:
    _, unit, _, piece = key.rsplit("-", 3)  # campaign-<id>-unit-<K>-piece-<P>
    return int(unit), int(piece)


def _error_text(exc: BaseException | None) -> str:
    return "unknown error" if exc is None else f"{type(exc).__name__}: {exc}"
