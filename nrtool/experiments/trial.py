"""Replay one closed-loop trial of a scenario and write its artefacts.

``replay_trial`` resolves a :class:`~nrtool.experiments.scenarios.Scenario` into a trial, builds
the φ source named by ``feedback`` from :data:`FEEDBACKS`, runs :func:`nrtool.sim.loop.run_trial`
and writes into the output directory (each file under a temporary name, then renamed;
``metrics.json`` last, so its presence marks a finished trial):

* ``metrics.json`` — the §10 trial metrics, the per-stage compute times (mean per call, total
  and share, like the paper's computation-times table), scenario, seed, parameter set and both
  configs, the baseline's metrics and the ratios T/T_base, l_Y/l_base when a baseline is known;
* ``trajectory.h5`` — every per-tick array of the :class:`~nrtool.core.trajectory.Trajectory`
  under ``/trajectory`` (format ``nrtool-trajectory`` v1) and, for perception feedbacks, one row
  per perception iteration under ``/perception`` (time, source frame time, event, input-pixel,
  spike and obstacle-point counts, decoded image-plane φ̃);
* ``recording.h5`` — the rendered camera frames and the emulated events of the presented event
  images (nrtool HDF5, readable by :func:`nrtool.io.open_recording`, ``nrtool inspect``,
  ``nrtool snn --frames`` and ``nrtool emulate``); only for perception feedbacks, or for the
  baseline with ``record_frames``;
* ``trajectory.png`` — a 3D plot of the EE path, the pre-planned reference, the obstacle and the
  baseline path when one is known;
* ``camera_events.mp4`` (``video=True``) — the camera view with the events overlaid.

Feedback factories (``FEEDBACKS``) take ``(seed, options)`` and return a
:class:`~nrtool.plan.protocols.Feedback`. ``none`` (the baseline) is built in; ``snn``,
``raw-events`` and ``random-events`` live in :mod:`nrtool.experiments.feedback`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.atomic import write_atomic
from nrtool.core.registry import Registry
from nrtool.core.trajectory import Trajectory
from nrtool.errors import ReaderError, WriterError
from nrtool.experiments.manifest import remove_stale_partials
from nrtool.experiments.scenarios import Scenario
from nrtool.plan.protocols import Feedback, ZeroFeedback

__all__ = [
    "FEEDBACKS",
    "PERCEPTION_FIELDS",
    "PERCEPTION_STAGES",
    "TRAJECTORY_FORMAT",
    "TrialSetup",
    "build_trial",
    "check_output_dir",
    "compute_table",
    "perception_call_stats",
    "perception_means",
    "plot_trajectory",
    "read_perception_h5",
    "read_trajectory_h5",
    "replay_trial",
    "run_setup",
    "write_trajectory_h5",
]

TRAJECTORY_FORMAT = "nrtool-trajectory"
FeedbackFactory = Callable[[int, Mapping[str, Any]], Feedback]
FEEDBACKS: Registry[FeedbackFactory] = Registry("feedback mode", group="nrtool.feedbacks")
FEEDBACKS.add("none", lambda seed, options: ZeroFeedback())
FEEDBACKS.register_lazy("snn", "nrtool.experiments.feedback:snn_feedback")
FEEDBACKS.register_lazy("raw-events", "nrtool.experiments.feedback:raw_events_feedback")
FEEDBACKS.register_lazy("random-events", "nrtool.experiments.feedback:random_events_feedback")

#: per-perception-iteration columns of ``/perception`` (float64 each)
PERCEPTION_FIELDS = (
    "t_s",
    "presented",
    "frame_t_us",
    "n_events",
    "n_input_pixels",
    "n_spikes",
    "n_spikes_all",
    "n_obstacle_points",
    "phi_u",
    "phi_v",
    "emulate_s",
    "snn_s",
    "decode_s",
)
#: stages of one perception iteration, timed per call (``<stage>_s`` columns above)
PERCEPTION_STAGES = ("emulate", "snn", "decode")
MARKER = "metrics.json"


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def perception_table(info: Sequence[Mapping[str, float]]) -> dict[str, NDArray[np.float64]]:
    """Stack the feedback's per-call ``info`` rows into float64 (n,) columns (missing → NaN)."""
    return {
        k: np.asarray([float(r.get(k, np.nan)) for r in info], dtype=np.float64)
        for k in PERCEPTION_FIELDS
    }


