"""A campaign spec -> the list of units to run, each one converted to core terms.

:func:`expand` is the pure part: the spec and the client's scenario document in, the
variants (one per case and grid point, with the members they set) and the units (a variant
with a unit seed and a noise seed) out, in the spec's order. :func:`plan_campaign` validates
every variant as a scenario and converts every unit (the same ``validate_scenario`` and
``scenario_to_config`` as a batch), so an override that makes an invalid scenario is a 422
at that override's pointer in the spec.
"""

from __future__ import annotations

import copy
import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pydantic import ValidationError

from service.convert import (
    ConvertedScenario,
    parse_json,
    scenario_to_config,
    sensor_overrides,
    validate_scenario,
)
from service.problems import FieldError, ProblemError, ScenarioError, escape_pointer_token, validation_problem
from service.schemas.campaign import RESERVED_COLUMNS, CampaignSpec
from service.schemas.scenario import Scenario
from sim_core.campaign import ColumnSpec, ParamColumn, ParamValue, unit_piece_count, unit_pieces
from sim_core.presets import load_preset
from sim_core.simulation import Simulation


@dataclass(frozen=True)
class Override:
    """``value`` set at ``pointer`` in the scenario; ``source`` is where the spec says so."""

    pointer: str
    value: Any
    source: str


@dataclass(frozen=True)
class Variant:
    """One case and grid point: the parameter values (columns) and the members they set."""

    index: int
    params: dict[str, ParamValue]
    overrides: tuple[Override, ...]


@dataclass(frozen=True)
class UnitSpec:
    unit: int
    variant: int
    unit_seed: int | None
    seed: int


def _unescape(token: str) -> str:
    return token.replace("~1", "/").replace("~0", "~")


def set_pointer(doc: Mapping[str, Any], pointer: str, value: Any) -> dict[str, Any]:
    """A copy of the JSON object ``doc`` with ``value`` at ``pointer`` (RFC 6901). Missing
    objects on the way are created (as if the client had written the member); an array index
    must exist. ``ValueError`` naming the token when the pointer cannot be followed."""
    out = copy.deepcopy(dict(doc))
    tokens = [_unescape(t) for t in pointer.split("/")[1:]]
    node: Any = out
    for i, tok in enumerate(tokens):
        last = i == len(tokens) - 1
        where = "/" + "/".join(escape_pointer_token(t) for t in tokens[:i])
        if isinstance(node, dict):
            if last:
                node[tok] = copy.deepcopy(value)
            else:
                node = node.setdefault(tok, {})
        elif isinstance(node, list):
            if not (tok.isdigit() and int(tok) < len(node)) or (len(tok) > 1 and tok.startswith("0")):
                raise ValueError(f"{where} is an array of {len(node)} items; "
                                 f"{tok!r} is not one of its indices")
            if last:
                node[int(tok)] = copy.deepcopy(value)
            else:
                node = node[int(tok)]
        else:
            raise ValueError(f"{where or '/'} is not an object or array, so it has no member {tok!r}")
    return out


def param_value(v: Any) -> ParamValue:
    """A sweep value as a column value: a scalar as itself, anything else as compact JSON."""
    if isinstance(v, bool | int | float | str):
        return v
    return json.dumps(v, sort_keys=True, separators=(",", ":"))


def param_type(values: Sequence[Any]) -> str:
    """The Arrow type of a parameter column holding ``values`` (one type for all of them)."""
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int64"
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return "float64"
    return "string"


def _as_type(v: ParamValue, arrow_type: str) -> ParamValue:
    if arrow_type == "float64":
        return float(v)
    if arrow_type == "string" and not isinstance(v, str):
        return json.dumps(v)
    return v


