"""The recipe runner: run-directory layout, resume, force, determinism, failures, engines."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nrtool.errors import MissingDependencyError, RecipeError
from nrtool.experiments import parallel
from nrtool.experiments.recipe import load_recipe
from nrtool.experiments.run_task import RunOutcome, is_finished
from nrtool.experiments.runner import plan_recipe, run_recipe

REPO = Path(__file__).resolve().parents[3]
CLIP = REPO / "datasets" / "synthetic" / "looming_box.mp4"
REC = REPO / "datasets" / "synthetic" / "trial_s1_snn" / "recording.h5"


def emulate_recipe(tmp_path: Path, thetas: str = "[20, 28, 36, 45]", keep: str = "false") -> Path:
    p = tmp_path / "emu.toml"
    p.write_text(
        'name = "emu"\nkind = "emulate"\n[set]\nmethod = "m1"\n'
        f'[emulation]\ninput = "{CLIP}"\nstop_s = 0.5\nkeep_events = {keep}\n'
        f'[sweep]\n"emulate.theta" = {thetas}\n'
    )
    return p


class InterruptError(Exception):
    pass


def test_layout_manifest_and_metrics(tmp_path: Path) -> None:
    rec = load_recipe(emulate_recipe(tmp_path))
    res = run_recipe(rec, root=tmp_path / "runs")
    plan = res.plan
    assert plan.out_dir == tmp_path / "runs" / "emu" / plan.recipe_hash
    assert res.counts == {"done": 4, "skipped": 0, "failed": 0}
    top = json.loads((plan.out_dir / "manifest.json").read_text())
    assert top["scope"] == "recipe"
    assert top["status"] == "finished"
    assert top["counts"]["done"] == 4
    assert top["runs"] == [s.dirname for s in plan.runs]
    for spec in plan.runs:
        d = plan.run_dir(spec)
        assert d.name.startswith("theta-")
        man = json.loads((d / "manifest.json").read_text())
        assert man["scope"] == "run"
        assert man["status"] == "finished"
        assert man["inputs"] == {str(CLIP.resolve()): spec.inputs[str(CLIP.resolve())]}
        assert len(next(iter(man["inputs"].values()))) == 64
        assert man["packages"]["numpy"]
        # timings trace to their machine (issue 10 §1): CPU model, cores, architecture
        assert man["machine"]["cores"] >= 1 and man["machine"]["arch"]
        assert man["machine"]["usable_cores"] <= man["machine"]["cores"]
        assert {"numpy", "torch", "pybullet", "numba", "opencv-python-headless"} <= set(
            man["packages"]
        )
        assert man["params"]["axes"]["emulate.theta"] == spec.axes["emulate.theta"]
        assert man["stage_wall_s"]["emulate"] >= 0
        doc = json.loads((d / "metrics.json").read_text())
        assert doc["metrics"]["n_events"] > 0
        assert not (d / "events.h5").exists()  # keep_events = false
        assert "finished" in (d / "log.txt").read_text()
        assert not list(d.glob(".*.tmp"))
    counts = [o.summary["n_events"] for o in res.outcomes]
    assert counts == sorted(counts, reverse=True)  # higher θ, fewer events


def test_resume_after_interrupt_and_never_recompute(tmp_path: Path) -> None:
    rec = load_recipe(emulate_recipe(tmp_path))
    seen: list[RunOutcome] = []

    def stop_after_two(o: RunOutcome) -> None:
        seen.append(o)
        if len(seen) == 2:
            raise InterruptError

    with pytest.raises(InterruptError):
        run_recipe(rec, root=tmp_path, on_run=stop_after_two)
    plan = plan_recipe(rec, root=tmp_path)
    assert plan.finished() == [True, True, False, False]
    top = json.loads((plan.out_dir / "manifest.json").read_text())
    assert top["status"] == "failed"
    assert top["counts"]["pending"] == 2
    mtimes = {
        s.run_id: (plan.run_dir(s) / "metrics.json").stat().st_mtime_ns for s in plan.runs[:2]
    }
    res = run_recipe(rec, root=tmp_path)
    assert [o.status for o in res.outcomes] == ["skipped", "skipped", "done", "done"]
    for s in plan.runs[:2]:
        assert (plan.run_dir(s) / "metrics.json").stat().st_mtime_ns == mtimes[s.run_id]
    again = run_recipe(rec, root=tmp_path)
    assert [o.status for o in again.outcomes] == ["skipped"] * 4
    assert again.outcomes[0].summary == res.outcomes[0].summary
    forced = run_recipe(rec, root=tmp_path, force=True)
    assert [o.status for o in forced.outcomes] == ["done"] * 4


def test_partial_run_is_redone(tmp_path: Path) -> None:
    rec = load_recipe(emulate_recipe(tmp_path, "[28]", keep="true"))
    plan = plan_recipe(rec, root=tmp_path)
    d = plan.run_dir(plan.runs[0])
    run_recipe(rec, root=tmp_path)
    # as if the run had been killed half-way: no marker, a truncated output, a temp file
    (d / "metrics.json").unlink()
    (d / "events.h5").write_bytes(b"half-written")
    (d / ".metrics.json.123.tmp").write_text("{")
    assert not is_finished(d)
    res = run_recipe(rec, root=tmp_path)
    assert [o.status for o in res.outcomes] == ["done"]
    assert is_finished(d)
    assert not (d / ".metrics.json.123.tmp").exists()
    assert (d / "events.h5").stat().st_size > 1000


def test_same_recipe_same_metrics(tmp_path: Path) -> None:
    rec = load_recipe(emulate_recipe(tmp_path, "[28]"))
    a = run_recipe(rec, out_dir=tmp_path / "a")
    b = run_recipe(rec, out_dir=tmp_path / "b")
    da = json.loads(Path(a.outcomes[0].run_dir, "metrics.json").read_text())
    db = json.loads(Path(b.outcomes[0].run_dir, "metrics.json").read_text())
    assert da["metrics"] == db["metrics"]
    assert Path(a.outcomes[0].run_dir).name == Path(b.outcomes[0].run_dir).name


def test_refuses_a_directory_of_another_recipe(tmp_path: Path) -> None:
    run_recipe(load_recipe(emulate_recipe(tmp_path, "[28]")), out_dir=tmp_path / "out")
    other = load_recipe(emulate_recipe(tmp_path, "[30]"))
    with pytest.raises(RecipeError, match="holds the runs of another recipe"):
        run_recipe(other, out_dir=tmp_path / "out")
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "notes.txt").write_text("mine")
    with pytest.raises(RecipeError, match="is not empty"):
        run_recipe(other, out_dir=tmp_path / "user")
    assert (tmp_path / "user" / "notes.txt").read_text() == "mine"


def test_failed_run_is_recorded_and_others_go_on(tmp_path: Path) -> None:
    bad = tmp_path / "not_a_video.mp4"
    bad.write_bytes(b"\x00" * 64)
    p = tmp_path / "f.toml"
    p.write_text(
        'name = "f"\nkind = "emulate"\n[emulation]\ninput = "x"\n'
        f'[sweep]\ninput = ["{bad}", "{CLIP}"]\n'
    )
    res = run_recipe(load_recipe(p), root=tmp_path)
    st = [o.status for o in res.outcomes]
    assert st == ["failed", "done"]
    d = Path(res.outcomes[0].run_dir)
    assert not is_finished(d)
    man = json.loads((d / "manifest.json").read_text())
    assert man["status"] == "failed" and man["error"]
    assert "Traceback" in (d / "log.txt").read_text()


def test_snn_kind_decoder_ablation(tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text(
        'name = "s"\nkind = "snn"\nparams = "tuned_task1"\n'
        f'[offline]\ninput = "{REC}"\n'
        '[sweep]\n"decode.decoder" = ["fst", "raw-events", "random-events"]\n'
    )
    rec = load_recipe(p)
    res = run_recipe(rec, root=tmp_path)
    assert res.counts["done"] == 3
    docs = [json.loads(Path(o.run_dir, "metrics.json").read_text()) for o in res.outcomes]
    assert [d["decoder"] for d in docs] == ["fst", "raw-events", "random-events"]
    assert all(d["mode"] == "frames" for d in docs)
    n = {d["metrics"]["presentations"] for d in docs}
    assert len(n) == 1 and n.pop() > 0
    assert (Path(res.outcomes[0].run_dir) / "steps.npz").exists()
    # raw and random events decode the same number of input events: same input pixel counts
    assert docs[1]["metrics"]["active_pixels_mean"] == docs[2]["metrics"]["active_pixels_mean"]
    again = run_recipe(rec, out_dir=tmp_path / "again")
    docs2 = [json.loads(Path(o.run_dir, "metrics.json").read_text()) for o in again.outcomes]
    strip = ("snn_ms_median",)
    for a, b in zip(docs, docs2, strict=True):
        ma = {k: v for k, v in a["metrics"].items() if k not in strip}
        mb = {k: v for k, v in b["metrics"].items() if k not in strip}
        assert ma == mb


def test_ray_engine_without_the_extra(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(parallel, "ray_available", lambda: False)
    with pytest.raises(MissingDependencyError, match=r"pip install 'nrtool\[distributed\]'"):
        run_recipe(load_recipe(emulate_recipe(tmp_path, "[28]")), root=tmp_path, engine="ray")
    assert not (tmp_path / "emu").exists()


@pytest.mark.slow
def test_process_pool_gives_the_same_results(tmp_path: Path) -> None:
    rec = load_recipe(emulate_recipe(tmp_path, "[20, 36]"))
    a = run_recipe(rec, out_dir=tmp_path / "a", jobs=1)
    b = run_recipe(rec, out_dir=tmp_path / "b", jobs=2)
    for oa, ob in zip(a.outcomes, b.outcomes, strict=True):
        assert oa.summary == ob.summary
        assert Path(oa.run_dir).name == Path(ob.run_dir).name
