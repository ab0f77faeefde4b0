"""Named parameter sets of the closed loop and how ``--params`` / ``--set`` are resolved.

A parameter set is a nested mapping with the same keys as ``--set``: the top-level keys
``method``, ``emulate``, ``snn`` and ``decode`` configure the feedback
(:class:`nrtool.experiments.feedback.FeedbackConfig`), every other key the loop
(:class:`nrtool.sim.loop.LoopConfig`, e.g. ``motion.delta_obs``). ``--params`` takes a name from
:data:`PARAMETER_SETS` or a TOML file with those keys; ``--set`` items are applied on top.

``default`` is the spec's defaults (``algorithms.md`` §11). ``tuned_task1`` is the set tuned on
the **tuning** scenarios 1–3 only (as the paper did), recorded in ``recipes/tuned_task1.toml``
(the test suite checks that the file and this table agree). How it was found is in that file's
comments and in the fidelity report. ``tuned_task1_v2`` is ``tuned_task1`` plus a radius of
influence p₀ = 20 cells, re-tuned on scenarios 1–3 (validation 4 and 6 as a check) after the
scene lighting was calibrated for M1 visibility (:mod:`nrtool.sim.scenes`); it is recorded in
``recipes/tuned_task1_v2.toml``. Both sets are meant for the current (sun) lighting; the
earlier ``tuned_task1`` numbers in the report were measured under the old lighting.
``tuned_task1_v3`` (tuned on scenario 1 with the Task 1 validation scenarios 4–6 as the check;
``recipes/tuned_task1_v3.toml``) renders the camera at 320×240 and erodes with s_BE = 2 at that
resolution, which removes the background's sub-2-px ego-motion edges but keeps a near
obstacle's outline; with the background gone the decoder gain can be high (C_δ 12000, φ_max
500) and θ low (20). It meets the Task 1 fidelity target (93 % on testing 12–16) at about 3×
the render cost of the 160×120 sets.

Stable names (registered names never change meaning; a re-tuned set gets a new name and
becomes the default only after the fidelity protocol has validated it):

- ``paper-sim`` — the set the fidelity protocol validated, today the values of
  ``tuned_task1_v3``. It is what ``--params`` and a recipe without ``params`` use
  (:data:`DEFAULT_PARAMS`).
- ``spec-defaults`` — the spec's untuned values (``algorithms.md`` §11); ``default`` is its
  older name, kept with the same meaning.
- ``paper-real`` — ``paper-sim`` with the paper's five real-robot changes (its "Real
  Experiments" section): K_p 5 → 2, K_d 10 → 5, K_i 0 → 5, δ_y 0.01 → 0.02 m and θ → 45. The
  paper applied them to its simulation set; nrtool applies the same absolute values to its
  validated one. For recordings of a real arm and camera, not validated in simulation.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from nrtool.core.config import apply_overrides, build_config, load_toml
from nrtool.errors import ConfigError

__all__ = ["DEFAULT_PARAMS", "PARAMETER_SETS", "ResolvedParams", "load_params", "resolve_params"]

#: The set used when ``--params`` (or a recipe's ``params``) is not given.
DEFAULT_PARAMS = "paper-sim"

#: Named parameter sets (nested, ``--set`` key layout).
PARAMETER_SETS: dict[str, dict[str, Any]] = {
    "default": {},
    "tuned_task1": {
        "emulate": {"theta": 30.0},
        "snn": {"erosion": 0},
        "decode": {"t_act": 0.3, "pf": {"c_delta": 1000.0, "phi_max": 150.0}},
    },
    "tuned_task1_v2": {
        "emulate": {"theta": 30.0},
        "snn": {"erosion": 0},
        "decode": {"t_act": 0.3, "pf": {"c_delta": 1000.0, "phi_max": 150.0, "p0": 20.0}},
    },
    "tuned_task1_v3": {
        "camera": {"width": 320, "height": 240},
        "emulate": {"theta": 20.0},
        "snn": {"erosion": 2},
        "decode": {"t_act": 0.3, "pf": {"c_delta": 12000.0, "phi_max": 500.0, "p0": 20.0}},
    },
}
PARAMETER_SETS["spec-defaults"] = {}
PARAMETER_SETS["paper-sim"] = copy.deepcopy(PARAMETER_SETS["tuned_task1_v3"])
PARAMETER_SETS["paper-real"] = {
    **copy.deepcopy(PARAMETER_SETS["paper-sim"]),
    "motion": {"delta_y": 0.02, "pid": {"kp": 2.0, "kd": 5.0, "ki": 5.0}},
    "emulate": {"theta": 45.0},
}


def load_params(spec: str | Path | None) -> dict[str, Any]:
    """Return the parameter set named ``spec`` or read from a TOML file (None → ``paper-sim``).

    Raises:
        ConfigError: neither a known name nor a readable TOML file.
    """
    text = DEFAULT_PARAMS if spec is None else str(spec)
    if text in PARAMETER_SETS:
        return copy.deepcopy(PARAMETER_SETS[text])
    p = Path(text)
    if p.suffix.lower() == ".toml" or p.exists():
        return load_toml(p)
    names = ", ".join(sorted(PARAMETER_SETS))
    msg = f"--params {text!r}: not a parameter set ({names}) or a TOML file"
    raise ConfigError(msg)


class ResolvedParams:
    """The loop config and the feedback config mapping of one run.

    Attributes:
        loop: a :class:`nrtool.sim.loop.LoopConfig`.
        feedback: a :class:`nrtool.experiments.feedback.FeedbackConfig`.
        source: the parameter-set name or file (:data:`DEFAULT_PARAMS` when none was given).
    """

    def __init__(self, loop: Any, feedback: Any, source: str) -> None:
        self.loop = loop
        self.feedback = feedback
        self.source = source

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready record of both configs."""
        return {
            "params": self.source,
            "loop": self.loop.model_dump(mode="json"),
            "feedback": self.feedback.model_dump(mode="json"),
        }


