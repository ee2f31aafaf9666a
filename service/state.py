"""The per-app state the factory builds (settings, metrics, limiters), typed for routes."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from starlette.requests import HTTPConnection

from service.campaigns.manager import CampaignManager
from service.limits import BatchGate, SlotLimiter
from service.memory import IdleTrimmer
from service.metrics import Metrics
from service.settings import Settings

STREAM_SLOTS_FILE = "streams.slots"
DEVICE_SLOTS_FILE = "devices.slots"


@dataclass
class ServiceState:
    """``run_dir``: the supervisor's directory when this app is one of several worker
    processes (service/workers.py); the stream and device slots are shared through files
    there, so their limits hold for the service, not per worker."""

    settings: Settings
    metrics: Metrics = field(default_factory=Metrics)
    run_dir: Path | None = None
    ready: bool = False
    streams: SlotLimiter = field(init=False)
    devices: SlotLimiter = field(init=False)
    batches: BatchGate = field(init=False)
    trimmer: IdleTrimmer = field(init=False)
    campaigns: CampaignManager = field(init=False)

    def __post_init__(self) -> None:
        s, run = self.settings, self.run_dir
        self.streams = SlotLimiter(s.max_streams, "streams", self.metrics.active_streams,
                                   per_holder=s.streams_per_client,
                                   lock_path=None if run is None else run / STREAM_SLOTS_FILE)
        self.devices = SlotLimiter(s.max_devices, "devices", per_holder=s.devices_per_client,
                                   lock_path=None if run is None else run / DEVICE_SLOTS_FILE)
        self.trimmer = IdleTrimmer()
        self.batches = BatchGate(s.max_concurrent_batches, s.batch_queue_s, self.metrics.active_batches,
                                 on_idle=self.trimmer.idle)
        self.campaigns = CampaignManager(s)


def get_state(conn: HTTPConnection) -> ServiceState:
    """FastAPI dependency (HTTP and WebSocket): the state of the app serving ``conn``."""
    state: ServiceState = conn.app.state.imutwin
    return state
