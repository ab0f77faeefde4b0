"""Registered decoders: :class:`~nrtool.core.records.SpikeRecord` → :class:`ObstacleMap`.

Every decoder is a callable ``(record, cfg, rng) -> ObstacleMap`` on the output grid of the
record (13×18 by default):

* ``fst`` (default, spec §7): first-spike times, activation map, obstacle points
  ``FST ≤ t_act·T_sim``;
* ``spike-count``: spikes per output neuron in the presentation; activation = count / T; obstacle
  points where count ≥ ``spike_count_min`` (nrtool's threshold, the paper only names the code);
* ``raw-events`` (§8.4): the SNN input event image resized bilinearly to the grid, obstacle
  points where the value > ``raw_threshold`` (A19); the SNN output is ignored;
* ``random-events``: as ``raw-events`` on an image with the same number of events at random
  positions (drawn from ``rng``).
"""

from __future__ import annotations

import numpy as np

from nrtool.core.records import SpikeRecord
from nrtool.decode.ablations import random_event_image, raw_event_activation
from nrtool.decode.config import DecodeConfig
from nrtool.decode.fst import ObstacleMap, activation_map, first_spike_times, obstacle_points
from nrtool.errors import NrtoolError

__all__ = ["fst_decoder", "random_events_decoder", "raw_events_decoder", "spike_count_decoder"]


def _weight(act: np.ndarray, cfg: DecodeConfig) -> np.ndarray:
    return (act if cfg.weight_by_activation else np.ones_like(act)).astype(np.float32)


def fst_decoder(rec: SpikeRecord, cfg: DecodeConfig, rng: np.random.Generator) -> ObstacleMap:
    """First-spike-time decoding (spec §7)."""
    fst = first_spike_times(rec.output, rec.dt_ms)
    act = activation_map(fst, rec.t_sim_ms, rec.dt_ms)
    mask = obstacle_points(fst, cfg.t_act, rec.t_sim_ms)
    return ObstacleMap(act, fst, mask, _weight(act, cfg))


def spike_count_decoder(
    rec: SpikeRecord, cfg: DecodeConfig, rng: np.random.Generator
) -> ObstacleMap:
    """Spike-count decoding (module docstring)."""
    counts = rec.output_counts()
    act = (counts / max(rec.n_steps, 1)).astype(np.float32)
    fst = first_spike_times(rec.output, rec.dt_ms)
    mask = counts >= cfg.spike_count_min
    return ObstacleMap(act, fst, mask, _weight(act, cfg))


def _need_image(rec: SpikeRecord, name: str) -> np.ndarray:
    if rec.input_image is None:
        msg = f"decoder {name!r} needs the SNN input image, but the record has none"
        raise NrtoolError(msg)
    return np.asarray(rec.input_image)


def _raw(img: np.ndarray, rec: SpikeRecord, cfg: DecodeConfig) -> ObstacleMap:
    act = raw_event_activation(img, rec.output_shape)
    mask = act > cfg.raw_threshold
    fst = np.full(act.shape, np.inf, np.float32)
    return ObstacleMap(act, fst, mask, _weight(act, cfg))


def raw_events_decoder(
    rec: SpikeRecord, cfg: DecodeConfig, rng: np.random.Generator
) -> ObstacleMap:
    """Raw-event ablation (spec §8.4)."""
    return _raw(_need_image(rec, "raw-events"), rec, cfg)


def random_events_decoder(
    rec: SpikeRecord, cfg: DecodeConfig, rng: np.random.Generator
) -> ObstacleMap:
    """Random-event ablation (spec §8.4)."""
    img = random_event_image(_need_image(rec, "random-events"), rng)
    return _raw(img, rec, cfg)
