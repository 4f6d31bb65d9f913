"""GET /api/v1/datasets/{id}/report.html: one dataset's self-contained report page.

The page (imulab.service.report) renders the same answers the API gives: the Allan answer of
GET .../allan, the newest finished run of GET /runs/{id}, and the verdicts of POST /spec/check
for the optional ``spec`` query parameter (a spec as JSON). Figures are drawn here, in the
layer that may use imulab.viz, and embedded as inline SVG.
"""

from __future__ import annotations

import io
import json
import re
from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.responses import HTMLResponse

from imulab.api.datasets import _allan
from imulab.api.deps import ServicesDep
from imulab.errors import InputError
from imulab.service import datasheet, report
from imulab.service.store import Store, check_id

router = APIRouter(tags=["report"])
MAX_SPEC_CHARS = 20_000


def figure_svg(fig: Any) -> str:
    """A matplotlib figure as an inline ``<svg>`` element (no XML prolog, no metadata block)."""
    from imulab.viz.figures import plt  # lazy: matplotlib only when a report is drawn

    buf = io.StringIO()
    try:
        fig.savefig(buf, format="svg", metadata={"Date": None})
    finally:
        plt.close(fig)
    text = buf.getvalue()
    text = text[text.index("<svg") :]
    return re.sub(r"<metadata>.*?</metadata>", "", text, flags=re.S)


def parse_spec_query(text: str | None) -> dict[str, Any] | None:
    """The ``spec`` query parameter (JSON) as a mapping, None when absent; InputError otherwise."""
    if text is None or not text.strip():
        return None
    if len(text) > MAX_SPEC_CHARS:
        raise InputError(f"spec: at most {MAX_SPEC_CHARS} characters of JSON")
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"spec is not valid JSON: {exc.msg} at character {exc.pos}") from None
    except RecursionError:
        raise InputError("spec is nested too deeply") from None
    if not isinstance(value, dict):
        raise InputError('spec must be a JSON object, e.g. {"gyr": {"white": {"max": 0.3, ...}}}')
    return value


def render(
    store: Store,
    meta: dict[str, Any],
    allan: dict[str, Any],
    check: dict[str, Any] | None,
) -> str:
    """The report's HTML: figures drawn, the newest finished run looked up (CPU: on the pool)."""
    from imulab.viz.figures import allan_figure, attitude_figure  # lazy: matplotlib

    run = report.newest_done_run(store, meta["id"])
    allan_svg = figure_svg(allan_figure(allan)) if allan.get("sensors") else ""
    attitude_svg = ""
    if run is not None:
        series = report.attitude_series(store, meta["id"], run["id"])
        if series is not None:
            attitude_svg = figure_svg(attitude_figure(*series))
        run = {k: v for k, v in run.items() if k != "file"}
    return report.build_report(meta, allan, check, run, allan_svg, attitude_svg)


@router.get(
    "/datasets/{dataset_id}/report.html",
    response_class=HTMLResponse,
    summary="A self-contained report page: Allan figure, noise table, verdicts, run, attitude",
    responses={200: {"content": {"text/html": {}}, "description": "the report page"}},
)
async def get_report(
    dataset_id: str,
    services: ServicesDep,
    spec: Annotated[
        str | None, Query(description='a datasheet spec as JSON: {"gyr": {"white": {...}}}')
    ] = None,
) -> HTMLResponse:
    check_id(dataset_id, "dataset")
    meta = services.store.dataset(dataset_id)
    mapping = parse_spec_query(spec)
    allan = await _allan(services, dataset_id)
    check = datasheet.check(mapping, allan) if mapping is not None else None
    page = await services.run(render, services.store, meta, allan, check)
    return HTMLResponse(page, headers={"Cache-Control": "no-store"})
