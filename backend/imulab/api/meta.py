"""GET /api/v1/meta: the registries (estimators, filter presets, log formats) and the defaults.

The page builds its estimator and preset menus from this answer, so a new estimator or preset
needs no edit to the page.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, Field

from imulab.core import estimators
from imulab.core.kalman import DEFAULT_PRESET, FILTER_PRESETS
from imulab.io import loader  # noqa: F401  (the loader imports, so registers, every format)
from imulab.io.compression import COMPRESSIONS
from imulab.io.formats import formats

router = APIRouter(tags=["meta"])


class OptionInfo(BaseModel):
    name: str
    default: Any = Field(None, description="the default (null when it is not a plain value)")
    unit: str = Field(description='the unit ("" when it has none)')
    description: str


class EstimatorInfo(BaseModel):
    name: str
    label: str
    description: str
    options: list[OptionInfo]
    axes: list[int] = Field(description="6 (acc + gyr) and/or 9 (with the magnetometer)")
    online: bool = Field(description="causal (real time); false: forward-backward")
    requires: str | None = Field(description="the optional package it needs, if any")
    available: bool = Field(description="false when that package is not installed")


class PresetInfo(BaseModel):
    name: str
    label: str
    description: str
    needs_reference: bool
    search: bool = Field(description="a search against the reference, run as a job")


class FormatInfo(BaseModel):
    name: str
    label: str
    suffixes: list[str]
    multi_stream: bool = Field(description="the file holds several streams (topics)")


class Meta(BaseModel):
    estimators: list[EstimatorInfo]
    presets: list[PresetInfo]
    default_estimator: str
    default_preset: str
    formats: list[FormatInfo]
    upload_suffixes: list[str] = Field(
        description="file endings the upload accepts: text (plain or compressed), zip, and "
        "every registered format's (the page's file chooser offers them)"
    )


def meta() -> Meta:
    """The registries as :class:`Meta`."""
    return Meta(
        estimators=[EstimatorInfo(**e.to_json()) for e in estimators.estimators()],
        presets=[
            PresetInfo(
                name=p.name,
                label=p.label,
                description=p.description,
                needs_reference=p.needs_reference,
                search=p.search,
            )
            for p in FILTER_PRESETS
        ],
        default_estimator=estimators.DEFAULT_ESTIMATOR,
        default_preset=DEFAULT_PRESET,
        formats=[
            FormatInfo(
                name=f.name,
                label=f.label,
                suffixes=list(f.suffixes),
                multi_stream=f.streams is not None,
            )
            for f in formats()
        ],
        upload_suffixes=upload_suffixes(),
    )


def upload_suffixes() -> list[str]:
    """The file endings an upload may have: text logs (plain or in one of the compressions),
    zips, and the registered formats' own."""
    text = [".csv", ".txt", ".tsv", ".zip", *(suffix for _, _, suffix in COMPRESSIONS)]
    return list(dict.fromkeys([*text, *(s for f in formats() for s in f.suffixes)]))


@router.get(
    "/meta", response_model=Meta, summary="Estimators, filter presets and log formats offered"
)
async def get_meta() -> Meta:
    return meta()
