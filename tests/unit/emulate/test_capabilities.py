"""Every registered method's declaration (``Capabilities``) holds for its implementation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nrtool.core.frames import FrameStream
from nrtool.emulate import (
    Capabilities,
    Emulator,
    EventEmulator,
    PooledEmulator,
    ThetaRange,
    capabilities,
    describe_methods,
    emulate,
    emulator_class,
    make_emulator,
    method_help,
    method_names,
    resize_image,
)
from nrtool.emulate import reference as ref_impl
from nrtool.emulate.registry import BUILTIN_EMULATORS
from nrtool.experiments.compare_intervals import emulate_intervals
from nrtool.synthetic import looming_box

METHODS = method_names()


@pytest.fixture(scope="module")
def noisy() -> FrameStream:
    # Sensor noise: every method has events, and counts vary smoothly with θ.
    return looming_box(32, 24, 7, 30.0, seed=2, noise_std=3.0)


def test_builtins_come_first_in_declaration_order() -> None:
    assert METHODS[: len(BUILTIN_EMULATORS)] == [n for n, _ in BUILTIN_EMULATORS]
    assert [m.name for m in describe_methods()] == METHODS


@pytest.mark.parametrize("method", METHODS)
def test_declaration_is_valid(method: str) -> None:
    cls = emulator_class(method)
    caps = cls.capabilities
    assert isinstance(caps, Capabilities)
    assert cls.name == method
    desc = caps.description
    assert desc.strip() == desc and "\n" not in desc and not desc.endswith(".")
    assert 10 <= len(desc) <= 90
    assert caps.frame_policy in ("pairwise", "stateful")
    with pytest.raises(dataclasses.FrozenInstanceError):
        caps.pooled = not caps.pooled  # type: ignore[misc]
    with pytest.raises(TypeError):
        caps.compare_defaults["theta"] = 1.0  # type: ignore[index]
    # The harness defaults are valid configs of the method.
    for defaults in (caps.compare_defaults, caps.bench_defaults):
        emu = make_emulator(method, dict(defaults), np.random.default_rng(0))
        assert isinstance(emu, Emulator)
        assert emu.capabilities is caps
    cfg = cls.Config()
    span = caps.theta_range(cfg)
    assert span.contains(cfg.theta), (method, cfg.theta, span)
    assert caps.bench_goal_ms is None or 0 < caps.bench_goal_ms < 100


@pytest.mark.parametrize("method", METHODS)
def test_calibration_range_is_sane(method: str, noisy: FrameStream) -> None:
    caps = capabilities(method)
    defaults = dict(caps.compare_defaults)
    span = caps.theta_range(make_emulator(method, defaults, None).config)
    assert span.unit in ("grey levels", "ln units")
    lo = emulate_intervals(noisy, method, defaults, [f"theta={span.low!r}"])
    hi = emulate_intervals(noisy, method, defaults, [f"theta={span.high!r}"])
    # The bounds bracket the reachable counts: many events at the low end, fewer at the top.
    assert lo.total_events > hi.total_events
    assert lo.total_active > 0.05 * lo.count.size


def test_m0_log_selects_the_ln_range() -> None:
    caps = capabilities("m0")
    lin = caps.theta_range(make_emulator("m0").config)
    log = caps.theta_range(make_emulator("m0", {"log": True}).config)
    assert (lin.integer, lin.unit) == (True, "grey levels")
    assert (log.integer, log.unit, log.low, log.high) == (False, "ln units", 1e-3, 5.0)


def _sequential(method: str, frames: FrameStream) -> np.ndarray:
    emu = make_emulator(method, None, np.random.default_rng(3))
    imgs = np.concatenate([s.images for s in emulate(frames, emu)])
    return imgs[1:] if emu.emits_first else imgs


@pytest.mark.parametrize("method", METHODS)
def test_frame_policy_matches_the_implementation(method: str, noisy: FrameStream) -> None:
    """Pairwise: each pair alone, in any order, gives the sequential image; stateful: not."""
    seq = _sequential(method, noisy)
    emu = make_emulator(method, None, np.random.default_rng(3))
    order = np.random.default_rng(0).permutation(np.arange(1, len(noisy)))
    alone = {}
    for k in order:
        st = emu.init_state(noisy.frames[k - 1], int(noisy.t[k - 1]))
        if emu.emits_first:
            _, st = emu.step(noisy.frames[k - 1], st, int(noisy.t[k - 1]))
        alone[int(k)] = emu.step(noisy.frames[k], st, int(noisy.t[k]))[0]
    same = [np.array_equal(alone[k], seq[k - 1]) for k in range(1, len(noisy))]
    if capabilities(method).frame_policy == "pairwise":
        assert all(same)
    else:
        assert not all(same)  # the declaration "stateful" is needed


@pytest.mark.parametrize("method", METHODS)
def test_pooled_step_equals_emulate_then_pool(method: str, noisy: FrameStream) -> None:
    caps = capabilities(method)
    emu = make_emulator(method, None, np.random.default_rng(1))
    assert isinstance(emu, PooledEmulator) == caps.pooled
    if not caps.pooled:
        return
    assert isinstance(emu, PooledEmulator)
    h, w = noisy.frames.shape[1:3]
    st = emu.init_state(noisy.frames[0], int(noisy.t[0]))
    for k in range(1, len(noisy)):
        f, t = noisy.frames[k], int(noisy.t[k])
        full, nxt = emu.step(f, st, t)
        for fy, fx in ((2, 2), (4, 4), (3, 2)):
            pooled, _ = emu.step_pooled(f, st, (fy, fx), t)
            np.testing.assert_array_equal(pooled, resize_image(full, (h // fy, w // fx)))
        st = nxt


@pytest.mark.parametrize("method", METHODS)
def test_declared_reference_matches_the_fast_path(method: str, noisy: FrameStream) -> None:
    caps = capabilities(method)
    if caps.reference is None:
        pytest.skip(f"{method} declares no reference")
    emu = make_emulator(method, dict(caps.bench_defaults), np.random.default_rng(0))
    fast = np.concatenate([s.images for s in emulate(noisy, emu)])
    want = ref_impl.run(method, list(noisy.frames), emu.config, list(noisy.t))
    np.testing.assert_array_equal(fast, want)


def test_event_emulators_are_the_dvs_model_only() -> None:
    emitting = [m for m in METHODS if isinstance(make_emulator(m, None, None), EventEmulator)]
    assert emitting == ["dvs"]


def test_help_lists_every_method_with_its_unit() -> None:
    text = method_help()
    for info in describe_methods():
        assert f"{info.name}: {info.description}" in text
        assert info.theta_unit in text
    assert "m5: pyDVS" in text and "θ 12 grey levels" in text


@pytest.mark.parametrize(
    ("low", "high", "integer", "unit"),
    [(5.0, 1.0, True, "x"), (0.0, 1.0, False, "ln"), (-1.0, 1.0, True, "x"), (0, 1, True, " ")],
)
def test_bad_theta_ranges_are_refused(low: float, high: float, integer: bool, unit: str) -> None:
    with pytest.raises(ValueError, match="theta range"):
        ThetaRange(low, high, integer, unit)


def test_bad_declarations_are_refused() -> None:
    span = ThetaRange(0.0, 1.0, True, "grey levels")
    with pytest.raises(ValueError, match="one non-empty line"):
        Capabilities("two\nlines", span, "pairwise", False)
    with pytest.raises(ValueError, match="frame_policy"):
        Capabilities("ok", span, "sometimes", False)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="bench_goal_ms"):
        Capabilities("ok", span, "stateful", False, bench_goal_ms=0.0)
