"""The JSON form of a recording upload (``POST /v1/recordings/analyze`` with
``Content-Type: application/json``): the same six columns as the CSV form, as rows."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from sim_core.allan import MIN_SAMPLES  # the fewest samples the Allan analysis reads

Finite = Annotated[float, Field(allow_inf_nan=False)]


class RecordingUpload(BaseModel):
    """Rows ``[ax, ay, az, gx, gy, gz]`` (raw counts or SI, see the ``units`` parameter) and,
    optionally, the rate they were sampled at (the CSV form's ``Fs`` header line; the
    ``fs_hz`` query parameter, if given, wins)."""

    model_config = ConfigDict(extra="forbid", strict=False)

    fs_hz: float | None = Field(default=None, gt=0, le=100_000, allow_inf_nan=False,
                                description="sample rate, Hz (else the fs_hz query parameter)")
    rows: list[tuple[Finite, Finite, Finite, Finite, Finite, Finite]] = Field(
        min_length=MIN_SAMPLES, description="one row per sample: ax, ay, az, gx, gy, gz (the analysis needs "
                                            f"at least {MIN_SAMPLES} samples and 10 s)")
