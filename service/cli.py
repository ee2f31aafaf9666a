"""``imutwin``: serve the API, simulate offline, list presets, print the OpenAPI document.

    imutwin serve [--host H] [--port P] [--workers N] [--log-level L] [--header-timeout S] [--body-timeout S]
                  [--keep-alive-timeout S] [--write-timeout S] [--max-connections N]
                  [--max-header-bytes N] [--max-concurrent-batches N] [--batch-queue S] [--shutdown-grace-s S]
    imutwin simulate SCENARIO -o FILE [--format json|csv|ndjson|npy|euroc|parquet|mcap|rosbag2]
                     [--float-digits N]
                     [--seed N] [--progress|--no-progress]
    imutwin validate SCENARIO
    imutwin analyze RECORDING [--fs-hz F] [--units auto|counts|si] [--dlpf-cfg N --smplrt-div N] [-o REPORT]
                    [--format json|kalibr|gazebo] [--rostopic T] [--plot FILE.png|FILE.svg]
                    [--scenario-out FILE]
    imutwin import NOISE_FILE [--format kalibr|gazebo] [--rate-hz F] [-o SENSOR.json]
    imutwin campaign run SPEC --out DIR|URL [--scheduler tcp://HOST:8786] [--workers N] [--resume]
    imutwin campaign validate SPEC
    imutwin foxglove SCENARIO [--host H] [--port P] [--seed N] [--speed X] [--loop] [--no-wait]
                     [--layout FILE]
    imutwin presets [NAME] [--json] [--format json|kalibr|gazebo] [--rate-hz F] [--rostopic T] [-o FILE]
    imutwin openapi [-o FILE]

Exit codes: 0 done, 1 runtime failure, 2 bad usage, bad settings or a bad scenario.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from pydantic import ValidationError

from service.formats import FORMATS, MAX_FLOAT_DIGITS, Format, format_from_filename, unavailable_reason
from service.problems import ProblemError

if TYPE_CHECKING:
    from service.batch import Batch
    from service.campaigns.plan import CampaignPlan

# `imutwin serve` flag (argparse dest) -> the setting it sets; exported to the environment so that
# the factory (uvicorn runs service.app:create_app) reads the same values as the protocol.
_ENV_FLAGS = {name: "IMUTWIN_" + name.upper() for name in (
    "host", "port", "log_level", "workers",
    "header_timeout_s", "body_timeout_s", "keep_alive_timeout_s", "write_timeout_s",
    "max_connections", "max_header_bytes", "max_concurrent_batches", "batch_queue_s",
    "shutdown_grace_s")}


def _print_problem(exc: ProblemError, where: str) -> None:
    print(f"imutwin: {where}: {exc.detail}", file=sys.stderr)
    for e in exc.errors[1:]:
        print(f"  {e.pointer or e.parameter or '/'}: {e.detail}", file=sys.stderr)


class _Exit(Exception):  # noqa: N818 - not an error: how a command ends early with its exit status
    """Ends a command with exit status ``code``; the message is printed already (main returns it)."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


@contextmanager
def _reported(where: str, *, os_where: str | None = None) -> Iterator[None]:
    """The one way a command reports what it was given and could not use: a ProblemError is
    printed against ``where`` (the scenario file, the recording), an OSError as its message
    (prefixed with ``os_where`` and only its strerror, when given); either ends the command
    with exit status 2 (:class:`_Exit`)."""
    try:
        yield
    except ProblemError as exc:
        _print_problem(exc, where)
        raise _Exit(2) from None
    except OSError as exc:
        text = f"{os_where}: {exc.strerror or exc}" if os_where is not None else str(exc)
        print(f"imutwin: {text}", file=sys.stderr)
        raise _Exit(2) from None


