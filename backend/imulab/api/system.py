"""/api/v1/health and the static side: the page, its ES modules and the local plotly.js."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse

from imulab import __version__

router = APIRouter(tags=["system"])
static_router = APIRouter(include_in_schema=False)


@router.get("/health", summary="Liveness, version and what this server offers")
async def health(request: Request) -> dict[str, Any]:
    settings = request.app.state.settings
    return {
        "status": "ok",
        "version": __version__,
        "viser": bool(getattr(request.app.state, "viser_enabled", False)),
        "max_upload_bytes": settings.max_upload_bytes,
        "max_samples": settings.max_samples,
        "token_required": bool(settings.token),
    }


def plotly_js() -> Path:
    """plotly.min.js from the installed plotly Python package (never a CDN)."""
    spec = importlib.util.find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:
        raise HTTPException(404, "the plotly package is not installed")
    path = Path(next(iter(spec.submodule_search_locations))) / "package_data" / "plotly.min.js"
    if not path.is_file():
        raise HTTPException(404, "plotly.min.js is missing from the plotly package")
    return path


@static_router.get("/vendor/plotly.min.js")
async def vendor_plotly() -> FileResponse:
    return FileResponse(
        plotly_js(),
        media_type="text/javascript",
        headers={"Cache-Control": "public, max-age=86400"},
    )


@static_router.get("/")
async def index(request: Request) -> FileResponse:
    folder: Path = request.app.state.frontend_dir
    page = folder / "index.html"
    if not page.is_file():
        raise HTTPException(404, f"the dashboard page is missing ({page})")
    return FileResponse(page, media_type="text/html", headers={"Cache-Control": "no-cache"})
