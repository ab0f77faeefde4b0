"""Recipe kinds ``compare`` (emulators vs real events) and ``methods`` (appendix F figures).

Validation (unknown options, missing inputs, bad stage parameters), expansion, runs into a
temporary directory on small inputs, the exact ``metrics.json`` keys, the figures, determinism,
resuming, and the stability of the older kinds' hashes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nrtool.errors import RecipeError
from nrtool.experiments import methods_offline as mo
from nrtool.experiments.recipe import (
    COMPARE_METHODS,
    apply_recipe_overrides,
    expand_recipe,
    load_recipe,
    recipe_hash,
    validate_recipe,
)
from nrtool.experiments.runner import run_recipe

REPO = Path(__file__).resolve().parents[3]
REC = REPO / "datasets" / "synthetic" / "trial_s1_snn" / "recording.h5"
CLIP = REPO / "datasets" / "synthetic" / "looming_box.mp4"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

COMPARE_METRIC_FIELDS = (
    "corr", "iou", "precision", "recall", "polarity_agreement", "count_ratio", "n_events", "theta",
)  # fmt: skip
METHODS_METRIC_FIELDS = (
    "events_mean", "input_pixels_mean", "output_spikes_mean", "obstacle_points_mean",
)  # fmt: skip


def write(tmp_path: Path, text: str, name: str = "r.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _stable(doc: dict[str, Any]) -> dict[str, Any]:
    """metrics.json without the wall times."""
    return {k: v for k, v in doc.items() if k not in ("wall_s", "compute_times")}


def _is_png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == PNG_MAGIC


# ------------------------------------------------------------------- older kinds: hashes
def test_paper_testing_recipe_keeps_its_hash_and_run_ids() -> None:
    rec = load_recipe(REPO / "recipes" / "paper" / "testing.toml")
    assert recipe_hash(rec) == "b9e93c237950a46e"
    runs = expand_recipe(rec, validate=False)
    assert runs[0].dirname == "variant-baseline_scenario-12_seed-0--4b3b9af856be"
    assert len(runs) == 1400


def test_canonical_form_of_older_kinds_has_no_new_tables(tmp_path: Path) -> None:
    from nrtool.experiments.recipe import canonical_recipe

    p = write(tmp_path, f'name = "e"\nkind = "emulate"\n[emulation]\ninput = "{CLIP}"\n')
    d = canonical_recipe(load_recipe(p))
    assert "compare" not in d
    assert "methods" not in d
    assert "emulation" in d


# ------------------------------------------------------------------ synthetic recording
@pytest.fixture(scope="module")
def bar_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Frames of a moving bar and, as its 'real' events, M1's events of the same frames."""
    from nrtool.core import EventArray
    from nrtool.emulate import emulate_events
    from nrtool.io.hdf5 import Hdf5EventWriter
    from nrtool.synthetic import moving_bar

    fs = moving_bar(64, 48, 7, bar_width=8, speed_px=3)
    ev = EventArray.concat(list(emulate_events(fs, "m1", None, np.random.default_rng(0))))
    path = tmp_path_factory.mktemp("bar") / "bar.h5"
    with Hdf5EventWriter(path, fs.geometry, {"source": "test"}) as wr:
        wr.write_events(ev)
        wr.write_frames(fs)
    return path


def compare_recipe(tmp_path: Path, inp: Path, extra: str = "", name: str = "cmp.toml") -> Path:
    return write(
        tmp_path,
        f'name = "cmp"\nkind = "compare"\n{extra}\n[compare]\ninput = "{inp}"\n'
        'methods = ["m1", "m4"]\n[sweep]\ncalibrate = ["none", "rate"]\n',
        name,
    )


# --------------------------------------------------------------------- compare: validate
def test_compare_unknown_option_names_file_and_key(tmp_path: Path, bar_recording: Path) -> None:
    p = write(
        tmp_path, f'name = "c"\nkind = "compare"\n[compare]\ninput = "{bar_recording}"\npooll = 2\n'
    )
    with pytest.raises(RecipeError, match=r"compare\.pooll: unknown key") as ei:
        load_recipe(p)
    assert str(p) in str(ei.value)


