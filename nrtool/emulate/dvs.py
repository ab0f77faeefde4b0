"""``dvs`` — a DVS pixel model with a memorised log-intensity reference (v2e-like).

None of M1–M5 is a DVS pixel: they threshold frame differences (M1–M4) or move a reference by
powers of two (M5). This model follows v2e (SensorsINI/v2e, MIT; its parameter names and
defaults are the reference, ``peers.md``), written from its description, not its code.

Per pixel, with gray level ``G`` (OpenCV BGR→GRAY, 0…255):

* **lin-log photoreceptor** ``L = G · ln(20)/20`` for ``G ≤ 20`` DN, else ``ln G`` (linear near
  black so that ln 0 never occurs), rounded to 1e-8 (v2e);
* optional intensity-dependent **low-pass** ``L̃ ← (1 − ε) L̃ + ε L`` with
  ``ε = min(1, I·Δt·2π f_c)``, ``I = (G + 20)/275``; at video frame rates with the default
  f_c = 300 Hz, ε clamps to 1 (the filter is undersampled and passes L through; logged once,
  as a warning when only some pixels clamp);
* a memorised reference ``B``, set at the last event. The residual ``e = L̃ − B`` moves linearly
  from ``d0`` (previous frame) to ``d1`` (current frame) over ``(t_prev, t_cur]``. Each time it
  reaches ``+θ_on`` an ON event is emitted and ``B += θ_on`` (OFF: ``−θ_off``, ``B −= θ_off``):
  so a pixel emits ``n = ⌊|Δ|/θ⌋`` events per frame pair, several per crossing of a large step;
* **timestamps** (``timestamps``): ``"linear"`` (default) stamps the k-th event where the line
  crosses its level ``B + k·θ`` (ESIM-style interpolation); ``"uniform"`` spreads the k-th event
  of every pixel at ``k/n_max`` of the interval (v2e); ``"frame"`` stamps all at ``t_cur``.
  Events are never earlier than ``t_prev + 1 µs`` nor later than ``t_cur``, and are sorted by
  time (ties: by pixel, row-major);
* **threshold mismatch**: per-pixel ``θ_on, θ_off ~ N(θ, σ)`` clipped at 0.01, drawn once;
* **refractory period**: an event within ``refractory_s`` of the pixel's previous event is delayed
  to the end of the period (left pending, B unchanged, if that is after ``t_cur``). v2e drops it
  and lets the next frame re-detect it; delaying keeps the same count with a better timestamp;
* **leak noise**: ``B −= Δt · r_leak · ρ · (1 − j·N(0,1)) · θ_on`` every frame (ON events at
  ``r_leak`` Hz), ``ρ = 10^{cov·N(0,1)}`` a per-pixel rate factor drawn once, j the jitter;
  ``B₀ = L₀ − U(0,1)·θ_on`` so that leak events are not synchronous (v2e);
* **shot noise**: per pixel and frame interval, at most one ON and one OFF event with probability
  ``(r_shot/2)·Δt·((f−1)·I + 1)·θ/θ_pixel`` each (``f = shot_noise_inten_factor``: darker pixels
  are noisier), at a uniform time; they obey (and restart) the refractory period but leave B
  alone, as v2e adds them as labelled noise events (its alternating ON/OFF noise is a separate
  photoreceptor-noise option, not modelled here).

Every random draw comes from the seeded generator of the emulator (one ``init_state`` restarts
it), so one seed gives identical events. Parameters mirror v2e (its name in brackets):
``theta`` [pos_thres 0.2], ``theta_off`` [neg_thres, default = theta], ``sigma_theta``
[sigma_thres 0.03], ``cutoff_hz`` [300], ``leak_rate_hz`` [0.01], ``shot_noise_rate_hz``
[0.001], ``leak_jitter_fraction`` [0.1], ``noise_rate_cov_decades`` [0.1], ``refractory_s``
[refractory_period 0.0005], ``lin_log_dn`` [20]. :data:`DVS_PRESETS` holds v2e's ``clean`` and
``noisy`` presets.
"""

from __future__ import annotations

import logging
import math
from typing import ClassVar, Literal, NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.core.events import EventArray
from nrtool.core.geometry import SensorGeometry
from nrtool.core.seeding import make_rng
from nrtool.emulate import _kernels_dvs as kern
from nrtool.emulate import reference as ref
from nrtool.emulate.base import (
    Capabilities,
    EmulatorConfig,
    ReferenceStep,
    ThetaRange,
    check_frame,
    polarity_labels,
)
from nrtool.errors import EmulationError
from nrtool.transforms.event_image import events_to_image

__all__ = ["DVS_PRESETS", "DvsConfig", "DvsEmulator", "DvsState", "clean_reference", "lin_log_lut"]

