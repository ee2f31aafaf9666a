"""``imutwin serve --workers N``: N worker processes serving one port, under uvicorn's supervisor.

The supervisor (this process) binds the socket, makes a private run directory, and starts N
workers (``multiprocessing`` spawn: fresh interpreters) that all accept on that socket, so
REST requests and WebSocket connections spread over them as the kernel hands connections out;
a stream stays in the worker that accepted it. Each worker is exactly what one-process
``imutwin serve`` runs: the app from the factory (settings from the same ``IMUTWIN_*``
environment), served by :class:`service.ws.server.ImutwinServer` with
:func:`service.ws.server.uvicorn_options` (guarded h11 protocol, WebSocket options, drain on
shutdown). ``--workers 1`` does not come here: it is the one-process path, no supervisor.

What the workers share, through the run directory (removed when the supervisor exits):

* ``metrics/``: ``PROMETHEUS_MULTIPROC_DIR``, set before any worker starts, so ``/metrics``
  from any worker is the service's (service/metrics.py); a dead worker's gauges are retired
  (``mark_process_dead``), its counts stay;
* ``streams.slots``, ``devices.slots``: the stream and device slots (service/limits.py
  ``SlotLimiter``), POSIX record locks the kernel drops when a worker dies.

Supervision is uvicorn's (``uvicorn.supervisors.Multiprocess``, which replaces a dead or hung
worker since 0.30): SIGTERM or SIGINT stops it, it sends SIGTERM to every worker, and each
drains as one process does (``/readyz`` 503, streams end with ``end`` reason ``shutdown``,
running requests get the grace period); a second signal to the supervisor is passed on, so the
workers stop waiting. SIGHUP replaces the workers one by one, SIGTTIN / SIGTTOU add or remove
one. Workers ignore SIGINT themselves: a terminal's Ctrl-C reaches the whole process group and
the supervisor's SIGTERM is the one that drains. A worker whose supervisor is gone (killed
without its chance to stop them) shuts down on its own instead of holding the port.

Why uvicorn's supervisor rather than gunicorn with uvicorn workers: the service already runs
on uvicorn's ``Server`` (ImutwinServer) with its own protocol classes and shutdown order; the
supervisor runs that same class in every worker, with no second server stack, no second
configuration system (gunicorn's settings and its UvicornWorker's mapping of them onto
uvicorn's) and no new dependency. What gunicorn would add (pre-fork with a preloaded app,
worker timeouts by heartbeat, max-requests recycling) the service does not need: workers
start in about a second and run CPU-bound work off their event loop.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import tempfile
import threading
import time
from pathlib import Path
from socket import socket
from typing import Any

import uvicorn
from uvicorn.config import STARTUP_FAILURE
from uvicorn.supervisors.multiprocess import Multiprocess, Process

from service.metrics import MULTIPROC_ENV
from service.settings import Settings

log = logging.getLogger("uvicorn.error")

# A worker that does not answer the supervisor's ping this long is killed and replaced (uvicorn's
# default is 5 s; a worker importing numpy and scipy on a machine busy with other work, or
# holding the GIL in a long numpy call, can take longer without being hung).
HEALTHCHECK_S = 30
# Past the grace period plus the workers' own hard-exit margin (service/ws/server.py), the
# supervisor kills what still runs.
KILL_AFTER_GRACE_S = 10.0
ORPHAN_POLL_S = 0.5


def build_worker_server(run_dir: Path) -> Any:
    """In a worker: the app and its ImutwinServer, built as one-process ``imutwin serve`` builds
    them (settings from the environment), sharing slots through ``run_dir``."""
    from service.app import create_app
    from service.memory import settle_for_serving
    from service.ws.server import server_class, uvicorn_options

    settings = Settings()
    app = create_app(run_dir=run_dir)  # the factory reads the same environment (and warns of typos)
    settle_for_serving()  # as cmd_serve does
    config = uvicorn.Config(app, host=settings.host, port=settings.port, **uvicorn_options(settings))
    return server_class(supervised=True)(config)


class WorkerProcess(Process):
    """One worker: uvicorn's process wrapper (health-check pipe, start, terminate), serving
    :func:`build_worker_server`'s server instead of a plain ``uvicorn.Server``."""

    def __init__(self, config: uvicorn.Config, sockets: list[socket], run_dir: Path) -> None:
        self.run_dir = run_dir
        self.supervisor_pid = os.getpid()
        super().__init__(config, sockets)

    def target(self, sockets: list[socket] | None = None) -> None:  # pragma: no cover - in the worker
        # answer pings from the start: building the app takes a while and is not a hang
        threading.Thread(target=self.always_pong, daemon=True).start()
        threading.Thread(target=self._watch_supervisor, daemon=True).start()
        try:
            self._server = build_worker_server(self.run_dir)
        except Exception:
            log.exception("worker [%d] could not build the app", os.getpid())
            raise SystemExit(STARTUP_FAILURE) from None  # the supervisor stops instead of retrying
        self._server.run(sockets)

    @property
    def server(self) -> Any:
        assert self._server is not None, "the server is built in the worker (target)"
        return self._server

    def pong(self) -> None:  # pragma: no cover - in the worker
        self.child_conn.recv()
        self.child_conn.send(self._server is not None and self._server.started)

    def _watch_supervisor(self) -> None:  # pragma: no cover - in the worker
        """Shut down (as on SIGTERM) once the supervisor is gone. (Its health-check pipe tells
        nothing: the worker holds both ends, they come with the pickled process object.)"""
        while os.getppid() == self.supervisor_pid:
            time.sleep(ORPHAN_POLL_S)
        server = self._server
        if server is None or not server.should_exit:
            log.warning("worker [%d]: the supervisor is gone; shutting down", os.getpid())
            os.kill(os.getpid(), signal.SIGTERM)


