"""The convolutional SNN's topology and weights (``algorithms.md`` §6.1, Flag A8).

Shape arithmetic (valid cross-correlation, no padding): ``out = ⌊(n − k)/s⌋ + 1`` per axis, so the
default 120×160 → (8×8, stride 4) → 29×39 → (4×4, stride 2) → 13×18. The paper's table prints
stride 4 for the second layer, which would give 7×9 (A8).

Weights: every kernel element is i.i.d. ``U[0, w_c)`` drawn from ``make_rng(weight_seed)``, layer 1
first, in C order of the ``(C_out, C_in, k, k)`` kernel (BindsNET's ``wmin + (wmax − wmin)·rand``
path). They are fixed (no plasticity, no normalisation).

**Exact sums (``exact_sums = True``, default).** Each weight is rounded down to a multiple of a
power of two ``q = 2^(⌈log2(fan_in · w_c)⌉ − 24)`` (2⁻¹⁵ mV for the 8×8 layer with w_c = 7). Every
partial sum of a step's synaptic input is then a multiple of q below ``2^24 · q``, i.e. exactly
representable in float32, so the input current does not depend on the order of summation. That
is what lets the event-driven numba kernel, the torch conv2d (CPU or CUDA with TF32 off) and the
dense numpy reference agree spike for spike. The rounding moves a weight by less than q (3·10⁻⁵ mV
here), far below anything that matters; ``exact_sums = False`` keeps the raw float32 draws
(backends then agree except for rare 1-ulp ties at threshold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nrtool.core.registry import Registry
from nrtool.core.seeding import make_rng
from nrtool.errors import ConfigError
from nrtool.snn.config import PRESETS, LayerConfig, SnnConfig

__all__ = [
    "NETWORKS",
    "LayerSpec",
    "NetworkSpec",
    "build_network",
    "conv_out",
    "draw_weights",
]

#: Named topologies (``nrtool plugins`` lists them); values are layer tuples.
NETWORKS: Registry[tuple[LayerConfig, ...]] = Registry("network")
for _name, _layers in PRESETS.items():
    NETWORKS.add(_name, _layers)


def conv_out(n: int, k: int, s: int) -> int:
    """Return the output length of a valid convolution: ``⌊(n − k)/s⌋ + 1`` (0 if ``k > n``)."""
    return 0 if k > n else (n - k) // s + 1


@dataclass(frozen=True, slots=True)
class LayerSpec:
    """One resolved layer.

    Attributes:
        name: ``"l1"``, ``"l2"``, ….
        in_shape: source ``(C, H, W)``.
        out_shape: this layer's ``(C, H, W)``.
        kernel: kernel side.
        stride: stride.
        weight: float32, shape (C_out, C_in, k, k), values in [0, w_c) mV.
    """

    name: str
    in_shape: tuple[int, int, int]
    out_shape: tuple[int, int, int]
    kernel: int
    stride: int
    weight: NDArray[np.float32]

    @property
    def n_neurons(self) -> int:
        """Number of neurons ``C·H·W``."""
        c, h, w = self.out_shape
        return c * h * w


@dataclass(frozen=True, slots=True)
class NetworkSpec:
    """A resolved network: input shape and layers (input layer excluded)."""

    input_shape: tuple[int, int, int]
    layers: tuple[LayerSpec, ...]

    @property
    def layer_names(self) -> tuple[str, ...]:
        """``("input", "l1", …)``."""
        return ("input", *(ly.name for ly in self.layers))

    @property
    def output_shape(self) -> tuple[int, int, int]:
        """``(C, H, W)`` of the last layer."""
        return self.layers[-1].out_shape

    @property
    def n_input(self) -> int:
        """Number of input neurons."""
        c, h, w = self.input_shape
        return c * h * w


def _quantum(fan_in: int, w_c: float) -> float:
    return float(2.0 ** (math.ceil(math.log2(fan_in * w_c)) - 24))


def draw_weights(
    shapes: list[tuple[int, int, int, int]], w_c: float, seed: int, *, exact_sums: bool = True
) -> list[NDArray[np.float32]]:
    """Draw the fixed kernels, layer 1 first (see the module docstring).

    Args:
        shapes: ``(C_out, C_in, k, k)`` per layer.
        w_c: upper bound of the uniform distribution in mV.
        seed: weight seed.
        exact_sums: round to the exact-sum grid.

    Returns:
        float32 kernels of the given shapes.
    """
    rng = make_rng(seed)
    out = []
    for shp in shapes:
        w = rng.random(shp) * w_c
        if exact_sums:
            q = _quantum(shp[1] * shp[2] * shp[3], w_c)
            w = np.floor(w / q) * q
        out.append(np.ascontiguousarray(w, dtype=np.float32))
    return out


def build_network(cfg: SnnConfig) -> NetworkSpec:
    """Resolve shapes and draw weights for ``cfg``.

    Raises:
        ConfigError: a layer's output would be empty (kernel larger than its input).
    """
    shape: tuple[int, int, int] = (1, int(cfg.input_hw[0]), int(cfg.input_hw[1]))
    inp = shape
    shapes: list[tuple[int, int, int, int]] = []
    geo: list[tuple[tuple[int, int, int], tuple[int, int, int], LayerConfig]] = []
    for i, ly in enumerate(cfg.topology):
        ho, wo = conv_out(shape[1], ly.kernel, ly.stride), conv_out(shape[2], ly.kernel, ly.stride)
        if ho < 1 or wo < 1:
            msg = (
                f"snn.layers[{i}]: kernel {ly.kernel} does not fit its {shape[1]}×{shape[2]} input"
            )
            raise ConfigError(msg)
        out = (ly.channels, ho, wo)
        shapes.append((ly.channels, shape[0], ly.kernel, ly.kernel))
        geo.append((shape, out, ly))
        shape = out
    weights = draw_weights(shapes, cfg.w_c, cfg.weight_seed, exact_sums=cfg.exact_sums)
    layers = tuple(
        LayerSpec(f"l{i + 1}", ins, outs, ly.kernel, ly.stride, w)
        for i, ((ins, outs, ly), w) in enumerate(zip(geo, weights, strict=True))
    )
    return NetworkSpec(inp, layers)