def test_compare_missing_input(tmp_path: Path) -> None:
    p = write(tmp_path, 'name = "c"\nkind = "compare"\n[compare]\nmethods = ["m1"]\n')
    with pytest.raises(RecipeError, match=r"compare\.input: Field required"):
        load_recipe(p)
    p = write(tmp_path, 'name = "c"\nkind = "compare"\n', "b.toml")
    with pytest.raises(RecipeError, match=r"needs an \[compare\] table"):
        load_recipe(p)
    p = write(tmp_path, 'name = "c"\nkind = "compare"\n[compare]\ninput = "nope.h5"\n', "c.toml")
    with pytest.raises(RecipeError, match=r"input 'nope\.h5': .* does not exist") as ei:
        validate_recipe(load_recipe(p))
    assert str(p) in str(ei.value)


def test_compare_input_without_events_is_refused(tmp_path: Path) -> None:
    p = write(tmp_path, f'name = "c"\nkind = "compare"\n[compare]\ninput = "{CLIP}"\n')
    with pytest.raises(RecipeError, match=r"no event stream"):
        validate_recipe(load_recipe(p))


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ('calibrate = "fast"', r"calibrate: Input should be 'none', 'rate' or 'active'"),
        ('methods = ["m1", "m1"]', r"'m1' is listed twice"),
        ("methods = []", r"give at least one method"),
        ("start_s = 0.5\nstop_s = 0.2", r"stop_s \(0\.2 s\) must be after start_s"),
        ('size = "0x3"', r"size"),
        ("pool = 0", r"pool: Input should be greater than or equal to 1"),
    ],
)
def test_compare_bad_options(tmp_path: Path, bar_recording: Path, table: str, match: str) -> None:
    p = write(
        tmp_path, f'name = "c"\nkind = "compare"\n[compare]\ninput = "{bar_recording}"\n{table}\n'
    )
    with pytest.raises(RecipeError, match=match):
        load_recipe(p)


def test_compare_unknown_method_names_the_option(tmp_path: Path, bar_recording: Path) -> None:
    p = write(
        tmp_path,
        f'name = "c"\nkind = "compare"\n[compare]\ninput = "{bar_recording}"\n'
        'methods = ["m1", "m7"]\n',
    )
    with pytest.raises(RecipeError, match=r"\[compare\] methods: .*m7"):
        validate_recipe(load_recipe(p))


@pytest.mark.parametrize(
    ("key", "match"),
    [
        ('"m1.thet" = 3', r"\[set\]: m1\.thet: unknown key"),
        ("theta = 3", r"'theta': kind 'compare' takes METHOD\.FIELD"),
        ('"m9.theta" = 3', r"m9"),
        ('"m5.theta" = 2', r"M5 \(pyDVS\) needs theta >= 4"),
    ],
)
def test_compare_stage_parameters_are_validated(
    tmp_path: Path, bar_recording: Path, key: str, match: str
) -> None:
    p = compare_recipe(tmp_path, bar_recording, f"[set]\n{key}\n")
    with pytest.raises(RecipeError, match=match) as ei:
        validate_recipe(load_recipe(p))
    assert str(p) in str(ei.value)


def test_compare_expands_and_keys_of_other_methods_are_left_out(
    tmp_path: Path, bar_recording: Path
) -> None:
    p = compare_recipe(tmp_path, bar_recording, '[set]\n"m4.theta" = 0.3\n"m5.theta" = 20\n')
    runs = validate_recipe(load_recipe(p))
    assert [r.axes["calibrate"] for r in runs] == ["none", "rate"]
    assert [r.label for r in runs] == ["calibrate-none", "calibrate-rate"]
    # m5 is not compared: its key does not enter the run (nor its id)
    assert runs[0].overrides == ("m4.theta=0.3",)
    q = compare_recipe(tmp_path, bar_recording, '[set]\n"m4.theta" = 0.3\n', "q.toml")
    assert [r.run_id for r in validate_recipe(load_recipe(q))] == [r.run_id for r in runs]
    assert runs[0].options["methods"] == ["m1", "m4"]
    assert runs[0].options["input"] == str(bar_recording.resolve())