_log = logging.getLogger(__name__)

_TIMESTAMP_CODES = {"linear": 0, "uniform": 1, "frame": 2}

#: v2e's ``--dvs_params`` presets (use with ``build_config(DvsConfig, DVS_PRESETS["clean"])``).
DVS_PRESETS: dict[str, dict[str, float]] = {
    "clean": {
        "theta": 0.2,
        "sigma_theta": 0.02,
        "cutoff_hz": 0.0,
        "leak_rate_hz": 0.0,
        "shot_noise_rate_hz": 0.0,
        "refractory_s": 0.0,
    },
    "noisy": {
        "theta": 0.2,
        "sigma_theta": 0.05,
        "cutoff_hz": 30.0,
        "leak_rate_hz": 0.1,
        "shot_noise_rate_hz": 5.0,
        "leak_jitter_fraction": 0.1,
        "noise_rate_cov_decades": 0.1,
        "refractory_s": 0.0005,
    },
}


class DvsConfig(EmulatorConfig):
    """DVS pixel-model options (v2e defaults; see the module docstring)."""

    theta: float = Field(default=0.2, gt=0.0)
    theta_off: float | None = Field(default=None, gt=0.0)
    sigma_theta: float = Field(default=0.03, ge=0.0)
    theta_min: float = Field(default=0.01, gt=0.0)
    cutoff_hz: float = Field(default=300.0, ge=0.0)
    leak_rate_hz: float = Field(default=0.01, ge=0.0)
    shot_noise_rate_hz: float = Field(default=0.001, ge=0.0)
    leak_jitter_fraction: float = Field(default=0.1, ge=0.0)
    noise_rate_cov_decades: float = Field(default=0.1, ge=0.0)
    shot_noise_inten_factor: float = Field(default=0.25, ge=0.0)
    refractory_s: float = Field(default=0.0005, ge=0.0)
    lin_log_dn: float = Field(default=20.0, gt=0.0)
    timestamps: Literal["linear", "uniform", "frame"] = "linear"


def lin_log_lut(threshold_dn: float = 20.0) -> NDArray[np.float64]:
    """Return the lin-log photoreceptor value of every gray level, float64 shape (256,)."""
    x = np.arange(256, dtype=np.float64)
    f = math.log(threshold_dn) / threshold_dn
    with np.errstate(divide="ignore"):
        y = np.where(x <= threshold_dn, x * f, np.log(np.maximum(x, 1.0)))
    # v2e rounds to 1e-8 so that adding and subtracting θ cannot drift by a last bit.
    return np.round(y * 1e8) / 1e8


class DvsState(NamedTuple):
    """State of the DVS model.

    Attributes:
        lp: float64 (H, W), photoreceptor output L̃ at ``t_prev`` (ln units).
        base: float64 (H, W), memorised reference B.
        t_mem: int64 µs (H, W), time of each pixel's last event.
        t_prev: time of the previous frame, µs.
        th_on: float64 (H, W), per-pixel ON thresholds.
        th_off: float64 (H, W), per-pixel OFF thresholds.
        noise_rate: float64 (H, W), per-pixel noise-rate factor ρ.
        rng: the generator of the noise draws (advanced by every step).
        shape: the frame shape (H, W, 3).
    """

    lp: NDArray[np.float64]
    base: NDArray[np.float64]
    t_mem: NDArray[np.int64]
    t_prev: int
    th_on: NDArray[np.float64]
    th_off: NDArray[np.float64]
    noise_rate: NDArray[np.float64]
    rng: np.random.Generator
    shape: tuple[int, ...]