def expand(spec: CampaignSpec) -> tuple[list[Variant], list[UnitSpec], list[ParamColumn]]:
    """The variants, the units and the sweep's parameter columns of ``spec`` (pure).

    Units are numbered 0.. in the order unit seed, noise seed, case, grid axes (the last
    varies fastest). A unit's seeds are the sweep's, else the scenario's own."""
    sw = spec.sweep
    columns: list[ParamColumn] = []
    if sw.cases:
        columns.append(ParamColumn(name="case", arrow_type="string"))
    axis_types = [param_type([param_value(v) for v in a.values]) for a in sw.grid]
    columns += [ParamColumn(name=a.name, arrow_type=t) for a, t in zip(sw.grid, axis_types, strict=True)]  # type: ignore[arg-type]
    case_choices: list[tuple[int, Any] | None] = [*enumerate(sw.cases)] or [None]
    axis_choices = [list(enumerate(a.values)) for a in sw.grid]
    variants: list[Variant] = []
    for case_item, *point in itertools.product(case_choices, *axis_choices):
        params: dict[str, ParamValue] = {}
        overrides: list[Override] = []
        if case_item is not None:
            ci, case = case_item
            params["case"] = case.name
            overrides += [Override(pointer=p, value=v,
                                   source=f"/sweep/cases/{ci}/set/{escape_pointer_token(p)}")
                          for p, v in case.set.items()]
        for ai, (axis, (vi, v)) in enumerate(zip(sw.grid, point, strict=True)):
            params[axis.name] = _as_type(param_value(v), axis_types[ai])
            overrides.append(Override(pointer=axis.pointer, value=v, source=f"/sweep/grid/{ai}/values/{vi}"))
        variants.append(Variant(index=len(variants), params=params, overrides=tuple(overrides)))
    unit_seeds: list[int | None] = (list(sw.unit_seeds.seeds()) if sw.unit_seeds
                                    else [spec.scenario.sensor.unit_seed])
    noise_seeds = sw.noise_seeds.seeds() if sw.noise_seeds else [spec.scenario.seed]
    units = [UnitSpec(unit=i, variant=v.index, unit_seed=u, seed=s)
             for i, (u, s, v) in enumerate(itertools.product(unit_seeds, noise_seeds, variants))]
    return variants, units, columns


class OverrideError(ValueError):
    def __init__(self, override: Override, msg: str) -> None:
        super().__init__(msg)
        self.override = override


def variant_document(scenario: Mapping[str, Any], variant: Variant) -> dict[str, Any]:
    """The scenario document of ``variant``: the client's scenario with its overrides set
    (pure). ``OverrideError`` naming the override whose pointer cannot be followed."""
    doc = dict(scenario)
    for o in variant.overrides:
        try:
            doc = set_pointer(doc, o.pointer, o.value)
        except ValueError as exc:
            raise OverrideError(o, str(exc)) from None
    return doc


def unit_document(scenario: Mapping[str, Any], variant: Variant, unit: UnitSpec) -> dict[str, Any]:
    """The concrete scenario document of one unit (pure): its variant's, with the unit's seeds."""
    doc = set_pointer(variant_document(scenario, variant), "/seed", unit.seed)
    return set_pointer(doc, "/sensor/unit_seed", unit.unit_seed)


# ------------------------------------------------------------------------ validation

# Most pieces (Dask tasks) in one campaign. Each costs the scheduler about a millisecond and the
# plan a tuple; at the default piece size (262,144 samples) 100,000 pieces are 2.6e10 samples,
# above the default IMUTWIN_MAX_CAMPAIGN_SAMPLES, so only small piece_samples reach it.
MAX_PIECES = 100_000


def invalid_campaign(pointer: str, detail: str, code: str = "value_error") -> ProblemError:
    return ProblemError(422, "invalid-campaign", f"{pointer or '/'}: {detail}",
                        [FieldError(detail=detail, pointer=pointer, code=code)])


def _tokens(p: str) -> list[str]:
    return p.split("/")[1:]