def test_default_compare_methods_match_compare_methods_cli() -> None:
    from nrtool.experiments.compare_core import DEFAULT_METHODS

    assert tuple(COMPARE_METHODS) == tuple(DEFAULT_METHODS)


def test_methods_option_shortcut_is_not_the_methods_table() -> None:
    data = {"name": "c", "kind": "compare", "compare": {"input": "x.h5"}}
    out = apply_recipe_overrides(data, ['methods=["m1", "dvs"]'])
    assert out["compare"]["methods"] == ["m1", "dvs"]
    assert "methods" not in {k for k in out if k != "compare"}
    data = {"name": "m", "kind": "methods", "methods": {"input": "x.h5"}}
    out = apply_recipe_overrides(data, ['methods=["m2"]', "methods.pairs=[1]"])
    assert out["methods"] == {"input": "x.h5", "methods": ["m2"], "pairs": [1]}


# -------------------------------------------------------------------------- compare: run
@pytest.fixture(scope="module")
def compare_run(tmp_path_factory: pytest.TempPathFactory, bar_recording: Path) -> Any:
    d = tmp_path_factory.mktemp("cmp")
    p = compare_recipe(d, bar_recording, '[set]\n"m4.theta" = 0.3\n')
    return run_recipe(load_recipe(p), out_dir=d / "out"), p


@pytest.mark.slow
def test_compare_run_writes_results_and_exact_metrics(compare_run: Any) -> None:
    res, _ = compare_run
    assert res.counts == {"done": 2, "skipped": 0, "failed": 0}
    for spec in res.plan.runs:
        d = res.plan.run_dir(spec)
        for name in ("summary.json", "per_interval.csv"):
            assert (d / name).is_file(), name
        for name in ("agreement.png", "event_counts.png", "pairwise.png", "examples.png"):
            assert _is_png(d / name), name
        text = (d / "metrics.json").read_text()
        assert "NaN" not in text
        doc = json.loads(text)
        assert set(doc) == {
            "kind", "input", "calibrate", "methods", "metrics", "compute_times", "wall_s",
        }  # fmt: skip
        assert doc["kind"] == "compare"
        assert doc["calibrate"] == spec.axes["calibrate"]
        assert doc["methods"] == ["m1", "m4"]
        expected = {f"{m}.{f}" for m in ("m1", "m4") for f in COMPARE_METRIC_FIELDS}
        assert set(doc["metrics"]) == expected | {"real.n_events", "n_intervals"}
        assert set(doc["compute_times"]) == {"compare"}
        assert set(doc["compute_times"]["compare"]) == {"total_s", "calls", "mean_s"}
        assert isinstance(doc["wall_s"], float)
        m = doc["metrics"]
        # the reference is M1's own events: M1 at its default θ agrees exactly
        assert m["n_intervals"] == 6
        assert m["real.n_events"] == m["m1.n_events"] > 0
        for key in ("m1.iou", "m1.precision", "m1.recall", "m1.polarity_agreement"):
            assert m[key] == 1.0, key
        assert m["m1.corr"] == pytest.approx(1.0)
        assert m["m1.count_ratio"] == 1.0
        summary = json.loads((d / "summary.json").read_text())
        assert summary["methods"]["m1"]["totals"]["n_events"] == m["m1.n_events"]
    none, rate = (
        json.loads((res.plan.run_dir(s) / "metrics.json").read_text()) for s in res.plan.runs
    )
    assert none["metrics"]["m4.theta"] == pytest.approx(0.3)  # the [set] value
    assert none["metrics"]["m1.theta"] == 28.0  # M1's default
    # calibrated: θ searched so that the count approaches the real one
    err_none = abs(none["metrics"]["m4.n_events"] - none["metrics"]["real.n_events"])
    err_rate = abs(rate["metrics"]["m4.n_events"] - rate["metrics"]["real.n_events"])
    assert err_rate <= err_none
    assert rate["metrics"]["m4.theta"] != pytest.approx(0.3)


