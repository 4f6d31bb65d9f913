"""``/docs``: Swagger UI served from the installed ``swagger-ui-bundle`` package, never a CDN.

Without the package (or its files) the page is not offered at all, rather than a blank page that
tries to reach the internet; ``/openapi.json`` stays available either way.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse

ASSETS = ("swagger-ui-bundle.js", "swagger-ui.css", "favicon-32x32.png")
ASSET_PREFIX = "/vendor/swagger"


def swagger_dir() -> Path | None:
    """The folder of Swagger UI's built files in the installed package, or None."""
    spec = importlib.util.find_spec("swagger_ui_bundle")
    if spec is None or not spec.submodule_search_locations:
        return None
    vendor = Path(next(iter(spec.submodule_search_locations))) / "vendor"
    for folder in sorted(vendor.glob("swagger-ui-*"), reverse=True):
        if all((folder / name).is_file() for name in ASSETS):
            return folder
    return None


def docs_router(title: str, openapi_url: str) -> APIRouter | None:
    """The routes of ``/docs`` and its assets, or None when Swagger UI is not installed."""
    folder = swagger_dir()
    if folder is None:
        return None
    router = APIRouter(include_in_schema=False)

    @router.get("/docs", response_class=HTMLResponse)
    async def swagger_page() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=openapi_url,
            title=f"{title} - API",
            swagger_js_url=f"{ASSET_PREFIX}/swagger-ui-bundle.js",
            swagger_css_url=f"{ASSET_PREFIX}/swagger-ui.css",
            swagger_favicon_url=f"{ASSET_PREFIX}/favicon-32x32.png",
        )

    @router.get(ASSET_PREFIX + "/{name}", response_class=FileResponse)
    async def swagger_asset(name: str) -> FileResponse:
        if name not in ASSETS:
            raise HTTPException(404, f"no file {name[:40]!r}")
        media = {"js": "text/javascript", "css": "text/css", "png": "image/png"}
        return FileResponse(
            folder / name,
            media_type=media[name.rsplit(".", 1)[1]],
            headers={"Cache-Control": "public, max-age=86400"},
        )

    return router
