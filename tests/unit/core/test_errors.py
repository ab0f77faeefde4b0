from __future__ import annotations

from nrtool.errors import MissingDependencyError, NrtoolError, UnknownPluginError


def test_messages() -> None:
    e = MissingDependencyError("ray", extra="distributed")
    assert str(e) == "'ray' is not installed; run: pip install 'nrtool[distributed]'"
    assert isinstance(e, NrtoolError)
    assert "reinstall nrtool" in str(MissingDependencyError("torch"))
    u = UnknownPluginError("reader", "hdf", ["hdf5", "video"])
    assert "Did you mean 'hdf5'" in str(u)
