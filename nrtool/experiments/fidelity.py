"""The fidelity protocol: success, T and l_Y per scenario, with SNN feedback and the baseline.

``python -m nrtool.experiments.fidelity --params tuned_task1 --trials 20 --scenarios 12-16
--baseline-trials 3 --workers 2 -o reports/fidelity.json`` runs, for every scenario, ``trials``
closed-loop trials with the ``snn`` feedback (seeds 0 … trials−1) and ``baseline-trials``
trials without feedback, in a process pool, and writes one JSON document with the per-trial
metrics and a per-scenario summary (success rate with its Wilson 95 % interval, mean
N_collisions, T, l_Y, d_G, timeouts, and the ratios T/T_base and l_Y/l_base), plus a Markdown
table next to it. Trials are independent and deterministic given (scenario, parameters, seed).

``--background`` instead measures, per scenario, the SNN input with the obstacles in place and
moved away (:func:`background_check`): how much of what the decoder sees is background.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

__all__ = [
    "PAPER_TESTING",
    "background_check",
    "main",
    "plot_protocol",
    "run_protocol",
    "summarize",
    "trial_row",
]


#: The paper's testing-phase results (its table "Quantitative results of the testing phase
#: runs"): success S [%], N_collisions, d_G [m], l_Y [m], T [s] per scenario.
PAPER_TESTING: dict[str, tuple[float, float, float, float, float]] = {
    "12": (95.0, 0.625, 0.026, 0.965, 12.200),
    "13": (95.0, 0.175, 0.027, 1.008, 12.875),
    "14": (95.0, 0.125, 0.027, 0.995, 12.997),
    "15": (90.0, 0.225, 0.027, 0.936, 12.297),
    "16": (87.5, 0.450, 0.027, 0.926, 12.260),
    "17": (42.5, 1.175, 0.027, 0.665, 9.524),
    "18": (32.5, 1.650, 0.027, 0.655, 9.590),
    "19": (77.5, 0.425, 0.076, 1.061, 14.546),
    "20": (85.0, 0.250, 0.028, 1.157, 14.734),
    "21": (67.5, 1.500, 0.027, 0.713, 10.063),
    "22": (70.0, 3.400, 0.028, 1.034, 13.924),
    "23": (57.5, 3.825, 0.028, 1.010, 13.670),
    "24": (82.5, 1.450, 0.028, 1.317, 16.500),
    "25": (85.0, 1.725, 0.028, 1.247, 15.690),
    "26": (77.5, 1.775, 0.029, 1.154, 14.674),
    "27": (95.0, 0.250, 0.016, 0.901, 17.547),
    "28": (0.0, 2.375, 0.027, 0.421, 7.780),
    "29": (47.5, 1.875, 0.028, 0.359, 6.865),
    "30": (95.0, 0.200, 0.008, 0.420, 10.320),
    "31": (92.5, 0.425, 0.007, 0.433, 10.179),
}


def trial_row(job: tuple[str, str, int, str | None, tuple[str, ...]]) -> dict[str, Any]:
    """Run one trial ``(scenario, feedback, seed, params, overrides)``; return its metrics."""
    sid, feedback, seed, params, overrides = job
    from nrtool.experiments.params import resolve_params
    from nrtool.experiments.scenarios import get_scenario
    from nrtool.experiments.trial import FEEDBACKS
    from nrtool.metrics.trajectory import trial_metrics
    from nrtool.sim.loop import run_trial

    res = resolve_params(params, overrides)
    opts: dict[str, Any] = {"config": res.feedback} if feedback != "none" else {}
    fb = FEEDBACKS.get(feedback)(seed, opts)
    r = run_trial(get_scenario(sid).trial_spec(), res.loop, fb, seed=seed)
    m = trial_metrics(r.trajectory, delta_g=res.loop.motion.delta_g)
    keep = ("S", "N_collisions", "T", "l_Y", "d_G", "reason", "speed_mean")
    return {"scenario": sid, "feedback": feedback, "seed": seed, "wall_s": r.wall_s,
            **{k: m[k] for k in keep}}  # fmt: skip


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Aggregate trial rows per (scenario, feedback)."""
    from nrtool.metrics.stats import wilson_interval

    out: dict[str, Any] = {}
    keys = sorted({(r["scenario"], r["feedback"]) for r in rows}, key=lambda k: (int(k[0]), k[1]))
    for sid, fb in keys:
        rs = [r for r in rows if r["scenario"] == sid and r["feedback"] == fb]
        n = len(rs)
        k = sum(int(r["S"]) for r in rs)
        lo, hi = wilson_interval(k, n)
        out.setdefault(sid, {})[fb] = {
            "n": n,
            "success": k / n,
            "success_ci95": [lo, hi],
            "N_collisions": statistics.mean(r["N_collisions"] for r in rs),
            "T": statistics.mean(r["T"] for r in rs),
            "l_Y": statistics.mean(r["l_Y"] for r in rs),
            "d_G": statistics.mean(r["d_G"] for r in rs),
            "timeouts": sum(r["reason"] == "timeout" for r in rs),
            "wall_s": statistics.mean(r["wall_s"] for r in rs),
        }
    for d in out.values():
        if "snn" in d and "none" in d:
            d["T_ratio"] = d["snn"]["T"] / d["none"]["T"]
            d["l_Y_ratio"] = d["snn"]["l_Y"] / d["none"]["l_Y"]
    return out


