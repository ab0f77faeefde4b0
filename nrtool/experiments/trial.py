"""Replay one closed-loop trial of a scenario and write its artefacts.

``replay_trial`` resolves a :class:`~nrtool.experiments.scenarios.Scenario` into a trial, builds
the φ source named by ``feedback`` from :data:`FEEDBACKS`, runs :func:`nrtool.sim.loop.run_trial`
and writes into the output directory (each file under a temporary name, then renamed):

* ``metrics.json`` — the §10 trial metrics, the per-stage compute times (mean per call and
  total, like the paper's computation-times table), scenario, seed and settings;
* ``trajectory.h5`` — every per-tick array of the :class:`~nrtool.core.trajectory.Trajectory`
  under ``/trajectory`` (format ``nrtool-trajectory`` v1);
* ``trajectory.png`` — a 3D plot of the EE path, the baseline reference and the obstacle.

Feedback factories (``FEEDBACKS``) take ``(seed, options)`` and return a
:class:`~nrtool.plan.protocols.Feedback`. Only ``none`` (the baseline) is built in here; the
SNN-based modes (``snn``, ``raw-events``, ``random-events``) are registered by the pipeline
wiring with ``FEEDBACKS.register_lazy(name, "module:factory")``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from nrtool.core.config import build_config
from nrtool.core.registry import Registry
from nrtool.core.trajectory import Trajectory
from nrtool.errors import ConfigError, WriterError
from nrtool.experiments.scenarios import Scenario
from nrtool.plan.protocols import Feedback, ZeroFeedback

__all__ = [
    "FEEDBACKS",
    "TRAJECTORY_FORMAT",
    "plot_trajectory",
    "read_trajectory_h5",
    "replay_trial",
    "write_trajectory_h5",
]

TRAJECTORY_FORMAT = "nrtool-trajectory"
FeedbackFactory = Callable[[int, Mapping[str, Any]], Feedback]
FEEDBACKS: Registry[FeedbackFactory] = Registry("feedback mode", group="nrtool.feedbacks")
FEEDBACKS.add("none", lambda seed, options: ZeroFeedback())


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def write_trajectory_h5(path: Path, traj: Trajectory) -> Path:
    """Write a trajectory to HDF5 (temporary name + rename).

    Layout: ``/trajectory/<field>`` datasets (float64/bool, see
    :data:`nrtool.core.trajectory.TRAJECTORY_FIELDS`) plus ``start``/``goal``; root attributes
    ``format``, ``format_version``, ``reason``, ``pair_names`` (JSON) and ``meta`` (JSON).
    """
    import h5py

    tmp = _tmp(path)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = TRAJECTORY_FORMAT
            f.attrs["format_version"] = 1
            f.attrs["reason"] = traj.reason
            f.attrs["pair_names"] = json.dumps(list(traj.pair_names))
            f.attrs["meta"] = json.dumps(dict(traj.meta), default=str)
            g = f.create_group("trajectory")
            for name, arr in traj.arrays().items():
                g.create_dataset(name, data=np.asarray(arr))
        tmp.replace(path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        msg = f"{path}: cannot write trajectory: {err}"
        raise WriterError(msg) from err
    return path


def read_trajectory_h5(path: Path) -> Trajectory:
    """Read a file written by :func:`write_trajectory_h5`."""
    import h5py

    from nrtool.errors import ReaderError

    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != TRAJECTORY_FORMAT:
                msg = f"{path}: not an nrtool trajectory file"
                raise ReaderError(msg)
            arrays = {k: np.asarray(v[()]) for k, v in f["trajectory"].items()}
            return Trajectory.from_arrays(
                arrays,
                reason=str(f.attrs["reason"]),
                pair_names=tuple(json.loads(str(f.attrs["pair_names"]))),
                meta=json.loads(str(f.attrs["meta"])),
            )
    except (OSError, KeyError) as err:
        msg = f"{path}: cannot read trajectory: {err}"
        raise ReaderError(msg) from err


def plot_trajectory(path: Path, traj: Trajectory, reference: np.ndarray | None = None) -> Path:
    """Save a 3D plot of the EE path (Agg backend; temporary name + rename)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    y = traj.y
    ax.plot(y[:, 0], y[:, 1], y[:, 2], color="tab:green", label="EE path")
    if reference is not None and len(reference) > 1:
        ax.plot(reference[:, 0], reference[:, 1], reference[:, 2], "k--", lw=0.8, label="Y_ref")
    ob = traj.obstacle
    ok = np.all(np.isfinite(ob), axis=1)
    if bool(ok.any()):
        ax.plot(ob[ok, 0], ob[ok, 1], ob[ok, 2], color="tab:red", lw=1.0, label="obstacle")
        ax.scatter(*ob[ok][0], color="tab:red", s=30)
    hit = traj.overlap.any(axis=1) if traj.overlap.shape[1] else np.zeros(len(traj), bool)
    if bool(hit.any()):
        ax.scatter(y[hit, 0], y[hit, 1], y[hit, 2], color="tab:orange", s=6, label="overlap")
    ax.scatter(*traj.start, color="tab:blue", s=30, label="start")
    ax.scatter(*traj.goal, color="k", marker="x", s=40, label="goal")
    pts = np.vstack([y, traj.start[None], traj.goal[None], ob[ok]])
    centre = (pts.max(0) + pts.min(0)) / 2
    half = max(float((pts.max(0) - pts.min(0)).max()) / 2, 0.05)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(str(traj.meta.get("trial", "")))
    tmp = _tmp(path).with_suffix(".png")
    fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    tmp.replace(path)
    return path


