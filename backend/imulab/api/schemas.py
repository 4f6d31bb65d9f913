"""Request and response models of the HTTP API (OpenAPI at /docs)."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from imulab.core import estimators
from imulab.core.kalman import DEFAULT_PRESET, FILTER_PRESETS, PRESETS

RUN_PRESETS = tuple(p.name for p in FILTER_PRESETS)
"""Presets a run may name: the directly resolved ones and the searches (best-for-attitude)."""

Triple = list[float] | float

MAX_NOISE = 1e12
"""Largest q or r accepted (signal unit^2): past it the filter's arithmetic loses every digit."""


def _check_triple(value: Triple | None, name: str, positive: bool) -> Triple | None:
    if value is None:
        return None
    values = value if isinstance(value, list) else [value]
    if isinstance(value, list) and len(value) not in (1, 3):
        raise ValueError(f"{name} must be one number or a list of 3 (one per axis)")
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite")
        if v > MAX_NOISE:
            raise ValueError(f"{name} must be at most {MAX_NOISE:g}")
        if positive and v <= 0:
            raise ValueError(f"{name} must be > 0")
        if not positive and v < 0:
            raise ValueError(f"{name} must be >= 0")
    return value


def _check_choice(value: str, choices: tuple[str, ...], what: str) -> str:
    if value not in choices:
        raise ValueError(f"unknown {what} {value!r}; choose from {', '.join(choices)}")
    return value


class SensorTuning(BaseModel):
    """Per-sensor overrides of a preset: explicit q and r (per axis or one for all), or a cutoff."""

    model_config = ConfigDict(extra="forbid")

    preset: str | None = Field(
        None, description=f"this sensor's preset, one of {', '.join(PRESETS)} (default: the run's)"
    )
    q: Triple | None = Field(None, description="process noise per step (signal unit^2)")
    r: Triple | None = Field(None, description="measurement noise (signal unit^2 for noise-model)")
    cutoff_hz: float | None = Field(None, gt=0, description="-3 dB frequency of the filter, Hz")
    enabled: bool = Field(True, description="false leaves this sensor unfiltered")

    @field_validator("preset")
    @classmethod
    def _preset(cls, v: str | None) -> str | None:
        return None if v is None else _check_choice(v, PRESETS, "preset")

    @field_validator("q")
    @classmethod
    def _q(cls, v: Triple | None) -> Triple | None:
        return _check_triple(v, "q", positive=False)

    @field_validator("r")
    @classmethod
    def _r(cls, v: Triple | None) -> Triple | None:
        return _check_triple(v, "r", positive=True)


class FilterRequest(BaseModel):
    """A filter run over the whole log (POST /datasets/{id}/filter)."""

    model_config = ConfigDict(extra="forbid")

    preset: str = Field(DEFAULT_PRESET, description=f"one of {', '.join(RUN_PRESETS)}")
    cutoff_hz: float | None = Field(None, gt=0, description="noise-model preset: cutoff for all")
    smooth: bool = Field(False, description="RTS smoother (zero lag, offline)")
    estimator: str = Field(
        estimators.DEFAULT_ESTIMATOR,
        description=f"attitude estimator, one of {', '.join(estimators.names())}",
    )
    sensors: dict[Literal["acc", "gyr", "mag"], SensorTuning] = Field(default_factory=dict)

    @field_validator("preset")
    @classmethod
    def _preset(cls, v: str) -> str:
        return _check_choice(v, RUN_PRESETS, "preset")

    @field_validator("estimator")
    @classmethod
    def _estimator(cls, v: str) -> str:
        return _check_choice(v, estimators.names(), "estimator")

    def as_dict(self) -> dict[str, Any]:
        return self.model_dump(exclude_none=True)


class PreviewRequest(FilterRequest):
    """Re-filter only the visible window (POST /datasets/{id}/preview)."""

    t0: float | None = None
    t1: float | None = None
    points: int = Field(2000, ge=4, le=20000)
    channels: list[str] = Field(default_factory=list)


class ConfirmRequest(BaseModel):
    """Store a previewed upload, optionally with a corrected column mapping."""

    model_config = ConfigDict(extra="forbid")

    mapping: dict[str, Any] | None = Field(
        None,
        description='channel -> source column (null drops it), e.g. {"acc_x": "AccX", "units": '
        '{"acc": "g"}}; see imulab.io.loader.load',
    )
    name: str | None = Field(None, max_length=200)


class PendingUpload(BaseModel):
    upload_id: str
    filename: str
    created: float = Field(description="Unix time the dry run was received, s")
    expires: float = Field(description="Unix time it is deleted unless confirmed, s")
    size: int = Field(description="bytes kept")


class PendingUploads(BaseModel):
    uploads: list[PendingUpload]
    max_uploads: int = Field(description="most dry runs kept at once (429 beyond)")
    max_bytes: int = Field(description="most bytes of dry runs kept at once (429 beyond)")


class UploadAnswer(BaseModel):
    """POST /datasets: the stored dataset, or (dry run) the upload waiting for confirmation."""

    dataset: dict[str, Any] | None = Field(None, description="the stored dataset's metadata")
    upload_id: str | None = Field(None, description="dry run: the id to confirm or discard")
    filename: str | None = Field(None, description="dry run: the cleaned file name")
    preview: dict[str, Any] = Field(description="n, rate, channels, mapping, units, warnings")


class StoredUpload(BaseModel):
    dataset: dict[str, Any]
    preview: dict[str, Any] | None = Field(
        None, description="the preview (null when the upload had been confirmed before)"
    )
    already_confirmed: bool = Field(
        False, description="true when an earlier confirm stored it: nothing new was stored"
    )


class RunCreated(BaseModel):
    run_id: str
    job_id: str | None
    status: str
    run: dict[str, Any] | None = None


class JobState(BaseModel):
    id: str
    kind: str
    dataset_id: str | None
    run_id: str | None
    status: str
    progress: float
    message: str
    error: str | None
    created: float