def clean_reference(
    config: DvsConfig, first: NDArray[np.uint8], t0_us: int, state0: DvsState
) -> ReferenceStep:
    """The plain-numpy DVS model (:func:`~nrtool.emulate.reference.dvs_clean_interval`).

    Exact for the noise-free, refractory-free configuration with linear timestamps (the
    benchmark's ``bench_defaults``); it shares the emulator's drawn thresholds (``state0``).
    """
    lut = lin_log_lut(config.lin_log_dn)
    h, w = first.shape[:2]
    lp, base, t_prev = state0.lp.reshape(-1), state0.base.reshape(-1), int(t0_us)
    th_on, th_off = state0.th_on.reshape(-1), state0.th_off.reshape(-1)
    geo = SensorGeometry(w, h)

    def step(frame: NDArray[np.uint8], t_us: int) -> NDArray[np.int8]:
        nonlocal lp, base, t_prev
        gray = np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        lum = lut[gray].reshape(-1)
        tt, idx, pol, shift = ref.dvs_clean_interval(
            lp - base, lum - base, th_on, th_off, t_prev, int(t_us)
        )
        lp, base, t_prev = lum, base + shift, int(t_us)
        ev = EventArray.from_arrays(idx % w, idx // w, tt, pol > 0, geo)
        return events_to_image(ev)

    return step


class DvsEmulator:
    """DVS pixel model: log reference, several events per crossing, interpolated timestamps.

    Args:
        config: options; None gives v2e's defaults.
        rng: generator of the threshold mismatch and noise; None draws fresh OS entropy. One
            seed is taken from it at construction, and every :meth:`init_state` restarts from
            that seed, so a replay is identical.
    """

    name: ClassVar[str] = "dvs"
    emits_first: ClassVar[bool] = False
    Config: ClassVar[type[DvsConfig]] = DvsConfig
    capabilities: ClassVar[Capabilities] = Capabilities(
        description="DVS pixel model: log reference, interpolated timestamps, noise (v2e-like)",
        theta=ThetaRange(0.01, 2.0, integer=False, unit="ln units"),
        frame_policy="stateful",
        pooled=False,
        # The configuration clean_reference reproduces exactly (no noise, no refractoriness).
        bench_defaults={
            "cutoff_hz": 0.0,
            "leak_rate_hz": 0.0,
            "shot_noise_rate_hz": 0.0,
            "refractory_s": 0.0,
        },
        reference=clean_reference,
    )

    def __init__(self, config: DvsConfig | None = None, rng: np.random.Generator | None = None):
        self.config = DvsConfig() if config is None else config
        self.on_val, self.off_val = polarity_labels(self.config)
        gen = rng if rng is not None else make_rng(None)
        self._seed = int(gen.integers(0, 2**63 - 1))
        self._lut = lin_log_lut(self.config.lin_log_dn)
        self._warned = False

    @property
    def theta_off(self) -> float:
        """The nominal OFF threshold (``theta`` unless set)."""
        c = self.config
        return c.theta if c.theta_off is None else c.theta_off

    def lin_log(self, frame: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
        """Return the gray frame uint8 (H, W) and its lin-log value float64 (H, W)."""
        g = np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        return g, self._lut[g]

    def init_state(self, first_frame: NDArray[np.uint8], t_us: int = 0) -> DvsState:
        """Draw the per-pixel thresholds and rates; memorise the first frame (no events)."""
        c = self.config
        f = check_frame(first_frame)
        rng = make_rng(self._seed)
        h, w = f.shape[:2]
        _, lum = self.lin_log(f)
        if c.sigma_theta > 0:
            th_on = np.maximum(rng.normal(c.theta, c.sigma_theta, (h, w)), c.theta_min)
            th_off = np.maximum(rng.normal(self.theta_off, c.sigma_theta, (h, w)), c.theta_min)
        else:
            th_on = np.full((h, w), c.theta)
            th_off = np.full((h, w), self.theta_off)
        if c.noise_rate_cov_decades > 0 and (c.leak_rate_hz > 0 or c.shot_noise_rate_hz > 0):
            noise_rate = 10.0 ** (c.noise_rate_cov_decades * rng.standard_normal((h, w)))
        else:
            noise_rate = np.ones((h, w))
        base = lum.copy()
        if c.leak_rate_hz > 0:
            base -= rng.random((h, w)) * th_on
        t_mem = np.full((h, w), np.iinfo(np.int64).min // 4, np.int64)
        return DvsState(lum, base, t_mem, int(t_us), th_on, th_off, noise_rate, rng, f.shape)

    def _shot_noise(
        self, state: DvsState, gray: NDArray[np.uint8], dt_s: float, t_cur: int
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int8]]:
        c = self.config
        rng = state.rng
        n = gray.size
        empty = (np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0, np.int8))
        if c.shot_noise_rate_hz <= 0 or dt_s <= 0:
            return empty
        inten = (gray.reshape(-1).astype(np.float64) + 20.0) / 275.0
        factor = (c.shot_noise_rate_hz / 2.0) * dt_s * ((c.shot_noise_inten_factor - 1) * inten + 1)
        parts_i, parts_t, parts_p = [], [], []
        for sign, th, nominal in (
            (1, state.th_on, c.theta),
            (-1, state.th_off, self.theta_off),
        ):
            prob = np.minimum(factor * (nominal / th.reshape(-1)), 1.0)
            p_max = float(prob.max())
            if p_max <= 0:
                continue
            # Thinning: draw candidates at the largest probability, accept at each pixel's own.
            k = int(rng.binomial(n, p_max))
            idx = rng.integers(0, n, k)
            keep = rng.random(k) < prob[idx] / p_max
            idx = np.unique(idx[keep])
            parts_i.append(idx)
            parts_t.append(rng.integers(state.t_prev + 1, t_cur + 1, idx.size))
            parts_p.append(np.full(idx.size, sign, np.int8))
        if not parts_i:
            return empty
        si, st, sp = np.concatenate(parts_i), np.concatenate(parts_t), np.concatenate(parts_p)
        order = np.lexsort((st, si))
        return si[order].astype(np.int64), st[order].astype(np.int64), sp[order]

    def step_events(
        self, frame: NDArray[np.uint8], state: DvsState, t_us: int
    ) -> tuple[NDArray[np.int8], EventArray, DvsState]:
        """Advance to ``frame`` at ``t_us``.

        Returns:
            The interval's event image int8 (H, W) (ON if the pixel had any ON event, else OFF
            if any OFF), its events in ``(t_prev, t_us]`` sorted by time, and the new state.

        Raises:
            EmulationError: ``t_us`` is earlier than the previous frame.
        """
        c = self.config
        f = check_frame(frame, state.shape)
        t_cur = int(t_us)
        if t_cur < state.t_prev:
            msg = f"dvs: frame time {t_cur} µs is earlier than the previous frame's {state.t_prev}"
            raise EmulationError(msg)
        h, w = f.shape[:2]
        dt_s = (t_cur - state.t_prev) * 1e-6
        gray, lum = self.lin_log(f)
        if c.cutoff_hz > 0 and dt_s > 0:
            inten = (gray.astype(np.float64) + 20.0) / 275.0
            eps = inten * (dt_s * 2.0 * math.pi * c.cutoff_hz)
            if not self._warned and float(eps.max()) > 0.3:
                # v2e warns when an IIR update exceeds 0.3. Fully clamped (every ε ≥ 1) the
                # filter passes frames through, which is the normal case at video rates.
                self._warned = True
                clamped = float(eps.min()) >= 1.0
                _log.log(
                    logging.INFO if clamped else logging.WARNING,
                    "dvs: the %g Hz photoreceptor filter is undersampled by frames %.3g s apart "
                    "(update up to %.3g > 0.3)%s",
                    c.cutoff_hz,
                    dt_s,
                    float(eps.max()),
                    "; it passes frames through" if clamped else "",
                )
            eps = np.minimum(eps, 1.0)
            lp = (1.0 - eps) * state.lp + eps * lum
        else:
            lp = lum
        base = state.base
        if c.leak_rate_hz > 0 and dt_s > 0:
            jitter = 1.0 - c.leak_jitter_fraction * state.rng.standard_normal((h, w))
            base = base - dt_s * c.leak_rate_hz * state.noise_rate * jitter * state.th_on
        d0 = (state.lp - state.base).reshape(-1)
        d1 = (lp - base).reshape(-1)
        shot_i, shot_t, shot_p = self._shot_noise(state, gray, dt_s, t_cur)
        t_mem = state.t_mem.copy()
        shift = np.empty(h * w, np.float64)
        image = np.empty((h, w), np.int8)
        t, idx, pol = kern.dvs_interval(
            d0,
            d1,
            state.th_on.reshape(-1),
            state.th_off.reshape(-1),
            t_mem.reshape(-1),
            state.t_prev,
            t_cur,
            round(c.refractory_s * 1e6),
            _TIMESTAMP_CODES[c.timestamps],
            shot_i,
            shot_t,
            shot_p,
            self.on_val,
            self.off_val,
            shift,
            image.reshape(-1),
        )
        new_base = base + shift.reshape(h, w)
        events = self._to_events(t, idx, pol, SensorGeometry(w, h))
        new_state = DvsState(
            lp,
            new_base,
            t_mem,
            t_cur,
            state.th_on,
            state.th_off,
            state.noise_rate,
            state.rng,
            state.shape,
        )
        return image, events, new_state

    def _to_events(
        self,
        t: NDArray[np.int64],
        idx: NDArray[np.int64],
        pol: NDArray[np.int8],
        sensor: SensorGeometry,
    ) -> EventArray:
        c = self.config
        if not c.record_off:
            keep = pol > 0
            t, idx, pol = t[keep], idx[keep], pol[keep]
        order = np.argsort(t, kind="stable")
        t, idx, pol = t[order], idx[order], pol[order]
        p = np.ones(t.size, np.uint8) if c.off_as_on else (pol > 0).astype(np.uint8)
        w = sensor.width
        return EventArray(
            (idx % w).astype(np.uint16), (idx // w).astype(np.uint16), t.astype(np.int64), p, sensor
        )

    def step(
        self, frame: NDArray[np.uint8], state: DvsState, t_us: int = 0
    ) -> tuple[NDArray[np.int8], DvsState]:
        """Return the interval's event image int8 (H, W) and the new state (see step_events)."""
        image, _, new_state = self.step_events(frame, state, t_us)
        return image, new_state
