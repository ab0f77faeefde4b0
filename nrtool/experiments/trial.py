"""Replay one closed-loop trial of a scenario and write its artefacts.

``replay_trial`` resolves a :class:`~nrtool.experiments.scenarios.Scenario` into a trial, builds
the φ source named by ``feedback`` from :data:`FEEDBACKS`, runs :func:`nrtool.sim.loop.run_trial`
and writes into the output directory (each file under a temporary name, then renamed;
``metrics.json`` last, so its presence marks a finished trial):

* ``metrics.json`` — a :class:`~nrtool.core.documents.TrialDocument`: the §10 trial metrics,
  the per-stage compute times (mean per call, total and share, like the paper's
  computation-times table), scenario, seed, parameter set and both configs, the baseline's
  metrics and the ratios T/T_base, l_Y/l_base when a baseline is known;
* ``trajectory.h5`` — every per-tick array of the :class:`~nrtool.core.trajectory.Trajectory`
  (:mod:`nrtool.io.trajectory_h5`) and, for perception feedbacks, one row per perception
  iteration under ``/perception`` (:data:`~nrtool.experiments.trial_stats.PERCEPTION_FIELDS`);
* ``recording.h5`` — the rendered camera frames and the emulated events of the presented event
  images (:func:`nrtool.experiments.trial_files.write_recording`); only for perception
  feedbacks, or for the baseline with ``record_frames``;
* ``trajectory.png`` — a 3D plot of the EE path, the pre-planned reference, the obstacle and the
  baseline path when one is known (:func:`nrtool.reporting.trial_plots.plot_trajectory`);
* ``camera_events.mp4`` (``video=True``) — the camera view with the events overlaid.

Feedback factories (``FEEDBACKS``) take ``(seed, options)`` and return a
:class:`~nrtool.plan.protocols.Feedback`. ``none`` (the baseline) is built in; ``snn``,
``raw-events`` and ``random-events`` live in :mod:`nrtool.experiments.feedback`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from nrtool.core.documents import METRICS, BaselineRef, TrialDocument
from nrtool.core.registry import Registry
from nrtool.core.trajectory import Trajectory
from nrtool.errors import ReaderError
from nrtool.experiments.feedback import Presentation
from nrtool.experiments.params import ResolvedParams, resolve_params
from nrtool.experiments.scenarios import Scenario, with_obstacles_away
from nrtool.experiments.trial_files import check_output_dir, write_recording
from nrtool.experiments.trial_stats import (
    baseline_ratios,
    compute_table,
    perception_call_stats,
    perception_means,
    perception_table,
)
from nrtool.io.trajectory_h5 import read_trajectory_h5, write_trajectory_h5
from nrtool.metrics.trajectory import trial_metrics
from nrtool.plan.dmp import Dmp
from nrtool.plan.protocols import Feedback, ZeroFeedback
from nrtool.reporting.trial_plots import plot_trajectory, write_trial_video
from nrtool.sim.loop import LoopConfig, TrialResult, TrialSpec, run_trial

__all__ = [
    "FEEDBACKS",
    "TrialSetup",
    "build_trial",
    "replay_trial",
    "run_setup",
    "trial_document",
]

FeedbackFactory = Callable[[int, Mapping[str, Any]], Feedback]
FEEDBACKS: Registry[FeedbackFactory] = Registry("feedback mode", group="nrtool.feedbacks")
FEEDBACKS.add("none", lambda seed, options: ZeroFeedback())
FEEDBACKS.register_lazy("snn", "nrtool.experiments.feedback:snn_feedback")
FEEDBACKS.register_lazy("raw-events", "nrtool.experiments.feedback:raw_events_feedback")
FEEDBACKS.register_lazy("random-events", "nrtool.experiments.feedback:random_events_feedback")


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


@dataclass(frozen=True, slots=True)
class TrialSetup:
    """Everything one closed-loop trial needs, built by :func:`build_trial`.

    Attributes:
        scenario: the scenario (obstacles moved away when ``obstacles_away``).
        spec: its trial spec.
        loop: the loop configuration to run it with.
        feedback: the φ source (a fresh one: call :func:`run_setup` once per setup).
        feedback_name: the name it was built from (``none``, ``snn`` …).
        resolved: the resolved parameter set (loop and feedback configs, set name).
        seed: the trial's root seed.
    """

    scenario: Scenario
    spec: TrialSpec
    loop: LoopConfig
    feedback: Feedback
    feedback_name: str
    resolved: ResolvedParams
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
    resolved = resolve_params(params, overrides, method=method)
    name = feedback.strip().lower()
    opts: dict[str, Any] = dict(feedback_options or {})
    if name in _BUILTIN_PERCEPTION:
        opts = {"config": resolved.feedback, "record": record}
    fb = FEEDBACKS.get(feedback)(seed, opts)
    spec = scenario.trial_spec(motion=resolved.loop.motion)
    if obstacles_away:
        spec = with_obstacles_away(spec)
    return TrialSetup(scenario, spec, resolved.loop, fb, feedback, resolved, seed)


def run_setup(
    setup: TrialSetup,
    asset_dir: Path | None = None,
    *,
    on_progress: Callable[[float, float], None] | None = None,
    **loop_updates: Any,
) -> TrialResult:
    """Run a built trial (:func:`nrtool.sim.loop.run_trial`); ``loop_updates`` patch the loop.

    ``on_progress(simulated s, timeout s)`` is passed on to :func:`~nrtool.sim.loop.run_trial`.
    """
    cfg = setup.loop.model_copy(update=loop_updates) if loop_updates else setup.loop
    return run_trial(
        setup.spec, cfg, setup.feedback, seed=setup.seed, asset_dir=asset_dir,
        on_progress=on_progress,
    )  # fmt: skip


def _as_baseline(
    on_progress: Callable[[str, float, float], None],
) -> Callable[[str, float, float], None]:
    """The baseline's progress reported as phase ``"baseline"`` (it runs as a nested trial)."""
    return lambda _phase, t, m: on_progress("baseline", t, m)


