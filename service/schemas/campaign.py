"""The campaign spec document (request direction), version 1: a scenario plus a sweep.

A campaign runs one simulation per *unit*: every combination of a unit seed (the
unit-to-unit draw from the preset's tolerances, ``/sensor/unit_seed``), a noise seed
(``/seed``), a case and a grid point. Cases and grid axes override members of the
scenario by JSON pointer (RFC 6901) into the scenario document, as if the client had
written the value there: a temperature profile, a DLPF setting, a preset. Strict like the
scenario (docs/adr/0002-scenario-document.md): unknown members are errors, numbers are
bounded, every error names its member by JSON pointer into the spec.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import Field, JsonValue, field_validator, model_validator

from service.schemas.scenario import Scenario, Seed, Strict
from sim_core.simulation import MAX_SEED

CAMPAIGN_VERSION = 1
MAX_UNITS = 100_000  # units in one campaign (each one a simulation; the manifest lists every one)
MAX_GRID_AXES = 8
MAX_AXIS_VALUES = 1000
MAX_CASES = 1000
MAX_CASE_MEMBERS = 64
# members a sweep may not override: the seeds have sweep members of their own
SEED_POINTERS = {"/seed": "noise_seeds", "/sensor/unit_seed": "unit_seeds"}
RESERVED_COLUMNS = ("sample", "unit", "unit_seed", "seed", "case")

Pointer = Annotated[str, Field(pattern=r"^(/([^~/]|~[01])*)+$", max_length=500,
                               description="a JSON pointer (RFC 6901) into the scenario, e.g. "
                                           "/sensor/chip/dlpf_cfg")]
ParamName = Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]{0,63}$",
                                 description="the Parquet column of this parameter")]


class SeedSet(Strict):
    """Seeds: ``count`` consecutive ones from ``first``, or the list ``values``."""

    first: Seed = Field(default=0, description="the first seed (with count)")
    count: int | None = Field(default=None, ge=1, le=MAX_UNITS)
    values: list[Seed] | None = Field(default=None, min_length=1, max_length=MAX_UNITS)

    @model_validator(mode="after")
    def _one_form(self) -> SeedSet:
        if (self.count is None) == (self.values is None):
            raise ValueError("give count (with an optional first) or values")
        if self.values is not None:
            if "first" in self.model_fields_set:
                raise ValueError("first goes with count, not with values")
            if len(set(self.values)) != len(self.values):
                raise ValueError("values must not repeat")
        elif self.count is not None and self.first + self.count - 1 > MAX_SEED:
            raise ValueError(f"first + count - 1 must be at most {MAX_SEED}")
        return self

    def seeds(self) -> list[int]:
        if self.values is not None:
            return list(self.values)
        assert self.count is not None
        return list(range(self.first, self.first + self.count))


def _check_pointer(p: str) -> str:
    if p in SEED_POINTERS:
        raise ValueError(f"{p} is swept by sweep.{SEED_POINTERS[p]}, not by an override")
    for fixed, why in (("/version", "the scenario's version"),
                       ("/output", "the output columns (one schema for the whole dataset)")):
        if p == fixed or p.startswith(fixed + "/"):
            raise ValueError(f"{why} cannot be swept")
    return p


class GridAxis(Strict):
    """One axis of the cartesian grid: ``values`` set at ``pointer`` in turn."""

    name: ParamName
    pointer: Pointer
    values: list[JsonValue] = Field(min_length=1, max_length=MAX_AXIS_VALUES)

    @field_validator("pointer")
    @classmethod
    def _settable(cls, v: str) -> str:
        return _check_pointer(v)


class Case(Strict):
    """One case: a name (the ``case`` column) and the members it sets."""

    name: str = Field(min_length=1, max_length=200)
    set: dict[str, JsonValue] = Field(min_length=1, max_length=MAX_CASE_MEMBERS,
                                      description="JSON pointer into the scenario -> the value there")

    @field_validator("set")
    @classmethod
    def _pointers(cls, v: dict[str, Any]) -> dict[str, Any]:
        for p in v:
            if len(p) > 500 or not p.startswith("/") or "~" in p.replace("~0", "").replace("~1", ""):
                raise ValueError(f"{p!r} is not a JSON pointer (RFC 6901) such as /temperature")
            _check_pointer(p)
        return v


class Sweep(Strict):
    """What varies from unit to unit. Units are every combination, in this order (the last
    varies fastest): unit seed, noise seed, case, then the grid axes in order."""

    unit_seeds: SeedSet | None = Field(
        default=None, description="unit-to-unit draws (/sensor/unit_seed); null: the scenario's own")
    noise_seeds: SeedSet | None = Field(
        default=None, description="noise seeds (/seed); null: the scenario's own")
    cases: list[Case] = Field(default_factory=list, max_length=MAX_CASES)
    grid: list[GridAxis] = Field(default_factory=list, max_length=MAX_GRID_AXES)

    @model_validator(mode="after")
    def _consistent(self) -> Sweep:
        names = [a.name for a in self.grid] + (["case"] if self.cases else [])
        for name in names:
            if names.count(name) > 1:
                raise ValueError(f"parameter name {name!r} is used twice")
        for a in self.grid:
            if a.name in RESERVED_COLUMNS:
                raise ValueError(f"parameter name {a.name!r} is reserved ({', '.join(RESERVED_COLUMNS)})")
        pointers = [a.pointer for a in self.grid]
        if len(set(pointers)) != len(pointers):
            raise ValueError("two grid axes set the same pointer")
        case_names = [c.name for c in self.cases]
        if len(set(case_names)) != len(case_names):
            raise ValueError("case names must not repeat")
        if self.n_units > MAX_UNITS:
            raise ValueError(f"the sweep makes {self.n_units} units; a campaign has at most {MAX_UNITS}")
        return self

    @property
    def n_units(self) -> int:
        n_u = len(self.unit_seeds.seeds()) if self.unit_seeds else 1
        n_s = len(self.noise_seeds.seeds()) if self.noise_seeds else 1
        return n_u * n_s * max(1, len(self.cases)) * math.prod(len(a.values) for a in self.grid)


class CampaignOutput(Strict):
    """How the dataset is written; the sample columns are the scenario's ``output``."""

    dtype: Literal["float64", "float32"] = Field(default="float64", description="float columns")
    compression: Literal["zstd", "snappy", "gzip", "none"] = "zstd"
    piece_samples: int = Field(
        default=262_144, ge=1, le=1 << 24,
        description="samples per task and per Parquet file, rounded down to whole generation blocks "
                    "(at least one)")


class CampaignSpec(Strict):
    """A campaign: a scenario, a sweep and output options (docs/api.md, "Campaigns")."""

    version: Literal[1] = Field(description="document version; this service reads version 1")
    name: str | None = Field(default=None, max_length=200)
    description: str | None = Field(default=None, max_length=5000)
    scenario: Scenario
    sweep: Sweep = Field(default_factory=Sweep)
    output: CampaignOutput = Field(default_factory=CampaignOutput)
