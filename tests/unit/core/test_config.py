from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from nrtool.core import StageConfig, apply_overrides, build_config, load_toml
from nrtool.errors import ConfigError


class Inner(StageConfig):
    w_c: float = 7.0
    mode: str = "bindsnet"


class Outer(StageConfig):
    theta: float = 28.0
    flags: tuple[int, ...] = (1,)
    snn: Inner = Inner()


def test_frozen_and_unknown_keys_rejected() -> None:
    c = Outer()
    with pytest.raises(ValidationError):
        c.theta = 3.0  # type: ignore[misc]
    with pytest.raises(ConfigError, match=r"snn\.w_cc: unknown key"):
        build_config(Outer, {}, ["snn.w_cc=3"])
    with pytest.raises(ConfigError, match=r"emulate\.theta: "):
        build_config(Outer, {}, ["theta=abc"], where="emulate")


def test_overrides_parse_values() -> None:
    c = build_config(
        Outer, {"theta": 1}, ["theta=30.5", "snn.w_c=5", "flags=[2, 3]", "snn.mode=bernoulli"]
    )
    assert c.theta == 30.5
    assert c.snn.w_c == 5.0
    assert c.flags == (2, 3)
    assert c.snn.mode == "bernoulli"
    assert apply_overrides({"a": {"b": 1}}, ["a.c=true"]) == {"a": {"b": 1, "c": True}}
    for bad in ("nokey", "=3", "a..b=1"):
        with pytest.raises(ConfigError, match="KEY=VALUE"):
            apply_overrides({}, [bad])


def test_load_toml(tmp_path: Path) -> None:
    p = tmp_path / "r.toml"
    p.write_text("theta = 12\n[snn]\nw_c = 3.5\n")
    c = build_config(Outer, load_toml(p))
    assert (c.theta, c.snn.w_c) == (12.0, 3.5)
    with pytest.raises(ConfigError, match="file not found"):
        load_toml(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("theta = = 1")
    with pytest.raises(ConfigError, match=r"bad\.toml: invalid TOML"):
        load_toml(tmp_path / "bad.toml")
