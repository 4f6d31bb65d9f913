"""Settings of the dashboard service, injected into ``create_app`` (nothing is read at import)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from imulab.errors import InputError

MIB = 1024 * 1024
#: Decompressed bytes allowed per byte of the upload limit (see ``Settings.max_text_bytes``):
#: CSV gzips 6 to 8 times; the text is streamed, so this bounds time (about 3 s a GB), not memory.
TEXT_PER_UPLOAD = 16
#: Decompressed bytes allowed per sample of the sample limit (a row of 14 numbers of 20
#: characters is 300 bytes).
TEXT_BYTES_PER_ROW = 512


@dataclass(frozen=True)
class Settings:
    """Everything the web service can be configured with.

    Attributes:
        data_dir: folder holding ``catalog.sqlite3`` and the Parquet files (created on startup).
        max_upload_bytes: largest accepted upload body in bytes (413 beyond it, checked while
            streaming, before anything is parsed).
        max_samples: largest accepted log in samples (rows) after parsing.
        max_concurrent_jobs: worker threads for CPU work (filter runs, Allan analyses).
        job_threshold_samples: filter runs on logs longer than this become background jobs with
            progress; shorter ones are computed within the request.
        token: when set, every ``/api`` route requires ``Authorization: Bearer <token>`` or the
            ``imulab_token`` cookie; ``?token=<token>`` counts only on links, event streams and
            the 3D view (imulab.api.deps.query_token_allowed).
        cors_origins: origins allowed by CORS; empty (the default) means no CORS headers at all.
        demo: store the demo log as dataset ``demo`` on startup when the store is empty.
        cache_datasets: how many datasets' arrays stay decoded in memory (LRU).
        cache_bytes: the most bytes of decoded arrays the LRU keeps (the newest always stays).
        frontend_dir: folder with index.html and the ES modules; None finds the bundled one.
        allowed_hosts: host names (no port) the ``Host`` header may name besides localhost,
            127.0.0.1, [::1] and ``bind_host`` (a request naming any other host gets 400, which
            stops DNS rebinding); ``"*"`` allows any. IMULAB_ALLOWED_HOSTS, comma separated.
        bind_host: the interface ``imulab serve`` binds (set by the CLI; allowed as a host).
        upload_ttl_s: seconds a dry-run upload waits for its confirmation (swept while
            running, not only at startup).
        max_pending_uploads: most dry-run uploads waiting at once (429 beyond).
        max_pending_bytes: most bytes of dry-run uploads waiting at once (429 beyond).
        header_timeout_s: seconds a connection may take to send its request headers.
        body_idle_s: longest pause, s, between two chunks of a request body (408 beyond).
        min_body_rate: slowest accepted average upload rate, bytes/s, once ``body_grace_s``
            seconds have passed (408 below it).
        body_grace_s: seconds an upload may start slowly before ``min_body_rate`` applies.
        max_connections: most connections and requests uvicorn serves at once (503 beyond).
        max_event_streams: most Server-Sent-Event streams open at once (503 beyond).
    """

    data_dir: Path = field(default_factory=lambda: Path("imulab-data"))
    max_upload_bytes: int = 1024 * MIB  # a gzipped CSV of 20 M rows (the sample limit) is 750 MB
    max_samples: int = 20_000_000
    max_concurrent_jobs: int = 2
    job_threshold_samples: int = 400_000
    token: str | None = None
    cors_origins: tuple[str, ...] = ()
    demo: bool = True
    cache_datasets: int = 4
    cache_bytes: int = 4 * 1024 * MIB
    frontend_dir: Path | None = None
    allowed_hosts: tuple[str, ...] = ()
    bind_host: str | None = None
    upload_ttl_s: float = 3600.0
    max_pending_uploads: int = 16
    max_pending_bytes: int = 2048 * MIB
    header_timeout_s: float = 10.0
    body_idle_s: float = 30.0
    min_body_rate: float = 16 * 1024
    body_grace_s: float = 20.0
    max_connections: int = 512
    max_event_streams: int = 256

    @property
    def max_text_bytes(self) -> int:
        """Largest decompressed size of one upload in bytes, over every gzip / zip layer.

        Derived from the limits: at most ``TEXT_PER_UPLOAD`` times the upload limit (a
        gzipped CSV of the largest upload) and at most ``TEXT_BYTES_PER_ROW`` bytes per
        accepted sample. A CSV (or the one log of a zip) is parsed chunk by chunk, so the limit
        bounds the time an upload (or a bomb) costs; text held whole (a phone export's members)
        stops at 1 GiB (``imulab.io.stream.WHOLE_TEXT_BYTES``).
        """
        return min(
            TEXT_PER_UPLOAD * self.max_upload_bytes,
            TEXT_BYTES_PER_ROW * self.max_samples + 65536,
        )

    def __post_init__(self) -> None:
        if self.max_upload_bytes <= 0:
            raise InputError(f"max_upload_bytes must be positive, got {self.max_upload_bytes}")
        if self.max_samples <= 0:
            raise InputError(f"max_samples must be positive, got {self.max_samples}")
        if self.max_concurrent_jobs < 1:
            raise InputError(f"max_concurrent_jobs must be >= 1, got {self.max_concurrent_jobs}")
        if self.cache_datasets < 1:
            raise InputError(f"cache_datasets must be >= 1, got {self.cache_datasets}")
        if self.upload_ttl_s <= 0 or self.max_pending_uploads < 1:
            raise InputError("upload_ttl_s and max_pending_uploads must be positive")
        object.__setattr__(self, "data_dir", Path(self.data_dir))

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None, **overrides: object) -> Settings:
        """Settings from ``IMULAB_*`` environment variables, then explicit ``overrides``.

        Reads IMULAB_DATA_DIR, IMULAB_MAX_UPLOAD_MB, IMULAB_MAX_SAMPLES, IMULAB_MAX_JOBS,
        IMULAB_TOKEN, IMULAB_CORS_ORIGINS and IMULAB_ALLOWED_HOSTS (comma separated). Overrides
        that are None are ignored, so command-line defaults do not mask the environment.
        """
        env = os.environ if environ is None else environ
        values: dict[str, object] = {}
        if env.get("IMULAB_DATA_DIR"):
            values["data_dir"] = Path(env["IMULAB_DATA_DIR"])
        if env.get("IMULAB_MAX_UPLOAD_MB"):
            values["max_upload_bytes"] = int(float(env["IMULAB_MAX_UPLOAD_MB"]) * MIB)
        if env.get("IMULAB_MAX_SAMPLES"):
            values["max_samples"] = int(env["IMULAB_MAX_SAMPLES"])
        if env.get("IMULAB_MAX_JOBS"):
            values["max_concurrent_jobs"] = int(env["IMULAB_MAX_JOBS"])
        if env.get("IMULAB_TOKEN"):
            values["token"] = env["IMULAB_TOKEN"]
        if env.get("IMULAB_CORS_ORIGINS"):
            origins = (o.strip() for o in env["IMULAB_CORS_ORIGINS"].split(","))
            values["cors_origins"] = tuple(o for o in origins if o)
        if env.get("IMULAB_ALLOWED_HOSTS"):
            hosts = (h.strip().lower() for h in env["IMULAB_ALLOWED_HOSTS"].split(","))
            values["allowed_hosts"] = tuple(h for h in hosts if h)
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)  # type: ignore[arg-type]
