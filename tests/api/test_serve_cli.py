"""``imulab serve`` arguments and the settings they make (the server itself runs in tests/e2e)."""

from __future__ import annotations

from pathlib import Path

import pytest

from imulab.cli import build_parser
from imulab.errors import InputError
from imulab.service.settings import MIB, Settings


def test_serve_defaults_bind_to_loopback() -> None:
    args = build_parser().parse_args(["serve"])
    assert (args.host, args.port, args.demo, args.data_dir) == ("127.0.0.1", 8000, True, None)
    args = build_parser().parse_args(
        ["serve", "--host", "0.0.0.0", "--port", "9000", "--no-demo", "--data-dir", "/tmp/x"]
    )
    assert (args.host, args.port, args.demo, args.data_dir) == (
        "0.0.0.0",
        9000,
        False,
        Path("/tmp/x"),
    )


def test_bad_port_is_an_input_error() -> None:
    args = build_parser().parse_args(["serve", "--port", "70000"])
    with pytest.raises(InputError, match="port"):
        args.func(args)


def test_max_samples_from_the_option_else_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    from imulab.cli.serve import settings_of

    monkeypatch.setenv("IMULAB_MAX_SAMPLES", "5000")
    assert settings_of(build_parser().parse_args(["serve"])).max_samples == 5000
    args = build_parser().parse_args(["serve", "--max-samples", "30000000"])
    assert settings_of(args).max_samples == 30_000_000
    monkeypatch.delenv("IMULAB_MAX_SAMPLES")
    assert settings_of(build_parser().parse_args(["serve"])).max_samples == 20_000_000
    with pytest.raises(InputError, match="max_samples must be positive"):
        settings_of(build_parser().parse_args(["serve", "--max-samples", "0"]))


def test_settings_from_environment_then_overrides() -> None:
    env = {
        "IMULAB_DATA_DIR": "/srv/imulab",
        "IMULAB_MAX_UPLOAD_MB": "8",
        "IMULAB_TOKEN": "t0ken",
        "IMULAB_CORS_ORIGINS": "http://a.example, http://b.example",
    }
    s = Settings.from_env(env)
    assert s.data_dir == Path("/srv/imulab") and s.max_upload_bytes == 8 * MIB
    assert s.token == "t0ken" and s.cors_origins == ("http://a.example", "http://b.example")
    s = Settings.from_env(env, data_dir=Path("/elsewhere"), max_upload_bytes=None)
    assert s.data_dir == Path("/elsewhere") and s.max_upload_bytes == 8 * MIB
    assert Settings.from_env({}).token is None and Settings.from_env({}).cors_origins == ()
    with pytest.raises(InputError):
        Settings(max_upload_bytes=0)


def test_cors_opens_only_for_configured_origins(tmp_path: Path) -> None:
    from apidata import make_client

    with make_client(tmp_path / "d", cors_origins=("http://a.example",)) as c:
        ok = c.get("/api/v1/health", headers={"Origin": "http://a.example"})
        assert ok.headers["access-control-allow-origin"] == "http://a.example"
        other = c.get("/api/v1/health", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in other.headers