def trial_document(
    setup: TrialSetup,
    result: TrialResult,
    traj: Trajectory,
    *,
    baseline: BaselineRef | None = None,
    recording: str | None = None,
    video: str | None = None,
) -> TrialDocument:
    """The ``metrics.json`` of a finished trial: the one place a :class:`TrialDocument` is built.

    Args:
        setup: what was run.
        result: what :func:`run_setup` returned.
        traj: the trajectory with the run's metadata (as written to ``trajectory.h5``).
        baseline: the baseline compared with, or None.
        recording: ``recording.h5`` when written.
        video: ``camera_events.mp4`` when written.
    """
    cfg = setup.loop
    metrics: dict[str, Any] = trial_metrics(traj, delta_g=cfg.motion.delta_g)
    fields: dict[str, Any] = {
        "scenario": setup.scenario.model_dump(mode="json"),
        "feedback": setup.feedback_name,
        "seed": setup.seed,
        "compute_times": compute_table(result.timings_s, result.calls),
        "wall_s": result.wall_s,
        "trajectory_sha256": traj.digest(),
        "settings": cfg.model_dump(mode="json"),
        "params": setup.resolved.source,
        "meta": dict(traj.meta),
    }
    if setup.perceptive:
        info = result.feedback_info
        metrics.update(perception_means(perception_table(info)))
        fields["perception_times"] = perception_call_stats(info)
        fields["feedback_config"] = setup.resolved.feedback.model_dump(mode="json")
        fields["perception_calls"] = len(info)
        fields["presentations"] = int(sum(r.get("presented", 0.0) for r in info))
    if baseline is not None:
        fields["baseline"] = baseline
        fields["vs_baseline"] = baseline_ratios(metrics, baseline.metrics)
    if recording is not None:
        fields["recording"] = recording
    if video is not None:
        fields["video"] = video
    return TrialDocument(metrics=metrics, **fields)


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
    on_progress: Callable[[str, float, float], None] | None = None,
) -> TrialDocument:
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
        on_progress: called as ``(phase, simulated s, timeout s)`` while the trials run;
            ``phase`` is ``"trial"`` or ``"baseline"``.

    Returns:
        The content of ``metrics.json``.

    Raises:
        ConfigError: bad parameter set or override.
        WriterError: ``out_dir`` holds a finished trial and ``force`` is False.
    """
    setup = build_trial(
        scenario, feedback, params, seed, overrides=overrides, method=method,
        feedback_options=feedback_options, record=record or video, obstacles_away=obstacles_away,
    )  # fmt: skip
    check_output_dir(out_dir, force)
    base_traj = _load_baseline(baseline) if baseline is not None else None
    resolved = setup.resolved
    cfg = setup.loop
    perceptive = setup.perceptive
    want_frames = (record and perceptive) or video
    result = run_setup(
        setup, asset_dir, record_frames=cfg.record_frames or want_frames, render_all_ticks=video,
        on_progress=None if on_progress is None else partial(on_progress, "trial"),
    )  # fmt: skip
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
    base_ref = None
    if run_baseline:
        bdoc = replay_trial(
            scenario, out_dir / "baseline", feedback="none", seed=seed, overrides=overrides,
            params=params, asset_dir=asset_dir, plot=False, record=False, force=True,
            on_progress=None if on_progress is None else _as_baseline(on_progress),
        )  # fmt: skip
        base_traj = read_trajectory_h5(out_dir / "baseline" / "trajectory.h5")
        base_ref = BaselineRef(source="baseline/", metrics=bdoc.metrics)
    elif base_traj is not None:
        base_ref = BaselineRef(
            source=str(baseline), metrics=trial_metrics(base_traj, delta_g=cfg.motion.delta_g)
        )
    info = result.feedback_info
    write_trajectory_h5(
        out_dir / "trajectory.h5", traj, perception_table(info) if perceptive else None
    )
    presentations: list[Presentation] = list(getattr(setup.feedback, "presentations", []) or [])
    recording = video_name = None
    if result.frames is not None and (record and (perceptive or cfg.record_frames)):
        write_recording(
            out_dir / "recording.h5", result.frames, presentations, scenario, seed, resolved,
            compression=compression, renderer=str(traj.meta.get("renderer", "tiny")),
        )  # fmt: skip
        recording = "recording.h5"
    if video and result.frames is not None:
        write_trial_video(
            out_dir / "camera_events.mp4", result.frames, [p.image for p in presentations],
            np.asarray([p.t_us for p in presentations], np.int64), cfg.camera.rate_hz,
        )  # fmt: skip
        video_name = "camera_events.mp4"
    if plot:
        ref = None
        if setup.spec.variant == "path":
            ref = Dmp(traj.start, traj.goal, cfg.motion.dmp).rollout_reference()
        plot_trajectory(out_dir / "trajectory.png", traj, ref, base_traj)
    doc = trial_document(
        setup, result, traj, baseline=base_ref, recording=recording, video=video_name
    )
    doc.write(out_dir / METRICS)
    return doc
