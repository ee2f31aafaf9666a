"""The sensor preset catalogue, with the provenance of every number."""

from __future__ import annotations

from fastapi import APIRouter

from service.problems import ProblemError
from service.routes import problem_responses
from service.schemas.responses import PresetListResponse, PresetResponse, PresetSummaryInfo
from sim_core.presets import load_preset, preset_names

router = APIRouter(prefix="/v1/presets", tags=["presets"])


@router.get("", operation_id="listPresets", summary="List the sensor presets")
def list_presets() -> PresetListResponse:
    items = []
    for name in preset_names():
        p = load_preset(name)
        items.append(PresetSummaryInfo(name=p.name, title=p.title, chip=p.chip, href=f"/v1/presets/{p.name}"))
    return PresetListResponse(presets=items)


@router.get("/{name}", operation_id="getPreset", summary="One preset: typical values, tolerances, provenance",
            responses=problem_responses(404, 422))
def get_preset(name: str) -> PresetResponse:
    if name not in preset_names():
        raise ProblemError(404, "not-found", f"no preset {name!r}; known: {', '.join(preset_names())}")
    return PresetResponse.model_validate(load_preset(name).as_dict())
