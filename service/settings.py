"""Service settings, read from the environment (``IMUTWIN_`` prefix) by pydantic-settings.

Read inside :func:`service.app.create_app` (or the CLI), never at import. A bad value is a
``pydantic.ValidationError`` naming the variable: startup fails loudly instead of serving
with a guess.
"""

from __future__ import annotations

import json
import os
from typing import Annotated, Any, Literal
from urllib.parse import urlsplit

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

ENV_PREFIX = "IMUTWIN_"
LogLevel = Literal["critical", "error", "warning", "info", "debug", "trace"]


class Settings(BaseSettings):
    """Everything an operator may set. Every limit is positive; see docs/api.md."""

    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, extra="forbid", frozen=True)

    host: str = Field(default="127.0.0.1", min_length=1, description="address `imutwin serve` binds")
    port: int = Field(default=8000, ge=1, le=65535, description="TCP port `imutwin serve` binds")
    max_samples_per_batch: int = Field(
        default=4_000_000, ge=1, le=1_000_000_000,
        description="largest batch (output samples) POST /v1/simulations accepts; more is a 413")
    max_json_batch_bytes: int = Field(
        default=256 * 1024 * 1024, ge=1024, le=64 * 1024**3,
        description="columnar JSON gathers the batch's columns in memory first: at most this many bytes "
                    "of arrays (8 per value, 2 per count); more is a 413 (CSV, NDJSON and NPY stream)")
    max_trajectory_rows: int = Field(
        default=200_000, ge=2, le=100_000_000,
        description="most rows of a recorded trajectory (motion times_s) a scenario may hold; more is a 413 "
                    "naming the array (building the rotation spline costs ~1 s per 100,000 rows)")
    max_streams: int = Field(
        default=8, ge=1, le=10_000, description="concurrent sample streams; more is a 429")
    max_devices: int = Field(default=8, ge=1, le=10_000, description="concurrent emulated devices")
    max_message_bytes: int = Field(
        default=8 * 1024 * 1024, ge=1024, le=1024**3,
        description="largest request body or WebSocket message, bytes; more is a 413 (1009 on a socket)")
    max_stream_duration_s: float = Field(
        default=3600.0, gt=0, le=30 * 86400, allow_inf_nan=False,
        description="longest stream, seconds of simulated time")
    max_device_session_s: float = Field(
        default=3600.0, gt=0, le=30 * 86400, allow_inf_nan=False,
        description="longest register-level device session (/v1/devices), wall-clock seconds")
    cors_origins: Annotated[list[str], NoDecode] = Field(
       default_factory=list,
        description="origins allowed by CORS: a JSON list or comma-separated ('*' for any)")
    log_level: LogLevel = Field(default="info", description="uvicorn and service log level")

    @field_validator("log_level", mode="before")
    @classmethod
    def _lower(cls, v: Any) -> Any:
        return v.strip().lower() if isinstance(v, str) else v

    @field_validator("cors_origins", mode="before")
    @classmethod
    def _split_origins(cls, v: Any) -> Any:
        if isinstance(v, str):
            s = v.strip()
            if s.startswith("["):
                return json.loads(s)
            return [o.strip() for o in s.split(",") if o.strip()]
        return v

    @field_validator("cors_origins")
    @classmethod
    def _check_origins(cls, v: list[str]) -> list[str]:
        for origin in v:
            if origin == "*":
                continue
            parts = urlsplit(origin)
            if parts.scheme not in ("http", "https") or not parts.netloc or parts.path not in ("", "/"):
                raise ValueError(f"CORS origin {origin!r} must be '*' or scheme://host[:port]")
        return [o.rstrip("/") for o in v]


def unknown_env_settings(environ: dict[str, str] | None = None) -> list[str]:
    """``IMUTWIN_*`` variables that name no setting (likely typos), for a startup warning."""
    env = os.environ if environ is None else environ
    known = {ENV_PREFIX + name.upper() for name in Settings.model_fields}
    return sorted(k for k in env if k.upper().startswith(ENV_PREFIX) and k.upper() not in known)