def _split(values: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    from nrtool.experiments.feedback import FEEDBACK_KEYS

    loop = {k: v for k, v in values.items() if k not in FEEDBACK_KEYS}
    fb = {k: v for k, v in values.items() if k in FEEDBACK_KEYS}
    return loop, fb


def _check_emulator(fb: Any) -> None:
    """Validate ``emulate.*`` against the method's own config now (fail before any run)."""
    from nrtool.emulate import EMULATORS

    cls = EMULATORS.get(fb.method.strip().lower())
    try:
        build_config(cls.Config, dict(fb.emulate))
    except ConfigError as err:
        msg = f"--set emulate ({fb.method}): {err}"
        raise ConfigError(msg) from None


def resolve_params(
    params: str | Path | None = None,
    overrides: Iterable[str] = (),
    *,
    method: str | None = None,
) -> ResolvedParams:
    """Resolve ``--params``, ``--method`` and ``--set`` into validated configs.

    Raises:
        ConfigError: an unknown key or a bad value; the message starts with ``--set`` or
            ``--params`` and names the key.
    """
    from nrtool.experiments.feedback import FeedbackConfig, split_overrides
    from nrtool.sim.loop import LoopConfig

    base = load_params(params)
    loop_base, fb_base = _split(base)
    loop_ov, fb_ov = split_overrides(list(overrides))
    if method is not None:
        fb_base["method"] = method.strip().lower()
    try:
        build_config(LoopConfig, loop_base)
        build_config(FeedbackConfig, fb_base)
    except ConfigError as err:
        msg = f"--params {params}: {err}"
        raise ConfigError(msg) from None
    try:
        loop = build_config(LoopConfig, apply_overrides(loop_base, loop_ov))
        fb = build_config(FeedbackConfig, apply_overrides(fb_base, fb_ov))
    except ConfigError as err:
        msg = f"--set {err}"
        raise ConfigError(msg) from None
    _check_emulator(fb)
    return ResolvedParams(loop, fb, str(params) if params is not None else DEFAULT_PARAMS)