def write_trajectory_h5(
    path: Path,
    traj: Trajectory,
    perception: Mapping[str, NDArray[np.float64]] | None = None,
) -> Path:
    """Write a trajectory to HDF5 (temporary name + rename).

    Layout: ``/trajectory/<field>`` datasets (float64/bool, see
    :data:`nrtool.core.trajectory.TRAJECTORY_FIELDS`) plus ``start``/``goal``; optional
    ``/perception/<column>`` float64 (m,) datasets (:data:`PERCEPTION_FIELDS`); root attributes
    ``format``, ``format_version``, ``reason``, ``pair_names`` (JSON) and ``meta`` (JSON).
    """
    from nrtool.io.hdf5 import create_h5

    with create_h5(path, "trajectory") as f:
        f.attrs["format"] = TRAJECTORY_FORMAT
        f.attrs["format_version"] = 1
        f.attrs["reason"] = traj.reason
        f.attrs["pair_names"] = json.dumps(list(traj.pair_names))
        f.attrs["meta"] = json.dumps(dict(traj.meta), default=str)
        g = f.create_group("trajectory")
        for name, arr in traj.arrays().items():
            g.create_dataset(name, data=np.asarray(arr))
        if perception is not None:
            pg = f.create_group("perception")
            for name, col in perception.items():
                pg.create_dataset(name, data=np.asarray(col, dtype=np.float64))
    return path


def is_trajectory_h5(path: Path) -> bool:
    """Whether ``path`` is an HDF5 file written by :func:`write_trajectory_h5`."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return bool(f.attrs.get("format") == TRAJECTORY_FORMAT)
    except OSError:
        return False


def read_trajectory_h5(path: Path) -> Trajectory:
    """Read a file written by :func:`write_trajectory_h5`.

    Raises:
        ReaderError: not such a file or unreadable.
    """
    import h5py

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


def read_perception_h5(path: Path) -> dict[str, NDArray[np.float64]]:
    """Read the ``/perception`` table of a trajectory file ({} when it has none)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            if "perception" not in f:
                return {}
            return {k: np.asarray(v[()], dtype=np.float64) for k, v in f["perception"].items()}
    except OSError as err:
        msg = f"{path}: cannot read trajectory: {err}"
        raise ReaderError(msg) from err