def _write_json(path: Path, obj: Mapping[str, Any]) -> None:
    tmp = _tmp(path)
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")
    tmp.replace(path)


def _json_default(o: object) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def replay_trial(
    scenario: Scenario,
    out_dir: Path,
    *,
    feedback: str = "none",
    seed: int = 0,
    overrides: tuple[str, ...] = (),
    feedback_options: Mapping[str, Any] | None = None,
    asset_dir: Path | None = None,
    plot: bool = True,
) -> dict[str, Any]:
    """Run one trial and write ``metrics.json``, ``trajectory.h5`` and ``trajectory.png``.

    Args:
        scenario: what to run.
        out_dir: output directory (created).
        feedback: name in :data:`FEEDBACKS`.
        seed: root seed of the trial.
        overrides: dotted ``--set`` overrides of :class:`nrtool.sim.loop.LoopConfig`.
        feedback_options: passed to the feedback factory.
        asset_dir: asset cache root.
        plot: write the 3D plot.

    Returns:
        The content of ``metrics.json``.
    """
    from nrtool.metrics.trajectory import trial_metrics
    from nrtool.plan.dmp import Dmp
    from nrtool.sim.loop import STAGES, LoopConfig, run_trial

    try:
        cfg = build_config(LoopConfig, {}, overrides)
    except ConfigError as err:
        msg = f"--set {err}"
        raise ConfigError(msg) from None
    factory = FEEDBACKS.get(feedback)
    fb = factory(seed, dict(feedback_options or {}))
    spec = scenario.trial_spec()
    result = run_trial(spec, cfg, fb, seed=seed, asset_dir=asset_dir)
    traj = result.trajectory
    metrics = trial_metrics(traj, delta_g=cfg.motion.delta_g)
    stages = {
        k: {
            "total_s": result.timings_s[k],
            "calls": result.calls[k],
            "mean_s": result.timings_s[k] / result.calls[k] if result.calls[k] else 0.0,
        }
        for k in STAGES
    }
    doc: dict[str, Any] = {
        "scenario": scenario.model_dump(mode="json"),
        "feedback": feedback,
        "seed": seed,
        "metrics": metrics,
        "compute_times": stages,
        "wall_s": result.wall_s,
        "trajectory_sha256": traj.digest(),
        "settings": cfg.model_dump(mode="json"),
        "meta": dict(traj.meta),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    write_trajectory_h5(out_dir / "trajectory.h5", traj)
    if plot:
        ref = None
        if spec.variant == "path":
            ref = Dmp(traj.start, traj.goal, cfg.motion.dmp).rollout_reference()
        plot_trajectory(out_dir / "trajectory.png", traj, ref)
    _write_json(out_dir / "metrics.json", doc)
    return doc
