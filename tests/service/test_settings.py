"""The service's settings (`python -m scorecard.service`, `scorecard serve`): flags win, then SCORECARD_*
variables, then defaults."""

from __future__ import annotations

from pathlib import Path

import pytest

from scorecard.service.__main__ import parse_settings
from scorecard.service.api import create_app
from scorecard.service.config import DEFAULT_PORT, Settings


def test_environment_applies_where_no_flag_is_given(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("SCORECARD_PORT", "9123")
    monkeypatch.setenv("SCORECARD_DURABILITY", "normal")
    monkeypatch.setenv("SCORECARD_DATA_DIR", str(tmp_path))
    settings = parse_settings([])
    assert (settings.port, settings.durability, settings.data_dir) == (9123, "normal", tmp_path)
    flagged = parse_settings(["--port", "9200", "--durability", "off", "--in-memory"])
    assert (flagged.port, flagged.durability, flagged.data_dir) == (9200, "off", None)
    switches = parse_settings(["--insecure", "--access-log", "--log-level", "warning", "--shard", "s-1"])
    assert switches.insecure and switches.access_log and (switches.log_level, switches.shard) == ("warning", "s-1")


def test_defaults_and_bad_values(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("SCORECARD_PORT", "SCORECARD_DURABILITY", "SCORECARD_DATA_DIR", "SCORECARD_HOST"):
        monkeypatch.delenv(name, raising=False)
    settings = parse_settings([])
    assert (settings.host, settings.port, settings.durability) == ("127.0.0.1", DEFAULT_PORT, "full")
    assert settings.data_dir == Path("data") and not settings.insecure and not settings.otel
    with pytest.raises(ValueError, match="durability"):
        parse_settings(["--durability", "sometimes"])


def test_fastapi_telemetry_follows_the_otel_setting() -> None:
    off = create_app(Settings(data_dir=None))
    on = create_app(Settings(data_dir=None, otel=True))
    config_off, config_on = getattr(off, "_telemetry", None), getattr(on, "_telemetry", None)
    if config_off is None:
        pytest.skip("this FastAPI has no native telemetry")
    assert not (config_off["tracing"] or config_off["metrics"] or config_off["logs"])
    assert config_on["tracing"] and config_on["metrics"] and config_on["logs"]