def plot_trajectory(
    path: Path,
    traj: Trajectory,
    reference: np.ndarray | None = None,
    baseline: Trajectory | None = None,
) -> Path:
    """Save a 3D plot of the EE path (Agg backend; temporary name + rename).

    Args:
        path: output PNG.
        traj: the trial.
        reference: float64 (m, 3) pre-planned path Y_ref, or None.
        baseline: the baseline trial of the same scenario, drawn in grey, or None.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    y = traj.y
    ax.plot(y[:, 0], y[:, 1], y[:, 2], color="tab:green", label="EE path")
    extra = [y]
    if baseline is not None:
        yb = baseline.y
        ax.plot(yb[:, 0], yb[:, 1], yb[:, 2], color="0.55", lw=1.0, label="baseline")
        extra.append(yb)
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
    pts = np.vstack([*extra, traj.start[None], traj.goal[None], ob[ok]])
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
    # ".NAME.PID.tmp.png": a pid-carrying partial name (manifest.remove_stale_partials)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.png")
    try:
        fig.savefig(tmp, dpi=100, format="png")
        tmp.replace(path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        msg = f"{path}: cannot write the plot: {err.strerror or err}"
        raise WriterError(msg) from err
    finally:
        plt.close(fig)
    return path


def write_json(path: Path, obj: Mapping[str, Any]) -> None:
    """Write JSON under a temporary name and rename.

    Raises:
        WriterError: the file cannot be written (a full disk …); names ``path``.
    """
    text = json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n"
    write_atomic(path, lambda fh: fh.write(text.encode()))


def _json_default(o: object) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def check_output_dir(out_dir: Path, force: bool) -> None:
    """Refuse to overwrite a finished trial directory unless ``force``.

    A directory holding ``metrics.json`` is finished (that file is written last); without it,
    the directory is an interrupted run and is reused: the partial files of writers that are
    gone (a killed run) are removed, those of a live process are kept
    (:func:`nrtool.experiments.manifest.remove_stale_partials`).

    Raises:
        WriterError: ``out_dir`` is a file, or a finished trial and ``force`` is False.
    """
    if out_dir.exists() and not out_dir.is_dir():
        msg = f"-o {out_dir}: exists and is not a directory"
        raise WriterError(msg)
    if (out_dir / MARKER).exists() and not force:
        msg = (
            f"-o {out_dir}: holds a finished trial ({MARKER}); pass --force to overwrite it "
            "or choose another directory"
        )
        raise WriterError(msg)
    out_dir.mkdir(parents=True, exist_ok=True)
    if force:
        (out_dir / MARKER).unlink(missing_ok=True)
    remove_stale_partials(out_dir)


def perception_means(table: Mapping[str, NDArray[np.float64]]) -> dict[str, float]:
    """Per-presentation means of what reached the SNN and what the decoder called obstacle.

    Args:
        table: the ``/perception`` columns (:func:`perception_table` or
            :func:`read_perception_h5`); calls that presented nothing are left out.

    Returns:
        ``{"input_pixels_mean", "obstacle_points_mean"}`` (0.0 without presentations).
    """
    shown = np.asarray(table.get("presented", ()), np.float64) > 0
    out = {}
    for key, col in (("input_pixels", "n_input_pixels"), ("obstacle_points", "n_obstacle_points")):
        vals = np.asarray(table.get(col, np.zeros(shown.shape)), np.float64)[shown]
        out[f"{key}_mean"] = float(vals.mean()) if vals.size else 0.0
    return out


def _mean_std(x: NDArray[np.float64]) -> dict[str, Any]:
    n = int(x.size)
    return {
        "calls": n,
        "mean_s": float(x.mean()) if n else 0.0,
        "std_s": float(x.std(ddof=1)) if n > 1 else 0.0,
    }


def perception_call_stats(info: Sequence[Mapping[str, float]]) -> dict[str, Any]:
    """Per-call statistics of the perception stages (the paper's "Mean computation times").

    Args:
        info: the feedback's per-call rows (``presented``, ``n_input_pixels`` and the
            ``<stage>_s`` times of :data:`PERCEPTION_STAGES`).

    Returns:
        ``{"all": {stage: {calls, mean_s, std_s}}, "no_input": {...}}``: ``all`` over every
        call (emulation) or every presentation (SNN, decoding, and ``total`` = their sum per
        presentation); ``no_input`` over the presentations whose SNN input image was empty
        (no input spikes: the paper's "no stimuli" column). Times in seconds, std with ddof 1.
    """
    tab = perception_table(info)
    cols = {k: tab.get(f"{k}_s", np.full(len(info), np.nan)) for k in PERCEPTION_STAGES}
    presented = tab["presented"] > 0
    idle = presented & (tab["n_input_pixels"] == 0)
    out: dict[str, Any] = {}
    for name, sel in (("all", presented), ("no_input", idle)):
        d: dict[str, Any] = {}
        for k in PERCEPTION_STAGES:
            rows = np.isfinite(cols[k]) & (sel | (name == "all" and k == "emulate"))
            d[k] = _mean_std(cols[k][rows])
        tot = sum(np.nan_to_num(cols[k]) for k in PERCEPTION_STAGES)
        d["total"] = _mean_std(np.asarray(tot, np.float64)[sel])
        out[name] = d
    return out


def compute_table(timings_s: Mapping[str, float], calls: Mapping[str, int]) -> dict[str, Any]:
    """Per-stage compute times like the paper's table "Mean computation times".

    Returns:
        ``{stage: {total_s, calls, mean_s, share}}`` for every stage, plus ``perception``
        (emulate + snn + decode per perception iteration, the paper's total pipeline latency
        row) and ``total_s``. The per-call spread is :func:`perception_call_stats`.
    """
    total = float(sum(timings_s.values()))
    out: dict[str, Any] = {}
    for k, v in timings_s.items():
        n = int(calls.get(k, 0))
        out[k] = {
            "total_s": float(v),
            "calls": n,
            "mean_s": float(v) / n if n else 0.0,
            "share": float(v) / total if total > 0 else 0.0,
        }
    n_it = max(int(calls.get(k, 0)) for k in ("emulate", "snn", "decode"))
    p_tot = sum(float(timings_s.get(k, 0.0)) for k in ("emulate", "snn", "decode"))
    out["perception"] = {
        "total_s": p_tot,
        "calls": n_it,
        "mean_s": p_tot / n_it if n_it else 0.0,
        "share": p_tot / total if total > 0 else 0.0,
    }
    out["total_s"] = total
    return out


def _load_baseline(path: Path) -> Trajectory:
    p = path / "trajectory.h5" if path.is_dir() else path
    if not p.exists():
        msg = f"--baseline {path}: no trajectory.h5 there (a replay-trial output directory)"
        raise ReaderError(msg)
    return read_trajectory_h5(p)


def _with_meta(traj: Trajectory, extra: Mapping[str, Any]) -> Trajectory:
    return Trajectory.from_arrays(
        traj.arrays(), reason=traj.reason, pair_names=traj.pair_names, meta={**traj.meta, **extra}
    )


def _ratios(m: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, float]:
    out = {}
    for k in ("T", "l_Y"):
        if float(b[k]) > 0:
            out[f"{k}_ratio"] = float(m[k]) / float(b[k])
    return out


@dataclass(frozen=True, slots=True)
class TrialSetup:
    """Everything one closed-loop trial needs, built by :func:`build_trial`.

    Attributes:
        scenario: the scenario (obstacles moved away when ``obstacles_away``).
        spec: its :class:`nrtool.sim.loop.TrialSpec`.
        loop: the :class:`nrtool.sim.loop.LoopConfig` to run it with.
        feedback: the φ source (a fresh one: call :func:`run_setup` once per setup).
        feedback_name: the name it was built from (``none``, ``snn`` …).
        resolved: the resolved parameter set (loop and feedback configs, set name).
        seed: the trial's root seed.
    """

    scenario: Scenario
    spec: Any
    loop: Any
    feedback: Feedback
    feedback_name: str
    resolved: Any
    seed: int

    @property
    def perceptive(self) -> bool:
        """Whether the feedback looks at the camera (everything but ``none``)."""
        return self.feedback_name.strip().lower() != "none"


_BUILTIN_PERCEPTION = ("snn", "raw-events", "random-events")


def build_trial(
    scenario: Scenario,
    feedback: str = "none",
    params: str | Path | None = None,
    seed: int = 0,
    *,
    overrides: Sequence[str] = (),
    method: str | None = None,
    feedback_options: Mapping[str, Any] | None = None,
    record: bool = False,
    obstacles_away: bool = False,
) -> TrialSetup:
    """Resolve a scenario, a feedback mode and a parameter set into one runnable trial.

    The one place where a trial is put together: ``nrtool replay-trial``, the recipe runner,
    ``nrtool bench trial`` and the tests all call it, so they run the same thing.

    Args:
        scenario: what to run.
        feedback: a name in :data:`FEEDBACKS`.
        params: a named parameter set or a TOML file (None: ``paper-sim``).
        seed: root seed of the trial.
        overrides: dotted ``--set`` items on top of ``params``.
        method: emulation method, overriding the set's.
        feedback_options: options of a third-party feedback factory (the built-in perception
            modes take their config from ``params``/``overrides``).
        record: keep the presented event images (for ``recording.h5``).
        obstacles_away: move every obstacle 3 m away (the background check).

    Raises:
        ConfigError: a bad parameter set, override or feedback name.
    """
    from nrtool.experiments.params import resolve_params
    from nrtool.experiments.scenarios import with_obstacles_away

    resolved = resolve_params(params, overrides, method=method)
    name = feedback.strip().lower()
    opts: dict[str, Any] = dict(feedback_options or {})
    if name in _BUILTIN_PERCEPTION:
        opts = {"config": resolved.feedback, "record": record}
    fb = FEEDBACKS.get(feedback)(seed, opts)
    spec = scenario.trial_spec()
    if obstacles_away:
        spec = with_obstacles_away(spec)
    return TrialSetup(scenario, spec, resolved.loop, fb, feedback, resolved, seed)


def run_setup(setup: TrialSetup, asset_dir: Path | None = None, **loop_updates: Any) -> Any:
    """Run a built trial (:func:`nrtool.sim.loop.run_trial`); ``loop_updates`` patch the loop.

    Returns:
        The :class:`nrtool.sim.loop.TrialResult`.
    """
    from nrtool.sim.loop import run_trial

    cfg = setup.loop.model_copy(update=loop_updates) if loop_updates else setup.loop
    return run_trial(setup.spec, cfg, setup.feedback, seed=setup.seed, asset_dir=asset_dir)


def replay_trial(
    scenario: Scenario,
    out_dir: Path,
    *,
    feedback: str = "none",
    seed: int = 0,
    overrides: tuple[str, ...] = (),
    params: str | Path | None = None,
    method: str | None = None,
    feedback_options: Mapping[str, Any] | None = None,
    asset_dir: Path | None = None,
    plot: bool = True,
    record: bool = True,
    video: bool = False,
    baseline: Path | None = None,
    run_baseline: bool = False,
    force: bool = False,
    compression: str = "blosc-lz4",
    obstacles_away: bool = False,
) -> dict[str, Any]:
    """Run one trial and write its artefacts (module docstring).

    Args:
        scenario: what to run.
        out_dir: output directory (created; a finished one needs ``force``).
        feedback: name in :data:`FEEDBACKS`.
        seed: root seed of the trial (camera noise, Poisson trains, random events).
        overrides: dotted ``--set`` overrides (loop keys, or ``method``/``emulate``/``snn``/
            ``decode`` for the feedback).
        params: a named parameter set or a TOML file (:mod:`nrtool.experiments.params`).
        method: emulation method (``--method``), overriding the parameter set's.
        feedback_options: extra options for a third-party feedback factory (the built-in
            perception modes take their config from ``params``/``overrides``).
        asset_dir: asset cache root.
        plot: write the 3D plot.
        record: write ``recording.h5`` (frames and events) for perception feedbacks.
        video: write ``camera_events.mp4`` (renders every camera tick; the trajectory is
            unchanged because the pixel noise is drawn per tick).
        baseline: a baseline trial (directory or trajectory file) to compare with and plot.
        run_baseline: also run the baseline (feedback ``none``, same seed and loop settings)
            into ``baseline/`` and compare with it.
        force: overwrite a finished ``out_dir``.
        compression: HDF5 column filter of ``recording.h5`` (blosc-lz4, gzip or none).
        obstacles_away: move every obstacle 3 m away (the background check).

    Returns:
        The content of ``metrics.json``.

    Raises:
        ConfigError: bad parameter set or override.
        WriterError: ``out_dir`` holds a finished trial and ``force`` is False.
    """
    from nrtool.metrics.trajectory import trial_metrics
    from nrtool.plan.dmp import Dmp

    setup = build_trial(
        scenario, feedback, params, seed, overrides=overrides, method=method,
        feedback_options=feedback_options, record=record or video, obstacles_away=obstacles_away,
    )  # fmt: skip
    check_output_dir(out_dir, force)
    base_traj = _load_baseline(baseline) if baseline is not None else None
    resolved = setup.resolved
    cfg = setup.loop
    perceptive = setup.perceptive
    fb = setup.feedback
    want_frames = (record and perceptive) or video
    spec = setup.spec
    result = run_setup(
        setup, asset_dir, record_frames=cfg.record_frames or want_frames, render_all_ticks=video
    )
    traj = _with_meta(
        result.trajectory,
        {
            "scenario": scenario.id,
            "scenario_json": scenario.model_dump_json(),
            "feedback": feedback,
            "params": resolved.source,
            "delta_g": cfg.motion.delta_g,
            **({"obstacles_away": True} if obstacles_away else {}),
        },
    )
    metrics = trial_metrics(traj, delta_g=cfg.motion.delta_g)
    doc: dict[str, Any] = {
        "scenario": scenario.model_dump(mode="json"),
        "feedback": feedback,
        "seed": seed,
        "metrics": metrics,
        "compute_times": compute_table(result.timings_s, result.calls),
        "wall_s": result.wall_s,
        "trajectory_sha256": traj.digest(),
        "settings": cfg.model_dump(mode="json"),
        "params": resolved.source,
        "meta": dict(traj.meta),
    }
    if perceptive:
        metrics.update(perception_means(perception_table(result.feedback_info)))
        doc["perception_times"] = perception_call_stats(result.feedback_info)
        doc["feedback_config"] = resolved.feedback.model_dump(mode="json")
        doc["perception_calls"] = len(result.feedback_info)
        doc["presentations"] = int(sum(r.get("presented", 0.0) for r in result.feedback_info))
    if run_baseline:
        bdoc = replay_trial(
            scenario, out_dir / "baseline", feedback="none", seed=seed, overrides=overrides,
            params=params, asset_dir=asset_dir, plot=False, record=False, force=True,
        )  # fmt: skip
        base_traj = read_trajectory_h5(out_dir / "baseline" / "trajectory.h5")
        doc["baseline"] = {"source": "baseline/", "metrics": bdoc["metrics"]}
    elif base_traj is not None:
        doc["baseline"] = {
            "source": str(baseline),
            "metrics": trial_metrics(base_traj, delta_g=cfg.motion.delta_g),
        }
    if "baseline" in doc:
        doc["vs_baseline"] = _ratios(metrics, doc["baseline"]["metrics"])
    info = result.feedback_info
    write_trajectory_h5(
        out_dir / "trajectory.h5", traj, perception_table(info) if perceptive else None
    )
    presentations = list(getattr(fb, "presentations", []) or [])
    if result.frames is not None and (record and (perceptive or cfg.record_frames)):
        write_recording(
            out_dir / "recording.h5",
            result.frames,
            presentations,
            scenario,
            seed,
            resolved,
            compression=compression,
            renderer=str(traj.meta.get("renderer", "tiny")),
        )
        doc["recording"] = "recording.h5"
    if video and result.frames is not None:
        write_video(out_dir / "camera_events.mp4", result.frames, presentations, cfg)
        doc["video"] = "camera_events.mp4"
    if plot:
        ref = None
        if spec.variant == "path":
            ref = Dmp(traj.start, traj.goal, cfg.motion.dmp).rollout_reference()
        plot_trajectory(out_dir / "trajectory.png", traj, ref, base_traj)
    write_json(out_dir / MARKER, doc)
    return doc


def _events_of(presentations: list[Any], width: int, height: int) -> Any:
    from nrtool.core.events import EventArray
    from nrtool.core.frames import EventImageStack
    from nrtool.core.geometry import SensorGeometry
    from nrtool.emulate import images_to_events

    sensor = SensorGeometry(width, height)
    if not presentations:
        return EventArray.empty(sensor)
    stack = EventImageStack(
        np.stack([p.image for p in presentations]).astype(np.int8),
        np.asarray([p.t_us for p in presentations], np.int64),
    )
    return images_to_events(stack)


def write_recording(
    path: Path,
    frames: Any,
    presentations: list[Any],
    scenario: Scenario,
    seed: int,
    resolved: Any,
    *,
    compression: str = "blosc-lz4",
    renderer: str = "tiny",
) -> Path:
    """Write the rendered frames and the presented event images as nrtool HDF5.

    ``compression`` names the HDF5 column filter (:data:`nrtool.io.hdf5.COMPRESSIONS`);
    ``renderer`` the pybullet renderer that drew the frames (``camera.renderer`` as used).

    Events: every non-zero pixel of each presented event image (at the emulator resolution,
    before erosion) becomes one event stamped with its source frame's time — the layout of
    ``nrtool emulate`` output, so ``nrtool snn --frames`` presents one image per frame.
    """
    from nrtool.core.geometry import SensorGeometry
    from nrtool.io.hdf5 import Hdf5EventWriter

    h, w = int(frames.frames.shape[1]), int(frames.frames.shape[2])
    events = _events_of(presentations, w, h)
    fcfg = resolved.feedback
    attrs = {
        "source": f"nrtool replay-trial --scenario {scenario.id} --seed {seed}",
        "scenario": scenario.id,
        "seed": int(seed),
        "params_set": resolved.source,
        "method": fcfg.method.lower(),
        "params_json": json.dumps(fcfg.emulate, sort_keys=True),
        "erosion": 0,
        "presentations_t_us": json.dumps([int(p.t_us) for p in presentations]),
        "renderer": {"tiny": "pybullet TinyRenderer", "egl": "pybullet eglRenderer"}.get(
            renderer, renderer
        ),
        "size": f"{w}x{h}",
    }
    with Hdf5EventWriter(path, SensorGeometry(w, h), attrs, compression=compression) as wr:
        if len(events):
            wr.write_events(events)
        wr.write_frames(frames)
    return path


#: BGR colours of the overlay (ON red, OFF blue, as ``nrtool emulate --preview``)
_ON = (0, 0, 255)
_OFF = (255, 0, 0)


def write_video(
    path: Path, frames: Any, presentations: list[Any], cfg: Any, scale: int = 4
) -> Path:
    """Write the camera view with the presented events overlaid (mp4v; temp name + rename).

    Each frame shows the newest event image presented at or before it (the SNN's view), ON red
    and OFF blue, over the dimmed frame, upscaled ``scale``× with nearest-neighbour.
    """
    import cv2

    n, h, w = frames.frames.shape[:3]
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.partial.mp4")
    size = (w * scale, h * scale)
    wr = cv2.VideoWriter(str(tmp), cv2.VideoWriter.fourcc(*"mp4v"), float(cfg.camera.rate_hz), size)
    if not wr.isOpened():
        msg = f"{path}: OpenCV cannot write an mp4v video here"
        raise WriterError(msg)
    try:
        pt = np.asarray([p.t_us for p in presentations], np.int64)
        for i in range(n):
            img = (frames.frames[i] // 2).astype(np.uint8)
            k = int(np.searchsorted(pt, frames.t[i], side="right")) - 1
            if k >= 0:
                ev = presentations[k].image
                img[ev > 0] = _ON
                img[ev < 0] = _OFF
            big = cv2.resize(img, size, interpolation=cv2.INTER_NEAREST)
            wr.write(big)
    except BaseException:
        wr.release()
        tmp.unlink(missing_ok=True)
        raise
    wr.release()
    from nrtool.io.video import check_written_video

    check_written_video(tmp, path, n)
    try:
        tmp.replace(path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        msg = f"{path}: cannot write the video: {err.strerror or err}"
        raise WriterError(msg) from err
    return path