class Supervisor(Multiprocess):
    """uvicorn's supervisor, starting :class:`WorkerProcess` workers; a worker that dies is
    replaced and its gauges retired from the merged metrics."""

    def __init__(self, config: uvicorn.Config, sockets: list[socket], run_dir: Path,
                 metrics_dir: Path, grace_s: float) -> None:
        super().__init__(config, sockets)
        self.run_dir, self.metrics_dir, self.grace_s = run_dir, metrics_dir, grace_s
        self.startup_failed = False

    def _new(self) -> WorkerProcess:
        process = WorkerProcess(self.config, self.sockets, self.run_dir)
        process.start()
        return process

    def _retire(self, process: Process) -> None:
        from prometheus_client.multiprocess import mark_process_dead

        if process.pid is not None:
            mark_process_dead(process.pid, str(self.metrics_dir))

    def init_processes(self) -> None:
        self.processes.extend(self._new() for _ in range(self.processes_num))

    def keep_subprocess_alive(self) -> None:
        """uvicorn's loop body (replace what is dead or does not answer), plus the metrics."""
        if self.should_exit.is_set():
            return
        for idx, process in enumerate(self.processes):
            if process.is_alive(timeout=self.config.timeout_worker_healthcheck):
                continue
            process.kill()  # hung: kill it (a no-op for one already dead)
            process.join()
            self._retire(process)
            if process.exitcode == STARTUP_FAILURE:  # would fail the same way every time
                log.error("worker [%s] failed to start; stopping", process.pid)
                self.startup_failed = True
                self.should_exit.set()
                return
            if self.should_exit.is_set():
                return
            log.warning("worker [%s] ended (exit code %s); starting another", process.pid, process.exitcode)
            self.processes[idx] = self._new()

    def restart_all(self) -> None:
        """SIGHUP: each worker replaced by a new one once that one serves (as uvicorn does)."""
        for idx, old in enumerate(self.processes):
            if self.should_exit.is_set():
                return
            new = self._new()
            if not new.wait_until_ready(self.config.timeout_worker_healthcheck, self.should_exit):
                new.kill()
                new.join()
                self._retire(new)
                if not self.should_exit.is_set():
                    log.error("new worker [%s] was not ready in time; keeping [%s]", new.pid, old.pid)
                return
            old.terminate()
            old.join()
            self._retire(old)
            self.processes[idx] = new

    def handle_ttin(self) -> None:
        log.info("SIGTTIN: one more worker")
        self.processes_num += 1
        self.processes.append(self._new())

    def handle_ttou(self) -> None:
        if self.processes_num <= 1:
            log.info("SIGTTOU: one worker left, keeping it")
            return
        log.info("SIGTTOU: one worker less")
        self.processes_num -= 1
        process = self.processes.pop()
        process.terminate()
        process.join()
        self._retire(process)

    def run(self) -> None:
        log.info("supervisor [%d]: %d workers", os.getpid(), self.processes_num)
        self.init_processes()
        while not self.should_exit.wait(0.5):
            self.handle_signals()
            self.keep_subprocess_alive()
        for sock in self.sockets:  # no new worker will need it; once the workers close theirs,
            sock.close()  # a new connection is refused (as with one process) instead of queued
        self.terminate_all()
        self._join_all()

    def _join_all(self) -> None:
        """Wait for the workers to drain; a further signal is passed on (they stop waiting), and
        whatever outlives the grace period and the workers' own hard-exit margin is killed."""
        self.signal_queue.clear()
        deadline = time.monotonic() + self.grace_s + KILL_AFTER_GRACE_S
        for process in self.processes:
            while process.process.is_alive():
                process.process.join(0.1)
                if self.signal_queue:
                    self.signal_queue.clear()
                    for p in self.processes:
                        if p.process.is_alive() and p.pid is not None:
                            os.kill(p.pid, signal.SIGTERM)
                if time.monotonic() > deadline:
                    log.error("worker [%s] still runs %g s after the grace period; killing it",
                              process.pid, KILL_AFTER_GRACE_S)
                    process.process.kill()
                    process.process.join()


def serve_workers(settings: Settings) -> int:
    """Run ``settings.workers`` workers on ``settings.host:port`` until a signal stops them.
    0 after a normal stop, 1 if a worker failed to start (the error is in the log)."""
    run_dir = Path(tempfile.mkdtemp(prefix="imutwin-run-"))  # private: mode 0700
    metrics_dir = run_dir / "metrics"
    metrics_dir.mkdir()
    # prometheus_client reads this when a worker imports it: set before the first one starts
    os.environ[MULTIPROC_ENV] = str(metrics_dir)
    try:
        config = uvicorn.Config("service.app:create_app", factory=True, host=settings.host,
                                port=settings.port, workers=settings.workers, log_level=settings.log_level,
                                timeout_worker_healthcheck=HEALTHCHECK_S)
        sock = config.bind_socket()
        n = settings.workers
        log.info("%d workers; per service: stream and device slots (IMUTWIN_MAX_STREAMS, IMUTWIN_MAX_DEVICES "
                 "and their per-client shares); per worker: connections (up to %d in all) and batch "
                 "generations (up to %d in all)",
                 n, n * settings.max_connections, n * settings.max_concurrent_batches)
        supervisor = Supervisor(config, [sock], run_dir, metrics_dir, settings.shutdown_grace_s)
        try:
            supervisor.run()
        finally:
            sock.close()
        return 1 if supervisor.startup_failed else 0
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)