def run_protocol(
    scenarios: Sequence[str],
    *,
    trials: int,
    baseline_trials: int,
    params: str | None,
    overrides: tuple[str, ...] = (),
    workers: int = 2,
) -> dict[str, Any]:
    """Run the protocol (module docstring) and return rows, summary and settings."""
    jobs = [(s, "snn", k, params, overrides) for s in scenarios for k in range(trials)]
    jobs += [(s, "none", k, params, overrides) for s in scenarios for k in range(baseline_trials)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as ex:
        rows = list(ex.map(trial_row, jobs))
    return {
        "params": params or "default",
        "overrides": list(overrides),
        "trials": trials,
        "baseline_trials": baseline_trials,
        "workers": workers,
        "wall_s": time.perf_counter() - t0,
        "summary": summarize(rows),
        "rows": rows,
    }


def background_check(
    scenarios: Sequence[str], params: str | None, *, seed: int = 0, t_max_s: float = 2.0
) -> list[dict[str, Any]]:
    """SNN input from the obstacle versus from the background alone (``--background``).

    Runs each scenario's first ``t_max_s`` along the (practically) unperturbed path — the
    decoder gain C_δ is set to 1e-4, so φ is ≈ 0 — once as defined and once with every obstacle
    (and its scripted path) moved 3 m away, and returns per run the mean SNN input pixels and
    FST obstacle points per presentation. A parameter set that suppresses the background gives
    ≈ 0 without the obstacle.
    """
    from nrtool.experiments.params import resolve_params
    from nrtool.experiments.scenarios import get_scenario
    from nrtool.experiments.trial import FEEDBACKS
    from nrtool.sim.loop import run_trial

    out: list[dict[str, Any]] = []
    res = resolve_params(params, ("decode.pf.c_delta=0.0001", f"motion.timeout_s={t_max_s}"))
    for sid in scenarios:
        row: dict[str, Any] = {"scenario": sid, "params": params or "default", "seed": seed}
        for label, moved in (("obstacle", False), ("background", True)):
            spec = get_scenario(sid).trial_spec()
            if moved:
                obs = tuple(_shifted(o, 3.0) for o in spec.scene.obstacles)
                spec = spec.model_copy(
                    update={"scene": spec.scene.model_copy(update={"obstacles": obs})}
                )
            fb = FEEDBACKS.get("snn")(seed, {"config": res.feedback})
            r = run_trial(spec, res.loop, fb, seed=seed)
            info = [i for i in r.feedback_info if "n_input_pixels" in i]
            row[f"{label}_input_pixels"] = statistics.mean(i["n_input_pixels"] for i in info)
            row[f"{label}_obstacle_points"] = statistics.mean(i["n_obstacle_points"] for i in info)
        out.append(row)
    return out


def plot_protocol(docs: Sequence[dict[str, Any]], path: Path) -> None:
    """Write the success-per-scenario figure of one or more protocol documents (PNG).

    Later documents win where they repeat a scenario; the paper's testing rates
    (:data:`PAPER_TESTING`) are drawn where known.
    """
    from nrtool.reporting.plots import fidelity_figure, save_figure

    summary: dict[str, Any] = {}
    for d in docs:
        summary.update(d["summary"])
    params = ", ".join(dict.fromkeys(str(d["params"]) for d in docs))
    paper = {k: v[0] for k, v in PAPER_TESTING.items()}
    fig = fidelity_figure(summary, paper, title=f"closed-loop success, parameter set {params}")
    tmp = path.with_name(f".{path.name}.tmp")
    save_figure(fig, tmp)
    tmp.replace(path)


def _shifted(ob: Any, d: float) -> Any:
    """An obstacle spec moved ``d`` metres in +x and +y, with its scripted path."""

    def move(p: tuple[float, float, float]) -> tuple[float, float, float]:
        return (p[0] + d, p[1] + d, p[2])

    upd: dict[str, Any] = {"position": move(ob.position)}
    if ob.motion is not None:
        upd["motion"] = ob.motion.model_copy(update={"end": move(ob.motion.end)})
    return ob.model_copy(update=upd)


def _ids(text: str) -> list[str]:
    out: list[str] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(str(i) for i in range(int(a), int(b) + 1)) if b else out.append(a.strip())
    return out


def markdown(doc: dict[str, Any]) -> str:
    """The per-scenario table of a protocol document."""
    lines = [
        f"parameter set `{doc['params']}` {' '.join(doc['overrides'])}; "
        f"{doc['trials']} SNN trials and {doc['baseline_trials']} baseline trials per scenario",
        "",
        "| scenario | S (SNN) | 95 % CI | N_coll | T [s] | l_Y [m] | d_G [m] | timeouts | "
        "S (base) | N_coll (base) | T/T_base | l_Y/l_base | S (paper) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for sid, d in doc["summary"].items():
        s = d.get("snn")
        b = d.get("none")
        if s is None:
            continue
        base = (
            f"{100 * b['success']:.0f} % ({b['n']}) | {b['N_collisions']:.2f} | "
            if b
            else "- | - | "
        )
        lines.append(
            f"| {sid} | {100 * s['success']:.0f} % ({s['n']}) | "
            f"{100 * s['success_ci95'][0]:.0f}–{100 * s['success_ci95'][1]:.0f} % | "
            f"{s['N_collisions']:.2f} | {s['T']:.2f} | {s['l_Y']:.3f} | {s['d_G']:.3f} | "
            f"{s['timeouts']} | "
            + base
            + (f"{d['T_ratio']:.2f} | {d['l_Y_ratio']:.2f} |" if "T_ratio" in d else "- | - |")
            + (f" {PAPER_TESTING[sid][0]:.1f} % |" if sid in PAPER_TESTING else " - |")
        )  # fmt: skip
    return "\n".join(lines) + "\n"


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    tmp.replace(path)


def main(argv: Sequence[str] | None = None) -> None:
    """Command-line entry (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", default=None)
    ap.add_argument("--set", action="append", default=[], dest="overrides")
    ap.add_argument("--scenarios", default="12-16")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--baseline-trials", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--background", action="store_true",
        help="only measure SNN input with and without the obstacles (background_check)",
    )  # fmt: skip
    ap.add_argument("--plot", type=Path, default=None, help="also write the success figure (PNG)")
    ap.add_argument(
        "--replot", type=Path, nargs="+", default=None,
        help="only draw the success figure of existing protocol JSONs into -o (PNG)",
    )  # fmt: skip
    ap.add_argument("-o", "--output", type=Path, required=True)
    a = ap.parse_args(argv)
    if a.replot:
        plot_protocol([json.loads(p.read_text()) for p in a.replot], a.output)
        return
    if a.background:
        rows = background_check(_ids(a.scenarios), a.params)
        _write_json(a.output, {"params": a.params or "default", "rows": rows})
        for r in rows:
            print(
                f"{r['scenario']}: obstacle {r['obstacle_input_pixels']:.0f} px "
                f"{r['obstacle_obstacle_points']:.1f} pts | background only "
                f"{r['background_input_pixels']:.0f} px {r['background_obstacle_points']:.1f} pts"
            )
        return
    doc = run_protocol(
        _ids(a.scenarios), trials=a.trials, baseline_trials=a.baseline_trials,
        params=a.params, overrides=tuple(a.overrides), workers=a.workers,
    )  # fmt: skip
    _write_json(a.output, doc)
    md = a.output.with_suffix(".md")
    md.write_text(markdown(doc))
    if a.plot is not None:
        plot_protocol([doc], a.plot)
    print(markdown(doc))


if __name__ == "__main__":
    main()