def _settings_error(exc: ValidationError) -> int:
    print("imutwin: bad setting(s):", file=sys.stderr)
    for err in exc.errors(include_url=False):
        name = "IMUTWIN_" + ".".join(str(x) for x in err["loc"]).upper()
        secret = name.startswith("IMUTWIN_API_KEYS")  # never echo a key
        got = "" if secret else f" (got {err.get('input')!r})"
        print(f"  {name}: {err['msg']}{got}", file=sys.stderr)
    return 2


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.settings import Settings

    flags = {attr: getattr(args, attr) for attr in _ENV_FLAGS if getattr(args, attr) is not None}
    try:
        settings = Settings(**flags)  # fail loudly here, before uvicorn starts
    except ValidationError as exc:
        return _settings_error(exc)
    from service.auth import ApiKeys, exposure_warning

    try:
        keys = ApiKeys.from_settings(settings)  # a bad key file stops here too, not inside uvicorn
    except (OSError, ValueError) as exc:
        print(f"imutwin: bad setting: {exc}", file=sys.stderr)
        return 2
    warning = exposure_warning(settings, keys)
    if warning is not None:
        print(warning, file=sys.stderr)
    for attr, value in flags.items():  # the factory (uvicorn --factory) reads the environment
        os.environ[_ENV_FLAGS[attr]] = str(value)
    if settings.workers > 1:  # a supervisor and its workers (service/workers.py); each builds the app
        from service.workers import serve_workers

        return serve_workers(settings)
    import service.app  # noqa: F401 - import the app's modules now, so the freeze below covers them
    from service.memory import settle_for_serving
    from service.ws.server import server_class, uvicorn_options

    settle_for_serving()  # the collector: startup's objects frozen, fewer young collections
    # protocol, timeouts, caps, WebSocket options and the shutdown grace all come from the settings
    # (one place); the server class ends WebSocket sessions first on SIGTERM
    config = uvicorn.Config("service.app:create_app", factory=True, host=settings.host, port=settings.port,
                            **uvicorn_options(settings))
    server = server_class()(config)
    try:
        server.run()
    except KeyboardInterrupt:  # pragma: no cover - as uvicorn.run does
        pass
    return 0 if server.started else 1


class Progress:
    """A one-line progress bar on stderr (only ``enabled`` ones draw)."""

    def __init__(self, total: int, stream: IO[str], enabled: bool) -> None:
        self.total, self.stream, self.enabled = max(1, total), stream, enabled
        self.done = 0
        self._last = 0.0
        self._t0 = time.monotonic()

    def update(self, n: int) -> None:
        self.done += n
        now = time.monotonic()
        if self.enabled and (now - self._last >= 0.2 or self.done >= self.total):
            self._last = now
            frac = min(1.0, self.done / self.total)
            bar = "#" * int(30 * frac)
            rate = self.done / max(now - self._t0, 1e-9)
            self.stream.write(f"\r[{bar:<30}] {100 * frac:5.1f}% {self.done}/{self.total} samples "
                              f"({rate / 1e3:.0f} k/s)")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _read_scenario(path: str) -> bytes:
    return sys.stdin.buffer.read() if path == "-" else Path(path).read_bytes()


_TRAJECTORY_HELP = ("a recorded trajectory as a .csv, .npy or .parquet file (columns t_s, q_w..q_z or "
                    "heading_deg/pitch_deg/roll_deg, optionally p_n_{x,y,z}_m or a_n_{x,y,z}_m_s2; "
                    "docs/trajectories.md): fills /motion/attitude (type recorded, its options kept)")


def _scenario_document(args: argparse.Namespace) -> Any:
    """The scenario file parsed (JSON), with ``--trajectory FILE`` (CSV/NPY/Parquet) filled
    into its recorded attitude (service/trajectory_files.py)."""
    from service.convert import parse_json

    doc = parse_json(_read_scenario(args.scenario))
    if getattr(args, "trajectory", None):
        from service.trajectory_files import merge_trajectory, read_trajectory

        path = Path(args.trajectory)
        doc = merge_trajectory(doc, read_trajectory(path.read_bytes(), path.name), path.name)
    return doc