@pytest.mark.slow
def test_compare_rerun_skips_and_one_seed_gives_identical_metrics(
    compare_run: Any, tmp_path: Path
) -> None:
    res, p = compare_run
    again = run_recipe(load_recipe(p), out_dir=res.plan.out_dir)
    assert again.counts == {"done": 0, "skipped": 2, "failed": 0}
    fresh = run_recipe(load_recipe(p), out_dir=tmp_path / "fresh")
    for spec in res.plan.runs:
        a = json.loads((res.plan.run_dir(spec) / "metrics.json").read_text())
        b = json.loads((fresh.plan.run_dir(spec) / "metrics.json").read_text())
        assert _stable(a) == _stable(b)


@pytest.mark.slow
@pytest.mark.realdata
def test_compare_on_the_real_davis346(realdata: Any, tmp_path: Path) -> None:
    from nrtool.io import open_recording

    davis = realdata.path("aedat4/davis.aedat4")
    p = write(
        tmp_path,
        f'name = "d"\nkind = "compare"\n[compare]\ninput = "{davis}"\nmethods = ["m1", "dvs"]\n'
        "start_s = 0.0\nstop_s = 0.05\n",
    )
    res = run_recipe(load_recipe(p), out_dir=tmp_path / "out")
    assert res.counts["done"] == 1
    d = res.plan.run_dir(res.plan.runs[0])
    m = json.loads((d / "metrics.json").read_text())["metrics"]
    # the window holds frames 0 and 1 (40 ms apart): one interval (t_0, t_1]
    assert m["n_intervals"] == 1
    with open_recording(davis) as rec:
        ft = np.concatenate([f.t for f in rec.frames()])
        ev = rec.read_events()
    t0, t1 = int(ft[0]), int(ft[1])
    # the interval is (t_0, t_1]; compare_methods reads the reference over [t_0, t_1), which
    # leaves out the events stamped exactly t_1 (2 here): either count is accepted
    inside = int(np.count_nonzero((ev.t > t0) & (ev.t < t1)))
    closed = int(np.count_nonzero((ev.t > t0) & (ev.t <= t1)))
    assert inside <= m["real.n_events"] <= closed
    assert closed - inside < 10
    # a mostly static bench with lamp flicker: the DAVIS fires far more than M1 at θ = 28
    assert 0 < m["m1.n_events"] < m["real.n_events"]
    assert m["m1.count_ratio"] == pytest.approx(m["m1.n_events"] / m["real.n_events"])


# --------------------------------------------------------------------- methods: validate
def methods_recipe(tmp_path: Path, table: str = "", extra: str = "", name: str = "m.toml") -> Path:
    return write(
        tmp_path,
        f'name = "meth"\nkind = "methods"\nparams = "paper-sim"\n{extra}\n'
        f'[methods]\ninput = "{REC}"\nmethods = ["m1", "m5"]\npairs = [2, 7]\n{table}\n',
        name,
    )


def test_methods_unknown_option_names_file_and_key(tmp_path: Path) -> None:
    p = methods_recipe(tmp_path, "pair = [1]")
    with pytest.raises(RecipeError, match=r"methods\.pair: unknown key") as ei:
        load_recipe(p)
    assert str(p) in str(ei.value)


def test_methods_missing_input(tmp_path: Path) -> None:
    p = write(tmp_path, 'name = "m"\nkind = "methods"\n[methods]\npairs = [1]\n')
    with pytest.raises(RecipeError, match=r"methods\.input: Field required"):
        load_recipe(p)
    p = write(tmp_path, 'name = "m"\nkind = "methods"\n[methods]\ninput = "no.mp4"\n', "b.toml")
    with pytest.raises(RecipeError, match=r"input 'no\.mp4': .* does not exist"):
        validate_recipe(load_recipe(p))


