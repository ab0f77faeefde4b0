from __future__ import annotations

import pytest

from nrtool.core import Registry
from nrtool.errors import UnknownPluginError


def test_register_get_and_close_matches() -> None:
    reg: Registry[object] = Registry("emulation method")

    @reg.register("M1")
    def m1() -> int:
        return 1

    reg.register_lazy("json-dumps", "json:dumps")
    assert reg.names() == ["json-dumps", "m1"]
    assert reg.get("m1") is m1
    assert "M1" in reg
    import json

    assert reg.get("JSON-DUMPS") is json.dumps
    with pytest.raises(UnknownPluginError, match="Did you mean 'm1'") as info:
        reg.get("m11")
    assert isinstance(info.value, LookupError)
    assert "known: json-dumps, m1" in str(info.value)
    assert not str(info.value).startswith("'")
    with pytest.raises(ValueError, match="already registered"):
        reg.add("m1", m1)
    assert reg.origin("json-dumps").startswith("nrtool (json:dumps)")