def spec_pointer(scenario_pointer: str, overrides: Sequence[Override]) -> str:
    """Where in the spec a problem at ``scenario_pointer`` of a variant comes from: under an
    override's pointer, that override's value (and the rest of the path inside it); else
    the override nearest to it (the base scenario is valid on its own, so one of them made
    the difference); with no override, the base scenario."""
    for o in overrides:
        if scenario_pointer == o.pointer or scenario_pointer.startswith(o.pointer + "/"):
            return o.source + scenario_pointer[len(o.pointer):]
    if not overrides:
        return "/scenario" + scenario_pointer

    def shared(o: Override) -> int:
        n = 0
        for a, b in zip(_tokens(o.pointer), _tokens(scenario_pointer), strict=False):
            if a != b:
                break
            n += 1
        return n
    return max(overrides, key=shared).source


def _variant_problem(exc: ProblemError, variant: Variant) -> ProblemError:
    errors = []
    for e in exc.errors:
        at = e.pointer or ""
        where = spec_pointer(at, variant.overrides)
        detail = e.detail if where.endswith(at) and at else f"{at or '/'} of the scenario: {e.detail}"
        errors.append(FieldError(detail=detail, pointer=where, code=e.code))
    first = errors[0] if errors else FieldError(detail=exc.detail, pointer="")
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    params = ", ".join(f"{k}={v}" for k, v in variant.params.items())
    return ProblemError(422, "invalid-campaign",
                        f"{first.pointer or '/'}: {first.detail} (with {params}){more}", errors)


@dataclass(frozen=True)
class PlannedUnit:
    spec: UnitSpec
    converted: ConvertedScenario
    pieces: tuple[tuple[int, int], ...]
    params: dict[str, ParamValue]
    drawn: dict[str, Any]  # the unit's truth: edge values of its sensor terms, turn-on biases

    @property
    def n_samples(self) -> int:
        return self.converted.config.n_samples


@dataclass(frozen=True)
class CampaignPlan:
    spec: CampaignSpec
    document: dict[str, Any]  # the spec as the client sent it
    variants: list[Variant]
    variant_scenarios: list[dict[str, Any]]  # each variant's scenario, normalised (defaults filled)
    units: list[PlannedUnit]
    params: list[ParamColumn]
    columns: tuple[ColumnSpec, ...]
    column_units: dict[str, str]

    @property
    def n_pieces(self) -> int:
        return sum(len(u.pieces) for u in self.units)

    @property
    def n_samples(self) -> int:
        return sum(u.n_samples for u in self.units)


def validate_campaign(document: Any) -> CampaignSpec:
    """A parsed JSON document validated as a campaign spec, or a 422 problem."""
    if not isinstance(document, dict):
        raise invalid_campaign("", "the campaign spec must be a JSON object", "model_type")
    try:
        spec = CampaignSpec.model_validate(document)
    except ValidationError as exc:
        p = validation_problem(exc, document)
        raise ProblemError(422, "invalid-campaign", p.detail, p.errors) from None
    return spec


def _truth(unit: UnitSpec, scenario: Scenario, conv: ConvertedScenario) -> dict[str, Any]:
    preset = load_preset(scenario.sensor.preset)
    values = preset.edge_values(unit_seed=unit.unit_seed, overrides=sensor_overrides(scenario))
    sim = Simulation(conv.config, seed=conv.seed)
    return {"preset": preset.name, "gyro": values["gyro"], "accel": values["accel"],
            "turn_on_bias_rad_s": sim.turn_on_bias_rad_s.tolist(),
            "turn_on_bias_m_s2": sim.turn_on_bias_m_s2.tolist()}


def too_large(n_samples: int, max_samples: int) -> ProblemError:
    return ProblemError(
        413, "campaign-too-large",
        f"the campaign has {n_samples} samples; this server runs at most {max_samples} in one "
        "campaign (IMUTWIN_MAX_CAMPAIGN_SAMPLES): fewer units, shorter scenarios, or the CLI on "
        "your own cluster",
        [FieldError(detail=f"{n_samples} samples > {max_samples}", pointer="/sweep",
                    code="too_many_samples")],
        extra={"n_samples": n_samples, "max_campaign_samples": max_samples})