@pytest.mark.parametrize(
    ("table", "match", "at_load"),
    [
        ("pairs = [-1]", r"pairs: frame indices are >= 0", True),
        ("pairs = [1, 1]", r"pairs: an index is listed twice", True),
        ("pairs = []", r"pairs: List should have at least 1 item", True),
        ("pairs = [13]", r"pairs: pair \(13, 14\) needs frame 14, but .* has 14 frames", False),
        ('methods = ["m1", "mm"]', r"\[methods\] methods: .*mm", False),
    ],
)
def test_methods_bad_options(tmp_path: Path, table: str, match: str, at_load: bool) -> None:
    text = f'name = "m"\nkind = "methods"\n[methods]\ninput = "{REC}"\n{table}\n'
    p = write(tmp_path, text)
    with pytest.raises(RecipeError, match=match):
        validate_recipe(load_recipe(p))
    if at_load:
        with pytest.raises(RecipeError, match=match):
            load_recipe(p)


@pytest.mark.parametrize(
    ("key", "match"),
    [
        ('"emulate.theta" = 20', r"kind 'methods' takes emulate\.METHOD\.FIELD"),
        ('"emulate.m1.thet" = 20', r"m1\.thet: unknown key"),
        ('"emulate.m5.theta" = 1', r"M5 \(pyDVS\) needs theta >= 4"),
        ('"snn.t_sim_ms" = -1', r"t_sim_ms"),
        ('"decode.decoder" = "fsst"', r"fsst"),
        ('"motion.timeout_s" = 3', r"kind 'methods' takes only emulate\.\*, snn\.\*, decode\.\*"),
    ],
)
def test_methods_stage_parameters_are_validated(tmp_path: Path, key: str, match: str) -> None:
    p = methods_recipe(tmp_path, extra=f"[set]\n{key}\n")
    with pytest.raises(RecipeError, match=match) as ei:
        validate_recipe(load_recipe(p))
    assert str(p) in str(ei.value)


def test_methods_expands_with_the_params_set(tmp_path: Path) -> None:
    from nrtool.experiments.recipe import methods_stage_config

    p = methods_recipe(
        tmp_path,
        extra='[set]\n"emulate.m1.theta" = 20\n"emulate.m3.theta" = 0.4\n"snn.t_sim_ms" = 40\n'
        '[sweep]\n"decode.t_act" = [0.3, 0.5]\n',
    )
    runs = validate_recipe(load_recipe(p))
    assert len(runs) == 2
    # m3 is not among the methods: its key is left out of the runs
    assert all(not any(o.startswith("emulate.m3") for o in r.overrides) for r in runs)
    cfg, items = methods_stage_config(runs[0].params, runs[0].overrides)
    assert items == {"m1": ["theta=20"]}
    assert cfg.snn.t_sim_ms == 40.0
    assert cfg.snn.erosion == 2  # paper-sim's s_BE, not the spec default
    assert cfg.decode.t_act == 0.3
    assert cfg.decode.pf.phi_max == 500.0  # paper-sim


def test_default_pairs() -> None:
    assert mo.default_pairs(14) == [3, 6, 9]
    assert mo.default_pairs(3) == [0, 1]
    assert mo.default_pairs(2) == [0]
    assert mo.default_pairs(100, 4) == [19, 39, 59, 79]
    from nrtool.errors import ReaderError

    with pytest.raises(ReaderError, match="at least two frames"):
        mo.default_pairs(1)


# ------------------------------------------------------------------------ methods: core
@pytest.fixture(scope="module")
def snn_cfg() -> Any:
    from nrtool.experiments.recipe import methods_stage_config

    return methods_stage_config("paper-sim", [])[0]