def _write_file(chunks: Iterable[bytes], out_path: Path) -> None:
    """The chunks into ``out_path``, through ``<name>.part`` (no half file under the name)."""
    tmp = out_path.with_name(out_path.name + ".part")
    try:
        with tmp.open("wb") as f:
            for chunk in chunks:
                f.write(chunk)
        tmp.replace(out_path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _write_bag(batch: Batch, out_dir: Path) -> None:
    """A rosbag2 bag directory ``out_dir``: ``<name>_0.mcap`` (the MCAP batch) and its
    ``metadata.yaml``, made in ``<name>.part`` and renamed when complete."""
    from service.formats import McapEncoder

    enc = batch.encoder
    assert isinstance(enc, McapEncoder)
    tmp = out_dir.with_name(out_dir.name + ".part")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        storage = f"{out_dir.name}_0.mcap"
        _write_file(batch.chunks, tmp / storage)
        (tmp / "metadata.yaml").write_text(enc.bag_metadata(storage), encoding="utf-8")
        tmp.rename(out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def cmd_simulate(args: argparse.Namespace) -> int:
    from service.batch import prepare_batch
    from service.convert import validate_scenario

    fmt: Format | None = args.format or format_from_filename(args.output)
    if fmt is None:
        print(f"imutwin: cannot tell the format of {args.output!r}; use --format ({', '.join(FORMATS)}) "
              "or a .json/.csv/.ndjson/.npy/.parquet/.mcap/.zip name", file=sys.stderr)
        return 2
    missing = unavailable_reason(fmt)
    if missing is not None:
        print(f"imutwin: {missing}", file=sys.stderr)
        return 2
    out_path = Path(args.output)
    bag_dir = fmt == "rosbag2" and out_path.suffix.lower() != ".zip"  # a bag directory, as ros2 bag writes
    if bag_dir and out_path.exists():
        print(f"imutwin: {out_path} exists; a rosbag2 bag is a new directory (as ros2 bag record makes)",
              file=sys.stderr)
        return 2
    with _reported(args.scenario):
        doc = validate_scenario(_scenario_document(args))
        if args.seed is not None:
            doc = doc.model_copy(update={"seed": args.seed})
        progress = Progress(1, sys.stderr, enabled=False)  # sized once the sample count is known
        # a bag directory holds the MCAP batch and its metadata.yaml (the zip form's two entries)
        batch = prepare_batch(doc, "mcap" if bag_dir else fmt, max_samples=None, on_samples=progress.update,
                              float_digits=args.float_digits)
        progress.total = max(1, batch.n_samples)
        long_run = batch.n_samples >= 200_000
        progress.enabled = args.progress if args.progress is not None else (long_run and sys.stderr.isatty())
    try:
        if bag_dir:
            _write_bag(batch, out_path)
        else:
            _write_file(batch.chunks, out_path)
    finally:
        progress.close()
    if not args.quiet:
        print(f"imutwin: wrote {batch.n_samples} samples ({fmt}) to {out_path}", file=sys.stderr)
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from service.settings import Settings
    from service.validate import validate_body

    try:
        settings = Settings()
    except ValidationError as exc:
        return _settings_error(exc)
    with _reported(args.scenario):
        body = (json.dumps(_scenario_document(args)).encode() if args.trajectory
                else _read_scenario(args.scenario))
        result = validate_body(body, settings.max_samples_per_batch)
    print(json.dumps(result.model_dump(mode="json")["facts"], indent=2))
    return 0


def cmd_foxglove(args: argparse.Namespace) -> int:
    from service.batch import convert
    from service.convert import validate_scenario
    from service.foxglove_live import LiveOptions, layout_json, run_live, sdk_missing

    missing = sdk_missing()
    if missing is not None:
        print(f"imutwin: {missing}", file=sys.stderr)
        return 2
    try:
        options = LiveOptions(host=args.host, port=args.port, speed=args.speed, loop=args.loop,
                              wait_for_client=args.wait)
    except ValueError as exc:
        print(f"imutwin: {exc}", file=sys.stderr)
        return 2
    with _reported(args.scenario):
        doc = validate_scenario(_scenario_document(args))
        if args.seed is not None:
            doc = doc.model_copy(update={"seed": args.seed})
        converted = convert(doc)

    if args.layout:
        try:
            Path(args.layout).write_text(layout_json() + "\n", encoding="utf-8")
        except OSError as exc:
            print(f"imutwin: --layout: {exc}", file=sys.stderr)
            return 2
        print(f"imutwin: wrote a Foxglove layout to {args.layout} (in Foxglove: Layouts > Import from "
              "file)", file=sys.stderr)

    def ready(port: int) -> None:
        cfg = converted.config
        print(f"imutwin: Foxglove WebSocket server on ws://{args.host}:{port} ({cfg.n_samples} samples at "
              f"{cfg.output_rate_hz:g} Hz, seed {converted.seed}); in Foxglove: Open connection > "
              f"Foxglove WebSocket (docs/foxglove.md)", file=sys.stderr)
        if args.wait:
            print("imutwin: the run starts when a client subscribes", file=sys.stderr)

    def warn(text: str) -> None:
        print(f"imutwin: {text}", file=sys.stderr)

    if args.host not in ("127.0.0.1", "::1", "localhost"):
        print(f"imutwin: warning: the Foxglove server has no access control; anyone who reaches "
              f"{args.host}:{args.port} sees the stream", file=sys.stderr)
    try:
        report = run_live(converted, options, on_ready=ready, warn=warn)
    except RuntimeError as exc:  # the SDK's bind errors (address in use, unknown host)
        print(f"imutwin: {exc}", file=sys.stderr)
        return 1
    except ProblemError as exc:  # the core refused a block (non-finite samples)
        _print_problem(exc, args.scenario)
        return 2
    except KeyboardInterrupt:
        print("\nimutwin: stopped", file=sys.stderr)
        return 130
    print(f"imutwin: published {report.samples} samples in {report.laps} lap(s); at most "
          f"{report.max_late_s * 1e3:.1f} ms behind the wall clock", file=sys.stderr)
    return 0


def _write_text(text: str, output: str | None) -> None:
    if output:
        Path(output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)


def cmd_presets(args: argparse.Namespace) -> int:
    from sim_core.presets import load_preset, preset_names

    if args.name is None:
        if args.format not in (None, "json"):
            print("imutwin: --format kalibr|gazebo exports one preset: imutwin presets NAME --format ...",
                  file=sys.stderr)
            return 2
        presets = [load_preset(n) for n in preset_names()]
        if args.json or args.format == "json":
            _write_text(json.dumps([p.as_dict() for p in presets], indent=2) + "\n", args.output)
        else:
            width = max(len(p.name) for p in presets)
            _write_text("".join(f"{p.name:<{width}}  {p.chip:<8}  {p.title}\n" for p in presets), args.output)
        return 0
    if args.name not in preset_names():
        print(f"imutwin: no preset {args.name!r}; known: {', '.join(preset_names())}", file=sys.stderr)
        return 2
    preset = load_preset(args.name)
    if args.format in (None, "json"):
        _write_text(json.dumps(preset.as_dict(), indent=2) + "\n", args.output)
        return 0
    from service.interop import export_noise

    with _reported(args.name):
        text = export_noise(preset.edge_values(), args.format, rate_hz=args.rate_hz, rostopic=args.rostopic,
                            title=f"imutwin preset {preset.name}: {preset.title}")
    _write_text(text, args.output)
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    from service.interop import format_from_filename, import_noise

    fmt = args.format or format_from_filename(args.file)
    if fmt is None:
        print(f"imutwin: cannot tell the format of {args.file!r}; use --format kalibr|gazebo or a "
              ".yaml/.yml (Kalibr) or .sdf/.xml/.urdf/.world (Gazebo) name", file=sys.stderr)
        return 2
    with _reported(args.file, os_where=args.file):
        body = sys.stdin.buffer.read() if args.file == "-" else Path(args.file).read_bytes()
        sensor = import_noise(body, fmt, rate_hz=args.rate_hz)
    _write_text(json.dumps({"sensor": sensor}, indent=2) + "\n", args.output)
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    from service.analyze import AnalyzeParams, analyze, load_recording_file

    params = AnalyzeParams(fs_hz=args.fs_hz, units=args.units, fs_sel=args.fs_sel, afs_sel=args.afs_sel,
                           dlpf_cfg=args.dlpf_cfg, smplrt_div=args.smplrt_div, kind=args.kind,
                           source=args.recording)
    with _reported(args.recording, os_where=args.recording):
        report = analyze(load_recording_file(args.recording, params.file_units), params)
    if args.format in ("kalibr", "gazebo"):
        from service.interop import export_report

        _write_text(export_report(report, args.format, rostopic=args.rostopic), args.output)
    else:
        _write_text(json.dumps(report, indent=2, allow_nan=False) + "\n", args.output)
    if args.scenario_out:
        Path(args.scenario_out).write_text(json.dumps(report["scenario"], indent=2) + "\n", encoding="utf-8")
    if args.plot:
        try:
            from sim_core.characterise import plot_allan_report
            plot_allan_report(report, args.plot, title=args.recording)
        except ImportError:
            print("imutwin: --plot needs matplotlib: pip install 'imutwin[plot]'", file=sys.stderr)
            return 1
    if args.output or args.scenario_out or args.plot:
        g = report["scenario"]["sensor"].get("gyro", {})
        print(f"imutwin: analysed {report['n_samples']} samples at {report['fs_hz']} Hz ({report['kind']}); "
              f"gyro fields for a scenario: {', '.join(sorted(g)) or 'none'}", file=sys.stderr)
    return 0


def openapi_text() -> str:
    """The OpenAPI document as committed in openapi/openapi.json."""
    from service.app import create_app
    from service.settings import Settings

    return json.dumps(create_app(Settings()).openapi(), indent=2, sort_keys=False, ensure_ascii=False) + "\n"


def cmd_openapi(args: argparse.Namespace) -> int:
    text = openapi_text()
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


def _campaign_extra_missing() -> str | None:
    from service.campaigns import missing_extra

    missing = missing_extra()
    if missing:
        return (f"imutwin: campaigns need the campaign extra ({', '.join(missing)} not installed): "
                "pip install 'imutwin[campaign]'")
    return None


def _campaign_plan(path: str) -> CampaignPlan:
    from service.campaigns.plan import parse_campaign

    with _reported(path):
        return parse_campaign(_read_scenario(path))


def cmd_campaign_validate(args: argparse.Namespace) -> int:
    plan = _campaign_plan(args.spec)
    print(json.dumps({"units": len(plan.units), "pieces": plan.n_pieces, "samples": plan.n_samples,
                      "variants": len(plan.variants), "columns": ["sample", *(c.name for c in plan.columns),
                                                                  *(p.name for p in plan.params), "unit"]},
                     indent=2))
    return 0


def cmd_campaign_run(args: argparse.Namespace) -> int:
    import secrets

    missing = _campaign_extra_missing()
    if missing:
        print(missing, file=sys.stderr)
        return 2
    plan = _campaign_plan(args.spec)
    from service.campaigns.runner import dask_client, run_campaign
    from service.campaigns.store import CampaignStore

    scheduler = args.scheduler if args.scheduler is not None else os.environ.get("IMUTWIN_DASK_SCHEDULER", "")
    try:
        if CampaignStore(args.out).exists() and not args.resume:
            print(f"imutwin: {args.out} already holds a campaign (_manifest.json); choose another folder "
                  "or --resume it", file=sys.stderr)
            return 2
    except (OSError, ValueError, ImportError) as exc:
        print(f"imutwin: --out {args.out}: {exc}", file=sys.stderr)
        return 2
    t0 = time.monotonic()

    def show(doc: dict[str, object]) -> None:
        if args.quiet:
            return
        dt = max(time.monotonic() - t0, 1e-9)
        done = float(doc["samples_done"])  # type: ignore[arg-type]
        sys.stderr.write(f"\rcampaign: units {doc['units_done']}/{doc['units_total']}, pieces "
                         f"{doc['pieces_done']}/{doc['pieces_total']}, "
                         f"samples {int(done)}/{doc['samples_total']} "
                         f"({done / dt / 1e3:.0f} k/s, {dt:.0f} s)")
        sys.stderr.flush()

    where = scheduler or f"a local cluster of {args.workers or os.cpu_count()} worker processes"
    if not args.quiet:
        print(f"imutwin: {len(plan.units)} units, {plan.n_pieces} pieces, {plan.n_samples} samples "
              f"on {where}", file=sys.stderr)
    try:
        with dask_client(scheduler or None, args.workers) as client:
            final = run_campaign(plan, args.out, client=client, campaign_id=secrets.token_hex(6),
                                 on_status=show, resume=args.resume)
    except KeyboardInterrupt:
        print(f"\nimutwin: cancelled; the complete units stay in {args.out}", file=sys.stderr)
        return 130
    except FileExistsError as exc:  # --resume of a folder that holds another campaign
        print(f"imutwin: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"\nimutwin: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        sys.stderr.write("\n")
    for err in final["errors"]:
        print(f"imutwin: {err}", file=sys.stderr)
    print(f"imutwin: campaign {final['state']}: {final['units_done']}/{final['units_total']} units in "
          f"{args.out}", file=sys.stderr)
    return 0 if final["state"] == "complete" else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imutwin", description="A virtual twin of the MPU-6050 IMU.")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("serve", help="run the HTTP API (uvicorn; settings from IMUTWIN_* variables)")
    s.add_argument("--host", help="bind address (IMUTWIN_HOST, default 127.0.0.1)")
    s.add_argument("--port", type=int, help="port (IMUTWIN_PORT, default 8000)")
    s.add_argument("--log-level", dest="log_level", help="IMUTWIN_LOG_LEVEL (default info)")
    s.add_argument("--workers", type=int, metavar="N",
                   help="worker processes on the one port (IMUTWIN_WORKERS, default 1: one process); "
                        "stream and device limits are the service's, connection and batch limits "
                        "each worker's")
    s.add_argument("--shutdown-grace-s", dest="shutdown_grace_s", type=float,
                   help="after SIGTERM, seconds running requests may take to finish "
                        "(IMUTWIN_SHUTDOWN_GRACE_S, default 10)")
    lim = s.add_argument_group("limits (docs/api.md, 'Limits and security')")
    for flag, kind, what in (
            ("header-timeout", float, "seconds for a request head (default 10)"),
            ("body-timeout", float, "seconds for a request body after its head (default 60)"),
            ("keep-alive-timeout", float, "seconds an idle kept-alive connection stays open (default 5)"),
            ("write-timeout", float, "seconds a client may read nothing of a response (default 60)"),
            ("max-connections", int, "open connections per worker; a request past them: 503 (default 1000)"),
            ("max-header-bytes", int, "largest request head; more is a 431 (default 16384)"),
            ("max-concurrent-batches", int, "batch generations at once per worker (default 8)"),
            ("batch-queue", float, "seconds a batch waits for a slot before its 503 (default 2)")):
        dest = flag.replace("-", "_") + ("_s" if kind is float else "")
        lim.add_argument(f"--{flag}", dest=dest, type=kind, metavar="S" if kind is float else "N",
                         help=f"{_ENV_FLAGS[dest]}: {what}")
    s.set_defaults(func=cmd_serve)

    m = sub.add_parser("simulate", help="run a scenario offline and write the batch to a file")
    m.add_argument("scenario", help="scenario JSON file ('-' for stdin)")
    m.add_argument("-o", "--output", required=True,
                   help="output file (a directory for --format rosbag2, unless it ends in .zip); the "
                        "extension picks the format")
    m.add_argument("--format", choices=FORMATS,
                   help="json, csv, ndjson, npy, euroc (EuRoC/ASL imu0/data.csv), parquet (needs pyarrow), "
                        "mcap (ROS 2 sensor_msgs/Imu) or rosbag2 (a bag directory, MCAP storage) (both need "
                        "mcap) (default: from the extension)")
    m.add_argument("--float-digits", dest="float_digits", type=int, choices=range(1, MAX_FLOAT_DIGITS + 1),
                   metavar=f"1..{MAX_FLOAT_DIGITS}",
                   help="significant digits of floats in text formats (default: shortest exact, up to 17)")
    m.add_argument("--seed", type=int, help="override the scenario's seed")
    m.add_argument("--trajectory", metavar="FILE", help=_TRAJECTORY_HELP)
    g = m.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None,
                   help="always draw the progress bar on stderr")
    g.add_argument("--no-progress", dest="progress", action="store_false", help="never draw it")
    m.add_argument("-q", "--quiet", action="store_true", help="no summary line")
    m.set_defaults(func=cmd_simulate)

    v = sub.add_parser("validate", help="check a scenario and print its derived facts")
    v.add_argument("scenario", help="scenario JSON file ('-' for stdin)")
    v.add_argument("--trajectory", metavar="FILE", help=_TRAJECTORY_HELP)
    v.set_defaults(func=cmd_validate)

    a = sub.add_parser("analyze", help="characterise a recording (Allan deviation, noise terms, calibration)")
    a.add_argument("recording", help="a .csv, .npy or .parquet file (columns ax,ay,az,gx,gy,gz; "
                                      "`imutwin simulate`'s output; EuRoC imu0/data.csv), or packaged:NAME")
    a.add_argument("--fs-hz", dest="fs_hz", type=float,
                   help="sample rate (default: the CSV's Fs line, else the time column)")
    a.add_argument("--units", choices=("auto", "counts", "si"), default="auto",
                   help="raw counts or SI (default auto: what the column names say; counts for ax..gz)")
    for flag, hi in (("fs-sel", 3), ("afs-sel", 3), ("dlpf-cfg", 7), ("smplrt-div", 255)):
        a.add_argument(f"--{flag}", dest=flag.replace("-", "_"), type=int, choices=range(hi + 1),
                       metavar=f"0..{hi}", help=f"{flag.upper().replace('-', '_')} when recorded")
    a.add_argument("--kind", choices=("auto", "rest", "multi_pose"), default="auto")
    a.add_argument("-o", "--output", help="write the report here (default: stdout)")
    a.add_argument("--format", choices=("json", "kalibr", "gazebo"), default="json",
                   help="json: the whole report; kalibr: its noise as a Kalibr imu.yaml; gazebo: as a "
                        "Gazebo SDF <sensor type=\"imu\"> (docs/conventions.md, 'Kalibr and Gazebo noise "
                        "parameters')")
    a.add_argument("--rostopic", default="/imu0", help="the Kalibr form's rostopic (default /imu0)")
    a.add_argument("--plot", help="draw the Allan curves with their asymptotes (.png or .svg)")
    a.add_argument("--scenario-out", dest="scenario_out", help="write the ready scenario section here")
    a.set_defaults(func=cmd_analyze)

    c = sub.add_parser("campaign", help="Monte Carlo campaigns on Dask (docs/api.md, 'Campaigns')")
    csub = c.add_subparsers(dest="campaign_command", required=True)
    cr = csub.add_parser("run", help="run a campaign spec into a Parquet dataset")
    cr.add_argument("spec", help="campaign spec JSON file ('-' for stdin)")
    cr.add_argument("--out", required=True,
                    help="dataset folder or fsspec URL (file://, s3://...); must be new")
    cr.add_argument("--scheduler", help="Dask scheduler address, tcp://HOST:8786 (IMUTWIN_DASK_SCHEDULER; "
                                        "default: an in-process local cluster)")
    cr.add_argument("--workers", type=int,
                    help="worker processes of the local cluster (default: one per core)")
    cr.add_argument("--resume", action="store_true",
                    help="go on with the campaign in --out (same spec): its complete units are kept")
    cr.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    cr.set_defaults(func=cmd_campaign_run)
    cv = csub.add_parser("validate", help="check a campaign spec and print its size")
    cv.add_argument("spec", help="campaign spec JSON file ('-' for stdin)")
    cv.set_defaults(func=cmd_campaign_validate)

    f = sub.add_parser("foxglove", help="run a scenario live for Foxglove (its WebSocket protocol; "
                                        "needs the foxglove extra: docs/foxglove.md)")
    f.add_argument("scenario", help="scenario JSON file ('-' for stdin)")
    f.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    f.add_argument("--port", type=int, default=8765, help="port (default 8765, Foxglove's; 0: any free one)")
    f.add_argument("--seed", type=int, help="override the scenario's seed")
    f.add_argument("--speed", type=float, default=1.0, help="N times real time (default 1)")
    f.add_argument("--loop", action="store_true",
                   help="start again at the end (the same samples; time goes on) until Ctrl-C")
    f.add_argument("--no-wait", dest="wait", action="store_false",
                   help="start the clock at once (default: when a client first subscribes)")
    f.add_argument("--layout", metavar="FILE",
                   help="also write a Foxglove layout for these channels (plots and a 3D view) to FILE")
    f.set_defaults(func=cmd_foxglove)

    r = sub.add_parser("presets", help="list the sensor presets, or show one (also as Kalibr / Gazebo noise)")
    r.add_argument("name", nargs="?", help="one preset (default: list them all)")
    r.add_argument("--json", action="store_true", help="everything, with provenance, as JSON")
    r.add_argument("--format", choices=("json", "kalibr", "gazebo"),
                   help="json (default with NAME), kalibr (imu.yaml) or gazebo (SDF <sensor type=\"imu\">)")
    r.add_argument("--rate-hz", dest="rate_hz", type=float, default=100.0,
                   help="update_rate of the kalibr/gazebo form (default 100; Gazebo's stddev is per sample)")
    r.add_argument("--rostopic", default="/imu0", help="the Kalibr form's rostopic (default /imu0)")
    r.add_argument("-o", "--output", help="write here instead of stdout")
    r.set_defaults(func=cmd_presets)

    n = sub.add_parser("import", help="Kalibr imu.yaml or Gazebo SDF IMU noise as a scenario sensor section")
    n.add_argument("file", help="imu.yaml (Kalibr) or .sdf/.xml/.urdf (Gazebo); '-' for stdin with --format")
    n.add_argument("--format", choices=("kalibr", "gazebo"), help="default: from the extension")
    n.add_argument("--rate-hz", dest="rate_hz", type=float,
                   help="the rate of a bare SDF <imu> that has no <update_rate>")
    n.add_argument("-o", "--output", help="write the JSON here instead of stdout")
    n.set_defaults(func=cmd_import)

    o = sub.add_parser("openapi", help="print (or write) the OpenAPI document")
    o.add_argument("-o", "--output", help="write to this file instead of stdout")
    o.set_defaults(func=cmd_openapi)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except _Exit as stop:
        return stop.code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