def plan_campaign(document: Any, *, max_samples: int | None = None) -> CampaignPlan:
    """Validate the spec, every variant and every unit; the plan to run, or a 422 problem
    whose pointers are into the spec (413 past ``max_samples`` in all, checked once every
    variant's length is known, before the other units are converted)."""
    spec = validate_campaign(document)
    base = document["scenario"]
    variants, units, params = expand(spec)
    scenarios: list[Scenario] = []
    for v in variants:
        try:
            doc = variant_document(base, v)
        except OverrideError as exc:
            o = exc.override
            where = o.source.rsplit("/values/", 1)[0] + "/pointer" if "/grid/" in o.source else o.source
            raise invalid_campaign(where, f"{o.pointer}: {exc}") from None
        try:
            scenarios.append(validate_scenario(doc))
        except ProblemError as exc:
            raise _variant_problem(exc, v) from None
    column_names = set(RESERVED_COLUMNS)
    converted: list[tuple[UnitSpec, ConvertedScenario, dict[str, ParamValue], dict[str, Any]]] = []
    out_spec = None
    variant_samples: dict[int, int] = {}
    for u in units:
        if max_samples is not None and len(variant_samples) == len(variants) and u.unit == len(variants):
            total = sum(variant_samples[x.variant] for x in units)
            if total > max_samples:
                raise too_large(total, max_samples)
        v = variants[u.variant]
        sc = scenarios[u.variant]
        sc = sc.model_copy(update={"seed": u.seed,
                                   "sensor": sc.sensor.model_copy(update={"unit_seed": u.unit_seed})})
        try:
            conv = scenario_to_config(sc)
        except ScenarioError as exc:
            where = spec_pointer(exc.pointer, v.overrides)
            if not v.overrides and spec.sweep.unit_seeds is not None and exc.pointer.startswith("/sensor"):
                where = "/sweep/unit_seeds"
            raise invalid_campaign(where, f"unit {u.unit} (unit seed {u.unit_seed}, seed {u.seed}): "
                                   f"{exc.pointer or '/'} of the scenario: {exc.detail}") from None
        if out_spec is None:
            out_spec = conv.output
            clash = column_names & set(out_spec.names) | {p.name for p in params} & set(out_spec.names)
            if clash:  # pragma: no cover - parameter names are lower case, columns carry units
                raise invalid_campaign("/sweep", f"parameter names {sorted(clash)} are output columns")
        variant_samples.setdefault(u.variant, conv.config.n_samples)
        converted.append((u, conv, dict(v.params), _truth(u, sc, conv)))
    assert out_spec is not None
    total = sum(conv.config.n_samples for _, conv, _, _ in converted)
    if max_samples is not None and total > max_samples:
        raise too_large(total, max_samples)
    # the pieces are counted before they are made: a tuple per piece of a huge campaign in small
    # pieces would hold gigabytes before any limit said no
    n_pieces = sum(unit_piece_count(conv.config, spec.output.piece_samples) for _, conv, _, _ in converted)
    if n_pieces > MAX_PIECES:
        raise invalid_campaign("/output/piece_samples",
                               f"{spec.output.piece_samples} samples a piece make {n_pieces} pieces (tasks); "
                               f"at most {MAX_PIECES} in one campaign: larger pieces")
    size = spec.output.piece_samples
    planned = [PlannedUnit(spec=u, converted=conv, pieces=tuple(unit_pieces(conv.config, size)),
                           params=params_, drawn=drawn) for u, conv, params_, drawn in converted]
    cols = tuple(ColumnSpec(name=c.name, attr=c.attr, axis=c.axis, scale=c.scale) for c in out_spec.columns)
    return CampaignPlan(spec=spec, document=document, variants=variants,
                        variant_scenarios=[s.model_dump(mode="json") for s in scenarios], units=planned,
                        params=params, columns=cols, column_units={c.name: c.unit for c in out_spec.columns})


def parse_campaign(body: bytes | str, *, max_samples: int | None = None) -> CampaignPlan:
    """Raw JSON to a campaign plan, or a ProblemError (400 malformed, 422 invalid, 413 large)."""
    return plan_campaign(parse_json(body), max_samples=max_samples)