def test_methods_core_images_and_independent_responses(snn_cfg: Any) -> None:
    from nrtool.emulate import emulate

    frames = mo.read_frames(REC)
    assert len(frames) == 14
    res = mo.compare_methods_on_pairs(
        frames, ["m1", "m5"], [2, 7], snn_cfg, method_items={"m1": ["theta=20"]}, seed=3
    )
    n_out = 13 * 18
    t_steps = round(snn_cfg.snn.t_sim_ms / snn_cfg.snn.dt_ms)
    assert res.event_images.shape == (2, 2, 120, 160)
    assert res.event_images.dtype == np.int8
    assert set(np.unique(res.event_images)) <= {-1, 0, 1}
    assert res.snn_inputs.shape == (2, 2, 120, 160)
    assert res.rasters.shape == (2, 2, t_steps, n_out)
    assert res.fst_ms.shape == (2, 2, n_out)
    assert res.obstacle_masks.shape == (2, 2, 13, 18)
    np.testing.assert_array_equal(res.frame_t_us[:, 1], frames.t[[3, 8]])
    # M1's image of pair (k, k+1) is the emulation of those two frames alone
    for j, k in enumerate((2, 7)):
        (stack,) = emulate(frames[k : k + 2], "m1", {"theta": 20})
        np.testing.assert_array_equal(res.event_images[0, j], stack.images[0])
    assert res.emulator_params["m1"]["theta"] == 20.0
    assert res.emulator_params["m5"]["theta"] == 12.0  # M5's own default
    # M5 is stateful: its pair images come from one pass from frame 0
    stacks = list(emulate(frames[:9], "m5"))
    np.testing.assert_array_equal(res.event_images[1, 1], stacks[0].images[8])
    # counts and the decoder agree with the rasters
    np.testing.assert_array_equal(res.spike_counts, res.rasters.sum(axis=2))
    np.testing.assert_array_equal(res.n_output_spikes, res.rasters.sum(axis=(2, 3)))
    fst_ok = res.fst_ms <= res.t_act_ms
    np.testing.assert_array_equal(res.obstacle_masks.reshape(2, 2, -1), fst_ok)
    # every response starts from a fresh state with its own generator: a method's result does
    # not depend on the others, nor on the order
    alone = mo.compare_methods_on_pairs(
        frames, ["m1"], [7, 2], snn_cfg, method_items={"m1": ["theta=20"]}, seed=3
    )
    np.testing.assert_array_equal(alone.rasters[0, 1], res.rasters[0, 0])
    np.testing.assert_array_equal(alone.rasters[0, 0], res.rasters[0, 1])
    metrics = mo.methods_metrics(res)
    assert metrics["m1.events_mean"] == pytest.approx(res.n_events[0].mean())
    assert metrics["m5.output_spikes_mean"] == pytest.approx(res.n_output_spikes[1].mean())


def test_methods_core_rejects_pairs_outside_the_frames(snn_cfg: Any) -> None:
    from nrtool.errors import ConfigError

    frames = mo.read_frames(REC, n_max=4)
    assert len(frames) == 4
    with pytest.raises(ConfigError, match=r"pair \(3, 4\) is outside the 4 frames"):
        mo.compare_methods_on_pairs(frames, ["m1"], [3], snn_cfg)


def test_read_frames_resizes() -> None:
    from nrtool.core import SensorGeometry

    frames = mo.read_frames(REC, size=SensorGeometry(80, 60), n_max=3)
    assert frames.frames.shape == (3, 60, 80, 3)
    assert frames.color == "bgr"


# -------------------------------------------------------------------------- methods: run
@pytest.fixture(scope="module")
def methods_run(tmp_path_factory: pytest.TempPathFactory) -> Any:
    d = tmp_path_factory.mktemp("meth")
    p = methods_recipe(d, extra='[set]\n"emulate.m1.theta" = 20\n"emulate.m5.theta" = 37\n')
    return run_recipe(load_recipe(p), out_dir=d / "out"), p


