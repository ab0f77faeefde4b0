"""Closed-loop feedback modes: camera frames → emulated events → (C-SNN) → decoder → φ.

The factories here are registered in :data:`nrtool.experiments.trial.FEEDBACKS`:

* ``snn`` — the paper's module: emulation (``method``, M0–M5 or ``dvs``) → binary erosion
  ``s_BE`` at the emulator resolution → OR-pool resize to 120×160 → rate map → Poisson → C-SNN →
  FST decoding → obstacle points → potential field → φ (``algorithms.md`` §1–§8);
* ``raw-events`` — the same emulation and preprocessing, then the raw-event ablation decoder
  (§8.4) on the SNN input image; the network is **not** run (its output would be ignored);
* ``random-events`` — as ``raw-events`` with an image of as many events at random positions.

Each is a :class:`PipelineFeedback` built from a frozen :class:`FeedbackConfig`
(``method``, ``emulate.*`` — the method's own config, validated by
:func:`nrtool.emulate.make_emulator` —, ``snn.*`` and ``decode.*``). The factory takes
``(seed, options)``; ``options`` is a mapping validated against :class:`FeedbackConfig` (plus the
non-config key ``record``). Per-trial randomness (Poisson trains, random events, the DVS model's
noise) is drawn from generators derived from the trial seed; the weights come from
``snn.weight_seed`` (the paper's "Seed 1"), so they stay fixed across trials.

One call of the feedback is one perception iteration (the contract of
:class:`nrtool.plan.protocols.Feedback`): the frames rendered since the previous call are
emulated in order, and the **newest** event image is presented to the network and decoded. The
loop's frame policy follows the method's declaration (``capabilities.frame_policy``): ``pair``
for a ``"pairwise"`` method (the stateless differencing emulators M0–M4), ``all`` for a
``"stateful"`` one. With ``pair`` only the last two frames matter: the newest event image is
the difference of the newest frame and the one before it, so the emulator is re-initialised on
the older one (any earlier frame in the call would only give an image that is dropped). When a
call has a single frame and no predecessor (the first frame of a trial) there is no event image
yet: φ stays as it was and nothing is presented, like the ROS SNN node that has not received an
event image.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.core.config import StageConfig, build_config
from nrtool.core.frames import FrameStream
from nrtool.core.records import SpikeRecord
from nrtool.core.seeding import stage_rng
from nrtool.decode import DECODERS, AvoidanceDecoder
from nrtool.decode.config import DecodeConfig
from nrtool.emulate import Emulator, make_emulator
from nrtool.errors import ConfigError
from nrtool.plan.protocols import FeedbackResult, FramePolicy
from nrtool.snn.config import SnnConfig
from nrtool.snn.networks import build_network
from nrtool.snn.runner import SnnRunner, preprocess

__all__ = [
    "FEEDBACK_KEYS",
    "FeedbackConfig",
    "PipelineFeedback",
    "Presentation",
    "make_feedback",
    "random_events_feedback",
    "raw_events_feedback",
    "snn_feedback",
    "split_overrides",
]

Mode = Literal["snn", "raw-events", "random-events"]
#: top-level override keys that belong to the feedback (the rest configure the loop)
FEEDBACK_KEYS = ("method", "emulate", "snn", "decode")


class FeedbackConfig(StageConfig):
    """Perception pipeline of a feedback mode.

    Attributes:
        method: emulation method (a name of :data:`nrtool.emulate.EMULATORS`, any case).
        emulate: the method's config (e.g. ``theta``); validated when the feedback is built.
        snn: preprocessing (``erosion`` = s_BE, resize, rates), encoding and network.
        decode: decoder and potential field (``decode.pf.phi_max``, ``decode.pf.n_phi`` …).
    """

    method: str = "m1"
    emulate: dict[str, Any] = Field(default_factory=dict)
    snn: SnnConfig = SnnConfig()
    decode: DecodeConfig = DecodeConfig()


def split_overrides(overrides: tuple[str, ...] | list[str]) -> tuple[list[str], list[str]]:
    """Split ``--set`` items into (loop overrides, feedback overrides) by their first key."""
    loop: list[str] = []
    fb: list[str] = []
    for item in overrides:
        head = item.split("=", 1)[0].strip().split(".", 1)[0]
        (fb if head in FEEDBACK_KEYS else loop).append(item)
    return loop, fb


@dataclass(slots=True)
class Presentation:
    """One perception iteration kept for the trial recording.

    Attributes:
        t_us: timestamp of the newest frame (the presented event image) [µs].
        image: int8 (H, W) event image at the emulator resolution (before erosion).
        n_spikes: output-layer spikes of the presentation.
        n_obstacle_points: decoded obstacle points.
    """

    t_us: int
    image: NDArray[np.int8]
    n_spikes: int
    n_obstacle_points: int


@dataclass(slots=True)
class _State:
    emu: Any = None  # the emulator's own state type (opaque here)
    hist_t: list[int] = field(default_factory=list)
    presentations: list[Presentation] = field(default_factory=list)


class PipelineFeedback:
    """Emulation → preprocessing → (SNN) → decoder → potential field, as a closed-loop φ source.

    Args:
        mode: ``snn``, ``raw-events`` or ``random-events``.
        config: the pipeline config.
        seed: trial seed (Poisson trains, random events, emulator noise).
        record: keep every presented event image in :attr:`presentations`.

    Raises:
        ConfigError: a bad emulator option (names the key).
        UnknownPluginError: unknown method or decoder.
    """

    def __init__(
        self, mode: Mode, config: FeedbackConfig, seed: int = 0, *, record: bool = False
    ) -> None:
        self.mode: Mode = mode
        self.config = config
        self.seed = int(seed)
        self.record = record
        method = config.method.strip().lower()
        self._emulator: Emulator = make_emulator(
            method, dict(config.emulate), stage_rng(seed, "emulate")
        )
        pairwise = self._emulator.capabilities.frame_policy == "pairwise"
        self._policy: FramePolicy = "pair" if pairwise else "all"
        dec_name = {"snn": config.decode.decoder, "raw-events": "raw-events"}.get(
            mode, "random-events"
        )
        self._decoder = DECODERS.get(dec_name)
        self.decoder_name = dec_name
        self._runner = SnnRunner(config.snn) if mode == "snn" else None
        self._pf = AvoidanceDecoder(config.decode.pf)
        self._state = _State()
        self._rng_snn = stage_rng(self.seed, "snn", "poisson")
        self._rng_dec = stage_rng(self.seed, "decode", dec_name)
        self._phi = np.zeros(3)

    @property
    def frame_policy(self) -> FramePolicy:
        """``pair`` for a pairwise method (M0–M4), ``all`` for a stateful one (M5, DVS)."""
        return self._policy

    @property
    def presentations(self) -> list[Presentation]:
        """The presented event images of this trial (when ``record``)."""
        return self._state.presentations

    def reset(self) -> None:
        """Forget emulator, SNN and φ-history state and restart every generator."""
        self._state = _State()
        if self._runner is not None:
            self._runner.reset()
        self._pf.reset()
        self._rng_snn = stage_rng(self.seed, "snn", "poisson")
        self._rng_dec = stage_rng(self.seed, "decode", self.decoder_name)
        # The emulator needs no restart: a stochastic one restarts its generator from its seed
        # at every init_state (the emulator contract), and the new _State starts from None.
        self._phi = np.zeros(3)

    def _emulate(self, frames: FrameStream) -> tuple[NDArray[np.int8] | None, int]:
        emu = self._emulator
        st = self._state
        bgr = frames.frames
        ts = frames.t
        image: NDArray[np.int8] | None = None
        t_img = -1
        start = 0
        if self._policy == "pair" and len(bgr) >= 2:
            # stateless differencing: only the newest pair matters (module docstring)
            st.emu = emu.init_state(bgr[-2], int(ts[-2]))
            start = len(bgr) - 1
        for i in range(start, len(bgr)):
            t = int(ts[i])
            if st.emu is None:
                st.emu = emu.init_state(bgr[i], t)
                if not emu.emits_first:
                    continue
            image, st.emu = emu.step(bgr[i], st.emu, t)
            t_img = t
        return image, t_img

    def __call__(self, frames: FrameStream) -> FeedbackResult:
        """One perception iteration (see the module docstring)."""
        t0 = time.perf_counter()
        image, t_us = self._emulate(frames)
        t1 = time.perf_counter()
        if image is None:
            return FeedbackResult(self._phi, {"emulate": t1 - t0}, {"presented": 0.0})
        scfg = self.config.snn
        pre = preprocess(image, scfg)
        n_events = int(np.count_nonzero(image))
        if self._runner is not None:
            rec = self._runner.step(
                pre, self._rng_snn, t_us=t_us, n_events=n_events, preprocessed=True
            )
        else:
            # ablations ignore the network: an empty output raster of the network's grid
            rec = SpikeRecord(
                t_us=t_us,
                dt_ms=scfg.dt_ms,
                t_sim_ms=scfg.t_sim_ms,
                output=np.zeros((scfg.n_steps, 1, *_output_hw(scfg)), np.bool_),
                layer_names=("input", "output"),
                layer_counts=np.array([np.count_nonzero(pre), 0], np.int64),
                input_image=pre,
                n_input_events=n_events,
            )
        t2 = time.perf_counter()
        om = self._decoder(rec, self.config.decode, self._rng_dec)
        step = self._pf.update(
            om.mask, om.weight if self.config.decode.weight_by_activation else None
        )
        self._phi = np.asarray(step.phi_ee, np.float64)
        t3 = time.perf_counter()
        n_spikes = int(rec.output.sum())
        n_obs = int(np.count_nonzero(om.mask))
        if self.record:
            self._state.presentations.append(Presentation(t_us, image.copy(), n_spikes, n_obs))
        info = {
            "presented": 1.0,
            "frame_t_us": float(t_us),
            "n_events": float(n_events),
            "n_input_pixels": float(np.count_nonzero(pre)),
            "n_spikes": float(n_spikes),
            "n_spikes_all": float(np.asarray(rec.layer_counts)[1:].sum()),
            "n_obstacle_points": float(n_obs),
            "phi_u": float(step.phi_img_clipped[0]),
            "phi_v": float(step.phi_img_clipped[1]),
        }
        timings = {"emulate": t1 - t0, "snn": t2 - t1, "decode": t3 - t2}
        return FeedbackResult(self._phi, timings, info)


def _output_hw(cfg: SnnConfig) -> tuple[int, int]:
    shape = build_network(cfg).layers[-1].out_shape
    return int(shape[-2]), int(shape[-1])


def make_feedback(
    mode: Mode, seed: int, options: Mapping[str, Any] | FeedbackConfig | None = None
) -> PipelineFeedback:
    """Build a feedback of ``mode`` from a config or an options mapping.

    Args:
        mode: ``snn``, ``raw-events`` or ``random-events``.
        seed: trial seed.
        options: a :class:`FeedbackConfig`, or a mapping of its keys (``method``,
            ``emulate``, ``snn``, ``decode``) plus optional ``record`` (bool) and
            ``overrides`` (dotted ``KEY=VALUE`` strings applied on top).

    Raises:
        ConfigError: unknown key or bad value (the message names it).
    """
    if isinstance(options, FeedbackConfig):
        return PipelineFeedback(mode, options, seed)
    opts = dict(options or {})
    record = bool(opts.pop("record", False))
    overrides = list(opts.pop("overrides", ()))
    cfg = opts.pop("config", None)
    if cfg is not None and not isinstance(cfg, FeedbackConfig):
        msg = f"feedback option 'config' must be a FeedbackConfig, got {type(cfg).__name__}"
        raise ConfigError(msg)
    base = cfg.model_dump(mode="json") if cfg is not None else {}
    base.update(opts)
    fcfg = build_config(FeedbackConfig, base, overrides)
    return PipelineFeedback(mode, fcfg, seed, record=record)


def snn_feedback(seed: int, options: Mapping[str, Any]) -> PipelineFeedback:
    """Factory of the ``snn`` feedback mode (registered in ``FEEDBACKS``)."""
    return make_feedback("snn", seed, options)


def raw_events_feedback(seed: int, options: Mapping[str, Any]) -> PipelineFeedback:
    """Factory of the ``raw-events`` ablation (registered in ``FEEDBACKS``)."""
    return make_feedback("raw-events", seed, options)


def random_events_feedback(seed: int, options: Mapping[str, Any]) -> PipelineFeedback:
    """Factory of the ``random-events`` ablation (registered in ``FEEDBACKS``)."""
    return make_feedback("random-events", seed, options)
