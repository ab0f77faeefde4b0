"""The CLI's choices agree with the library: Enums with the closed sets, help tuples with the
registries' built-ins; registry-backed options take plugins and refuse unknown names (exit 2)."""

from __future__ import annotations

from typing import Any

import pytest

from nrtool.cli import _choices as ch
from nrtool.cli._options import CliUsageError


def _builtins(reg: Any) -> set[str]:
    return {n for n in reg.names() if reg.origin(n).startswith("nrtool")}


def test_help_tuples_are_the_registries_builtins() -> None:
    from nrtool.decode import DECODERS
    from nrtool.emulate import EMULATORS
    from nrtool.experiments.trial import FEEDBACKS
    from nrtool.io import READERS
    from nrtool.snn.backends import BACKENDS

    assert set(ch.EMULATION_METHODS) == _builtins(EMULATORS)
    assert set(ch.READER_NAMES) == _builtins(READERS)
    assert set(ch.FEEDBACK_MODES) == _builtins(FEEDBACKS)
    assert set(ch.DECODER_NAMES) == _builtins(DECODERS)
    assert set(ch.SNN_BACKENDS) == _builtins(BACKENDS)


def test_enums_are_the_library_sets() -> None:
    from nrtool.experiments.calibration import CALIBRATE_MODES
    from nrtool.experiments.parallel import ENGINES
    from nrtool.reporting.tables import FORMATS
    from nrtool.transforms.event_image import RESIZE_MODES

    assert tuple(ch.ResizeMode) == RESIZE_MODES
    assert tuple(ch.Calibrate) == CALIBRATE_MODES
    assert tuple(ch.Engine) == ENGINES
    assert tuple(ch.TableFormat) == FORMATS


def test_registry_choice_accepts_builtins_any_case_and_refuses_others() -> None:
    check = ch.registry_choice("--method", ch.emulator_registry)
    assert check(None) is None
    assert check("M1") == "M1"
    assert check(" dvs ") == " dvs "
    with pytest.raises(CliUsageError, match=r"^--method m11: unknown emulation method; expected "
                       r"one of dvs, m0, .*m5; did you mean m1"):  # fmt: skip
        check("m11")
    auto = ch.registry_choice("--backend", ch.snn_backend_registry, extra=("auto",))
    assert auto("AUTO") == "AUTO"
    with pytest.raises(CliUsageError, match="expected one of auto, numba"):
        auto("cupy")


def test_registry_list_checks_every_name() -> None:
    check = ch.registry_list("--methods", ch.emulator_registry)
    assert check("m1, m4,dvs") == "m1, m4,dvs"
    with pytest.raises(CliUsageError, match="--methods m9: unknown emulation method"):
        check("m1,m9")
    with pytest.raises(CliUsageError, match="expected comma-separated names"):
        check(" , ")


def test_a_plugin_emulator_is_accepted(plugin_installer: Any) -> None:
    source = "from nrtool.emulate.frame_diff import M1RgbDiff\nclass Fake(M1RgbDiff):\n    pass\n"
    plugin_installer("nrtool_fake_emu_h8", source,
                     {"nrtool.emulators": {"fake-m1": "nrtool_fake_emu_h8:Fake"}})  # fmt: skip
    check = ch.registry_choice("--method", ch.emulator_registry)
    assert check("fake-m1") == "fake-m1"
    with pytest.raises(CliUsageError, match="fake-m1"):  # listed among the known names
        check("fake-m2")