@pytest.mark.slow
def test_methods_run_writes_arrays_figures_and_exact_metrics(methods_run: Any) -> None:
    res, _ = methods_run
    assert res.counts == {"done": 1, "skipped": 0, "failed": 0}
    d = res.plan.run_dir(res.plan.runs[0])
    text = (d / "metrics.json").read_text()
    assert "NaN" not in text
    doc = json.loads(text)
    assert set(doc) == {"kind", "input", "methods", "pairs", "metrics", "figures", "wall_s"}
    assert doc["kind"] == "methods"
    assert doc["input"] == str(REC.resolve())
    assert doc["methods"] == ["m1", "m5"]
    assert doc["pairs"] == [2, 7]
    assert doc["figures"] == ["event_images.png", "spikes.png"]
    assert set(doc["metrics"]) == {f"{m}.{f}" for m in ("m1", "m5") for f in METHODS_METRIC_FIELDS}
    assert all(isinstance(v, float) and math.isfinite(v) for v in doc["metrics"].values())
    for name in doc["figures"]:
        assert _is_png(d / name), name
    with np.load(d / "methods.npz") as z:
        assert list(z["methods"]) == ["m1", "m5"]
        assert z["event_images"].shape[:2] == (2, 2)
        assert z["rasters"].dtype == np.bool_
        n_ev = np.count_nonzero(z["event_images"], axis=(2, 3))
        assert doc["metrics"]["m1.events_mean"] == pytest.approx(n_ev[0].mean())
        spikes = z["rasters"].sum(axis=(2, 3))
        assert doc["metrics"]["m5.output_spikes_mean"] == pytest.approx(spikes[1].mean())
        np.testing.assert_array_equal(z["spike_counts"], z["rasters"].sum(axis=2))
    man = json.loads((d / "manifest.json").read_text())
    assert man["seeds"]["weight_seed"] == 1
    assert set(man["stage_wall_s"]) == {"emulate", "snn", "decode"}


@pytest.mark.slow
def test_methods_rerun_skips_and_one_seed_gives_identical_metrics(
    methods_run: Any, tmp_path: Path
) -> None:
    res, p = methods_run
    again = run_recipe(load_recipe(p), out_dir=res.plan.out_dir)
    assert again.counts == {"done": 0, "skipped": 1, "failed": 0}
    fresh = run_recipe(load_recipe(p), out_dir=tmp_path / "fresh")
    spec = res.plan.runs[0]
    a = json.loads((res.plan.run_dir(spec) / "metrics.json").read_text())
    b = json.loads((fresh.plan.run_dir(spec) / "metrics.json").read_text())
    assert _stable(a) == _stable(b)
    with (
        np.load(res.plan.run_dir(spec) / "methods.npz") as za,
        np.load(fresh.plan.run_dir(spec) / "methods.npz") as zb,
    ):
        for key in ("event_images", "rasters", "fst_ms", "obstacle_masks"):
            np.testing.assert_array_equal(za[key], zb[key])


# ------------------------------------------------------------------------ paper recipes
def test_paper_recipes_validate_and_quick_variants_are_small(realdata: Any) -> None:
    rve = REPO / "recipes" / "paper" / "real_vs_emulated.toml"
    runs = validate_recipe(load_recipe(rve))
    assert len(runs) == 2 * 12
    assert {Path(r.options["input"]).name for r in runs} >= {"davis.aedat4", "slider_depth"}
    assert {r.axes["calibrate"] for r in runs} == {"none", "rate"}
    slider = [r for r in runs if Path(r.options["input"]).name == "slider_depth"]
    assert all(r.options["stop_s"] == 0.16 for r in slider)
    quick = validate_recipe(load_recipe(rve, quick=True))
    assert len(quick) == 1
    assert Path(quick[0].options["input"]).name == "davis.aedat4"
    assert quick[0].options["calibrate"] == "none"
    assert quick[0].options["stop_s"] == 0.05
    mof = REPO / "recipes" / "paper" / "methods_offline.toml"
    runs = validate_recipe(load_recipe(mof))
    assert [Path(r.options["input"]).name for r in runs] == ["recording.h5", "davis.aedat4"]
    assert "emulate.m4.theta=1.24658" in runs[0].overrides
    quick = validate_recipe(load_recipe(mof, quick=True))
    assert [Path(r.options["input"]).name for r in quick] == ["recording.h5"]
