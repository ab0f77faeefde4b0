"""Configuration of stages P, S and N (``algorithms.md`` §3–§6, defaults of §11).

Every field has the spec's default; unknown keys are errors (``StageConfig``). The topology is a
list of convolutional LIF layers; ``network`` names a preset from :data:`PRESETS` and ``layers``
(when given) replaces it.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from nrtool.core.config import StageConfig

__all__ = [
    "PRESETS",
    "BackendName",
    "LayerConfig",
    "NeuronConfig",
    "PoissonMode",
    "SnnConfig",
]

PoissonMode = Literal["bindsnet", "bernoulli"]
#: ``auto`` or a name of :data:`nrtool.snn.backends.BACKENDS` (built-ins: numba, torch, numpy;
#: plugins through the ``nrtool.snn_backends`` entry points), checked when a config is built
BackendName = str


class LayerConfig(StageConfig):
    """One convolutional LIF layer: valid cross-correlation, no padding, zero bias.

    Attributes:
        kernel: square kernel side in cells of the source layer.
        stride: stride in both axes (spec A8: the second layer of the paper's net uses 2).
        channels: output channels (spec default 1, §6.1).
    """

    kernel: int = Field(8, ge=1)
    stride: int = Field(4, ge=1)
    channels: int = Field(1, ge=1)


#: Named topologies. ``csnn2`` is the paper's network (8×8/4 → 4×4/2, spec §6.1, A8).
#: ``csnn1`` is the single-layer variant of the paper's parameter sets 13/14, whose kernel is not
#: published: nrtool uses 24×24/8, the one square kernel with stride 8 that maps 120×160 onto the
#: same 13×18 grid (⌊(120−24)/8⌋+1 = 13, ⌊(160−24)/8⌋+1 = 18) with a receptive field close to the
#: two-layer net's 20×20 pixels.
PRESETS: dict[str, tuple[LayerConfig, ...]] = {
    "csnn2": (LayerConfig(kernel=8, stride=4), LayerConfig(kernel=4, stride=2)),
    "csnn1": (LayerConfig(kernel=24, stride=8),),
}


class NeuronConfig(StageConfig):
    """BindsNET ``DiehlAndCookNodes`` constants (spec §6.2) with the paper's v_rest/v_reset.

    Attributes:
        v_thresh: threshold in mV (``≥`` comparison).
        v_rest: resting potential in mV (paper: −62, raised from −65).
        v_reset: reset potential in mV (paper: −62).
        t_refrac_ms: refractory period in ms.
        tau_v_ms: membrane time constant in ms.
        one_spike: Parity (Flag A10): at most one spike per layer and step (BindsNET default
            True; nrtool default False).
        adaptive_threshold: Parity (Flag A9): the adaptive threshold of BindsNET with
            ``learning=True`` (θ_a grows by ``theta_plus`` per spike, persists across
            presentations and never resets). Off by default (the paper: "no learning").
        theta_plus: increment of θ_a in mV per spike, used only with ``adaptive_threshold``.
        tc_theta_decay_ms: time constant of θ_a's decay in ms.
        lbound: lower bound of v in mV, or None.
    """

    v_thresh: float = -52.0
    v_rest: float = -62.0
    v_reset: float = -62.0
    t_refrac_ms: float = Field(5.0, ge=0.0)
    tau_v_ms: float = Field(100.0, gt=0.0)
    one_spike: bool = False
    adaptive_threshold: bool = False
    theta_plus: float = 0.05
    tc_theta_decay_ms: float = Field(1e7, gt=0.0)
    lbound: float | None = None


class SnnConfig(StageConfig):
    """Preprocessing, encoding and network of the C-SNN.

    Attributes:
        input_hw: SNN input size (rows, cols), spec §4: 120×160.
        erosion: binary-erosion structure side s_BE at sensor resolution (spec §3, A5); ≤ 1 off.
        resize: resize mode to ``input_hw`` (spec §4, A6).
        r_on_hz: Poisson rate of ON pixels in Hz (A7: 100).
        r_off_hz: rate of OFF pixels in Hz; None = r_on_hz / 2 (the paper).
        poisson_mode: ``bindsnet`` interval generator (default, spec §5) or ``bernoulli``.
        t_sim_ms: simulated time per presentation in ms.
        dt_ms: step in ms.
        network: preset name from :data:`PRESETS`.
        layers: explicit topology replacing the preset.
        w_c: weights are i.i.d. U[0, w_c) (spec §6.1).
        weight_seed: seed of the weight generator (the paper's "Seed 1").
        exact_sums: round weights to a power-of-two grid fine enough that every synaptic sum
            is exact in float32 (module docstring of :mod:`nrtool.snn.networks`); makes the
            backends agree spike for spike.
        neuron: LIF constants.
        reset_between_frames: reset v, refractory counters and last spikes before each
            presentation (spec §6.4, A11; default False: state carries over).
        backend: ``auto`` picks numba on the CPU and torch on CUDA; otherwise a name of
            :data:`nrtool.snn.backends.BACKENDS` (a plugin's included), case-insensitive.
        device: torch device (``cpu`` or ``cuda``); numba and numpy always run on the CPU.
        record_v: monitor membrane potentials at every step.
        record_rasters: monitor spike rasters of every non-input layer (the output raster is
            always kept).
    """

    input_hw: tuple[int, int] = (120, 160)
    erosion: int = Field(2, ge=0)
    resize: Literal["max", "nearest", "linear_label"] = "max"
    r_on_hz: float = Field(100.0, ge=0.0)
    r_off_hz: float | None = Field(None, ge=0.0)
    poisson_mode: PoissonMode = "bindsnet"
    t_sim_ms: float = Field(20.0, gt=0.0)
    dt_ms: float = Field(1.0, gt=0.0)
    network: str = "csnn2"
    layers: tuple[LayerConfig, ...] | None = None
    w_c: float = Field(7.0, gt=0.0)
    weight_seed: int = 1
    exact_sums: bool = True
    neuron: NeuronConfig = NeuronConfig()
    reset_between_frames: bool = False
    backend: BackendName = "auto"
    device: str = "cpu"
    record_v: bool = False
    record_rasters: bool = True

    @field_validator("backend")
    @classmethod
    def _known_backend(cls, value: str) -> str:
        name = value.strip().lower()
        if name == "auto":
            return name
        # the registry module loads numba: imported only when a backend is named
        from nrtool.snn.backends import BACKENDS

        if name not in BACKENDS:
            msg = (
                f"unknown backend {value!r}; expected auto or one of {', '.join(BACKENDS.names())}"
            )
            raise ValueError(msg)
        return name

    @model_validator(mode="after")
    def _check(self) -> SnnConfig:
        if self.layers is None and self.network not in PRESETS:
            names = ", ".join(sorted(PRESETS))
            msg = f"network {self.network!r} is not a preset ({names}); give layers instead"
            raise ValueError(msg)
        steps = self.t_sim_ms / self.dt_ms
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            msg = f"t_sim_ms ({self.t_sim_ms}) must be a positive multiple of dt_ms ({self.dt_ms})"
            raise ValueError(msg)
        if self.input_hw[0] < 1 or self.input_hw[1] < 1:
            msg = f"input_hw must be positive, got {self.input_hw}"
            raise ValueError(msg)
        return self

    @property
    def n_steps(self) -> int:
        """Steps per presentation ``T = t_sim_ms / dt_ms``."""
        return round(self.t_sim_ms / self.dt_ms)

    @property
    def topology(self) -> tuple[LayerConfig, ...]:
        """The layers actually used."""
        return self.layers if self.layers is not None else PRESETS[self.network]

    @property
    def r_off(self) -> float:
        """Effective OFF rate in Hz."""
        return self.r_on_hz / 2.0 if self.r_off_hz is None else self.r_off_hz
