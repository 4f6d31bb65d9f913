"""/api/v1/spec: datasheet units and preset datasheets; a spec checked against a dataset.

The spec is the mapping of ``imulab batch --spec`` (imulab.core.spec); units are converted here,
so the page never re-implements them.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body
from pydantic import BaseModel, Field

from imulab.api.datasets import _allan
from imulab.api.deps import ServicesDep
from imulab.service import datasheet
from imulab.service.store import check_id

router = APIRouter(tags=["spec"])


class PresetDatasheet(BaseModel):
    description: str
    spec: dict[str, dict[str, dict[str, Any]]] = Field(
        description="sensor -> term -> {max, unit}, the format of imulab batch --spec"
    )


class SpecInfo(BaseModel):
    units: dict[str, dict[str, dict[str, Any]]] = Field(
        description="sensor -> term -> {si_unit, units: datasheet units accepted}"
    )
    presets: dict[str, PresetDatasheet] = Field(description="the simulator's sensor presets")
    bias_floor_factor: float = Field(description="flat Allan deviation / bias instability")


class SpecCheckRequest(BaseModel):
    dataset_id: str = Field(max_length=64)
    spec: dict[str, dict[str, dict[str, Any]]] = Field(
        description='sensor -> term -> {max, unit}, e.g. {"gyr": {"white": {"max": 0.3, '
        '"unit": "deg/sqrt(h)"}}}'
    )


class LimitVerdict(BaseModel):
    sensor: str
    term: str
    value: float = Field(description="the limit as given, in unit")
    unit: str
    max_si: float
    si_unit: str
    fitted_si: list[float | None]
    fitted: list[float | None] = Field(description="the fitted value per axis, in unit")
    # a field named "pass" is a keyword in Python: aliased
    passed: list[bool | None] = Field(alias="pass", description="per axis; null: not identified")
    line: dict[str, Any] | None = Field(description="the Allan plot line, SI")

    model_config = {"populate_by_name": True}


class SpecCheck(BaseModel):
    limits: list[LimitVerdict]
    passed: bool | None = Field(alias="pass")
    missing: list[str] = Field(description="sensors of the spec the dataset does not have")
    axes: list[str]

    model_config = {"populate_by_name": True}


@router.get("/spec", response_model=SpecInfo, summary="Datasheet units and preset datasheets")
async def get_spec() -> SpecInfo:
    return SpecInfo(
        units=datasheet.unit_choices(),
        presets={k: PresetDatasheet(**v) for k, v in datasheet.preset_specs().items()},
        bias_floor_factor=datasheet.BIAS_FLOOR_FACTOR,
    )


@router.post(
    "/spec/check",
    response_model=SpecCheck,
    response_model_by_alias=True,
    summary="A datasheet spec against a dataset's noise fit: limits in SI and verdicts",
)
async def check_spec(
    services: ServicesDep, body: Annotated[SpecCheckRequest, Body()]
) -> dict[str, Any]:
    check_id(body.dataset_id, "dataset")
    services.store.dataset(body.dataset_id)
    allan = await _allan(services, body.dataset_id)
    return datasheet.check(body.spec, allan)
