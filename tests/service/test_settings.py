"""Settings: PZDRIG_* environment over the TOML file over defaults; nested rig keys merge."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError
from pzdrig.service.settings import Settings


def test_env_over_toml_over_defaults(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "pzdrig.toml").write_text('port = 8100\nflush_period_s = 0.3\n[rig]\namplifier_url = "/dev/ttyUSB0"\n'
                                          '[rig.can]\ninterface = "socketcan"\nchannel = "can0"\n')
    monkeypatch.setenv("PZDRIG_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("PZDRIG_PORT", "9000")
    monkeypatch.setenv("PZDRIG_RIG__CAN__BITRATE", "500000")
    settings = Settings()
    assert settings.port == 9000 and settings.flush_period_s == 0.3 and settings.host == "127.0.0.1"
    assert settings.rig == {"amplifier_url": "/dev/ttyUSB0",
                            "can": {"interface": "socketcan", "channel": "can0", "bitrate": 500000}}
    assert settings.database_path == tmp_path / "pzdrig.sqlite3"


def test_explicit_config_file_and_limits(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = tmp_path / "elsewhere.toml"
    config.write_text("flush_period_s = 2.5\n")
    monkeypatch.setenv("PZDRIG_CONFIG", str(config))
    with pytest.raises(ValidationError, match="flush_period_s"):
        Settings()
