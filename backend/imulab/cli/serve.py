"""``imulab serve``: the web dashboard (uvicorn, one worker) on 127.0.0.1:8000 by default."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from imulab.errors import InputError

if TYPE_CHECKING:
    from imulab.service.settings import Settings


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "serve",
        help="run the web dashboard",
        description="Serve the dashboard and its HTTP API (OpenAPI at /docs). Binds to loopback "
        "unless --host says otherwise; set IMULAB_TOKEN to require a token on every API route.",
    )
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    p.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="store folder (default $IMULAB_DATA_DIR or ./imulab-data)",
    )
    p.add_argument(
        "--demo",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="store a simulated demo log when the store is empty (default on)",
    )
    p.add_argument("--max-upload-mb", type=float, default=None, help="upload limit (default 1024)")
    p.add_argument(
        "--max-samples",
        type=int,
        default=None,
        help="largest log accepted, in samples (default $IMULAB_MAX_SAMPLES or 20,000,000)",
    )
    p.add_argument("--log-level", default="info", help="uvicorn log level (default info)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import uvicorn

    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.api.serving import exposure_warning, raise_open_files_limit, uvicorn_options
    from imulab.app import create_app

    settings = settings_of(args)
    warning = exposure_warning(args.host, settings.token)
    if warning:
        print(warning, file=sys.stderr, flush=True)
    raise_open_files_limit()
    app = create_app(settings)
    uvicorn.run(
        app,
        host=args.host,
        port=args.port,
        workers=1,
        log_level=args.log_level,
        **uvicorn_options(settings),
    )
    return 0


def settings_of(args: argparse.Namespace) -> Settings:
    """The server's settings: the environment's ``IMULAB_*`` (:meth:`Settings.from_env`), then
    the options given."""
    from imulab.service.settings import MIB, Settings

    if not 0 < args.port < 65536:
        raise InputError(f"--port must be in 1..65535, got {args.port}")
    data_dir = args.data_dir or Path(os.environ.get("IMULAB_DATA_DIR") or "imulab-data")
    upload = None if args.max_upload_mb is None else int(args.max_upload_mb * MIB)
    return Settings.from_env(
        data_dir=data_dir,
        demo=args.demo,
        max_upload_bytes=upload,
        max_samples=args.max_samples,
        bind_host=args.host,
    )
