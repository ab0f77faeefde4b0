"""Issue 12 §6: one set of CLI conventions across every command.

- ``--start``/``--stop`` count seconds from the recording's first timestamp (its earliest event
  or frame), in every help and in what the commands select;
- ``--set``'s example in each command's help is a key that exists for that command;
- ``--format READER`` opens a recording with that reader; a bad name is a usage error (exit 2)
  naming the readers;
- ``--json`` on every command (``test_cli_json.py`` parses each one's output).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.main import get_command

from nrtool.cli import app
from nrtool.core import EventArray, SensorGeometry
from nrtool.core.frames import FrameStream
from nrtool.io.hdf5 import read_events_h5, write_events_h5

REPO = Path(__file__).resolve().parents[2]
T0 = 5_000_000  #: first timestamp of the test recording [µs]: not 0


def _leaf_commands() -> dict[str, Any]:
    out: dict[str, Any] = {}

    def walk(cmd: Any, path: list[str]) -> None:
        subs = getattr(cmd, "commands", None)
        if subs:
            for name, sub in subs.items():
                walk(sub, [*path, name])
        else:
            out[" ".join(path)] = cmd

    walk(get_command(app), [])
    return out


def _opt(cmd: Any, name: str) -> Any:
    return next((p for p in cmd.params if name in p.opts), None)


def test_every_command_has_json() -> None:
    missing = [name for name, cmd in _leaf_commands().items() if _opt(cmd, "--json") is None]
    assert not missing, f"commands without --json: {missing}"


def test_start_stop_have_one_meaning_in_every_help() -> None:
    seen = 0
    for name, cmd in _leaf_commands().items():
        for opt in ("--start", "--stop"):
            p = _opt(cmd, opt)
            if p is not None:
                seen += 1
                assert "seconds from the recording's first timestamp" in (p.help or ""), name
    assert seen == 6  # emulate, compare-methods, convert


def _set_example(cmd: Any) -> str:
    m = re.search(r"e\.g\. --set (\S+?)\.?$", _opt(cmd, "--set").help)
    assert m is not None, _opt(cmd, "--set").help
    return m.group(1)


def test_every_set_help_shows_an_example() -> None:
    cmds = {n: c for n, c in _leaf_commands().items() if _opt(c, "--set") is not None}
    assert set(cmds) >= {"emulate", "compare-methods", "snn", "replay-trial", "run"}
    examples = {
        n: _set_example(c) for n, c in cmds.items() if n not in ("run", "recipe validate", "tune")
    }
    assert examples["replay-trial"] != "theta=30"  # the old example, an error there


def test_set_examples_exist_for_their_command(cli: Any, tmp_path: Path) -> None:
    from nrtool.core.seeding import stage_rng
    from nrtool.emulate import make_emulator
    from nrtool.experiments.offline_snn import snn_run_config
    from nrtool.experiments.scenarios import get_scenario
    from nrtool.experiments.trial import build_trial
    from nrtool.synthetic import looming_box, write_video

    cmds = _leaf_commands()
    ex = _set_example(cmds["emulate"])
    emu = make_emulator("m1", None, stage_rng(0, "emulate", "m1"), [ex])
    key, _, value = ex.partition("=")
    assert getattr(emu.config, key) == pytest.approx(float(value))
    ex = _set_example(cmds["snn"])
    key, _, value = ex.partition("=")
    section, _, field = key.partition(".")
    cfg = snn_run_config({}, [ex])
    assert getattr(getattr(cfg, section), field) == pytest.approx(float(value))
    ex = _set_example(cmds["replay-trial"])
    setup = build_trial(get_scenario("13"), "none", None, 0, overrides=(ex,))
    assert setup.loop.motion.timeout_s == pytest.approx(float(ex.partition("=")[2]))
    # compare-methods: METHOD.KEY=VALUE, run on a small clip
    clip = write_video(looming_box(32, 24, 4), tmp_path / "c.mp4", 30.0)
    ex = _set_example(cmds["compare-methods"])
    code, out, err = cli(["compare-methods", clip, "-o", tmp_path / "cmp", "--methods", "m1",
                          "--set", ex, "--no-figures", "--json"])  # fmt: skip
    assert code == 0, err
    import json

    assert json.loads(out)["methods"]["m1"]["theta"] == pytest.approx(30.0)
    # run / recipe validate: each key named in the help, on the quick-start recipe
    help_text = _opt(cmds["run"], "--set").help
    found = re.findall(r"\b([a-z][\w.]*=[\w.]*\w)", help_text)
    assert len(found) == 4, found
    for ex in found:
        code, _, err = cli(
            ["recipe", "validate", REPO / "recipes" / "quickstart.toml", "--set", ex]
        )
        assert code == 0, (ex, err)
    assert _opt(cmds["recipe validate"], "--set").help == help_text


# ------------------------------------------------------------------ --start/--stop semantics
@pytest.fixture
def late_recording(tmp_path: Path) -> Path:
    """Events from T0 every 1 ms for 1 s; frames from T0 + 0.2 s every 50 ms (first ts ≠ 0)."""
    n = 1000
    t = T0 + np.arange(n, dtype=np.int64) * 1000
    ev = EventArray.from_arrays(
        np.arange(n) % 16, (np.arange(n) // 16) % 12, t, np.arange(n) % 2, SensorGeometry(16, 12)
    )
    ft = T0 + 200_000 + np.arange(12, dtype=np.int64) * 50_000
    frames = np.zeros((12, 12, 16, 3), np.uint8)
    frames[:, :, :, 1] = (np.arange(12) * 20)[:, None, None]
    return write_events_h5(tmp_path / "late.h5", ev, FrameStream(frames, ft))


def test_convert_window_counts_from_the_first_timestamp(
    cli: Any, late_recording: Path, tmp_path: Path
) -> None:
    from nrtool.io import open_recording

    outs = {}
    for name, extra in (("all", []), ("events_only", ["--no-frames"])):
        out = tmp_path / f"{name}.h5"
        code, _, err = cli(["convert", late_recording, "-o", out, "--start", "0.1", "--stop", "0.3",
                            "-q", *extra])  # fmt: skip
        assert code == 0, err
        outs[name] = out
    for out in outs.values():
        ev = read_events_h5(out)
        # [T0 + 0.1 s, T0 + 0.3 s): 200 events at 1 kHz, whatever streams are converted
        assert len(ev) == 200
        assert int(ev.t[0]) == T0 + 100_000
        assert int(ev.t[-1]) == T0 + 299_000
    with open_recording(outs["all"]) as rec:
        ft = np.concatenate([f.t for f in rec.frames()])
    # frames from T0 + 0.2 s: those at 0.20 and 0.25 s fall in the window
    np.testing.assert_array_equal(ft, [T0 + 200_000, T0 + 250_000])


def test_recording_start_is_the_earliest_event_or_frame(late_recording: Path) -> None:
    from nrtool.io import open_recording
    from nrtool.io.base import recording_start_us

    with open_recording(late_recording) as rec:
        assert recording_start_us(rec) == T0


def test_emulate_window_on_a_late_first_timestamp(cli: Any, tmp_path: Path) -> None:
    # frames only (an image folder with timestamps.txt from 5 s): first frame = first timestamp
    import cv2

    d = tmp_path / "imgs"
    d.mkdir()
    lines = []
    for k in range(10):
        img = np.full((12, 16, 3), 20 * k, np.uint8)
        cv2.imwrite(str(d / f"f{k:02d}.png"), img)
        lines.append(f"{5.0 + 0.1 * k:.6f} f{k:02d}.png\n")
    (d / "timestamps.txt").write_text("".join(lines))
    out = tmp_path / "e.h5"
    code, _, err = cli(["emulate", d, "-o", out, "-q", "--start", "0.25", "--stop", "0.65",
                        "--theta", "5", "--json"])  # fmt: skip
    assert code == 0, err
    import json

    import h5py

    # frames at 5.3, 5.4, 5.5, 5.6 s are in [5.25, 5.65): 4 frames, 3 event images
    assert json.loads(cli(["inspect", out, "--json"])[1])["streams"][0]["count"] > 0
    with h5py.File(out) as h5:
        t = h5["events/t"][()]
        assert h5.attrs["n_frames"] == 4
    assert t.min() >= 5_400_000 and t.max() <= 5_600_000


# ------------------------------------------------------------------------------ --format
def test_format_names_the_reader(cli: Any, late_recording: Path, tmp_path: Path) -> None:
    code, out, err = cli(["inspect", late_recording, "--format", "hdf5", "--json"])
    assert code == 0, err
    assert '"format": "nrtool-hdf5"' in out
    # a reader that cannot read the file: a data error (exit 1), one line
    code, _, err = cli(["inspect", late_recording, "--format", "ecd"])
    assert code == 1
    assert len(err.strip().splitlines()) == 1
    code, _, err = cli(["convert", late_recording, "-o", tmp_path / "c.h5", "--format", "hdf5",
                        "-q"])  # fmt: skip
    assert code == 0, err
    assert len(read_events_h5(tmp_path / "c.h5")) == 1000


@pytest.mark.parametrize("cmd", ["inspect", "convert"])
def test_bad_format_is_a_usage_error_listing_readers(
    cli: Any, late_recording: Path, tmp_path: Path, cmd: str
) -> None:
    argv = [cmd, late_recording, "--format", "hdf6"]
    if cmd == "convert":
        argv += ["-o", tmp_path / "x.h5"]
    code, out, err = cli(argv)
    assert code == 2
    assert err.startswith("error: --format hdf6: unknown reader; expected one of ")
    assert "aedat4, aedat4-dv" in err and "did you mean hdf5" in err
    assert len(err.strip().splitlines()) == 1
    assert out == ""
    assert not (tmp_path / "x.h5").exists()


def test_plugin_names_are_accepted(plugin_installer: Any, cli: Any, tmp_path: Path) -> None:
    """Registry-backed choices take entry-point plugins (no static Enum could)."""
    source = (
        "from nrtool.io.hdf5 import open_hdf5\ndef open_fake(path):\n    return open_hdf5(path)\n"
    )
    eps = {"nrtool.readers": {"fake-h5": "nrtool_fake_reader_h8:open_fake"}}
    plugin_installer("nrtool_fake_reader_h8", source, eps)
    ev = EventArray.from_arrays([1, 2], [1, 2], [10, 20], [1, 0], SensorGeometry(4, 4))
    src = write_events_h5(tmp_path / "a.h5", ev)
    code, out, err = cli(["inspect", src, "--format", "fake-h5", "--json"])
    assert code == 0, err
    assert '"count": 2' in out
    code, _, err = cli(["inspect", src, "--format", "nope"])
    assert code == 2
    assert "fake-h5" in err  # the plugin is listed among the readers


def test_emulate_and_compare_windows_count_from_the_first_event(
    cli: Any, late_recording: Path, tmp_path: Path
) -> None:
    # the events start at T0, the frames 0.2 s later: --start 0.3 --stop 0.5 selects the frames
    # at T0 + 0.30 … 0.45 s (4 frames), not those 0.3 s after the first frame
    import h5py

    out = tmp_path / "e.h5"
    code, _, err = cli(["emulate", late_recording, "-o", out, "-q", "--start", "0.3", "--stop",
                        "0.5", "--theta", "5"])  # fmt: skip
    assert code == 0, err
    with h5py.File(out) as h5:
        assert h5.attrs["n_frames"] == 4
    argv = ["compare-methods", late_recording, "-o", tmp_path / "cmp", "--methods", "m1",
            "--start", "0.3", "--stop", "0.5", "--no-figures", "--json"]  # fmt: skip
    code, _, err = cli(argv)
    assert code == 0, err
    import json

    summary = json.loads((tmp_path / "cmp" / "summary.json").read_text())
    assert summary["intervals"]["n"] == 3  # 4 frames
    assert summary["intervals"]["t_first_us"] == T0 + 300_000


@pytest.mark.parametrize(
    ("argv", "out_name"),
    [
        (["emulate", "{src}", "-o", "{out}/e.h5", "-q", "--format", "hdf5"], "e.h5"),
        (["compare-methods", "{src}", "-o", "{out}/cmp", "--methods", "m1", "--no-figures",
          "--format", "hdf5", "--reference-format", "hdf5", "--reference", "{src}"], "cmp"),
        (["snn", "{src}", "-o", "{out}/s.h5", "-q", "--format", "hdf5"], "s.h5"),
    ],
)  # fmt: skip
def test_format_on_every_command_that_opens_a_recording(
    cli: Any, late_recording: Path, tmp_path: Path, argv: list[str], out_name: str
) -> None:
    fill = {"src": str(late_recording), "out": str(tmp_path)}
    code, _, err = cli([a.format(**fill) for a in argv])
    assert code == 0, err
    assert (tmp_path / out_name).exists()
    bad = [a.format(**fill) for a in argv]
    bad[bad.index("--format") + 1] = "hdf6"
    code, _, err = cli(bad)
    assert code == 2
    assert "--format hdf6: unknown reader" in err


def test_replay_trial_format_needs_from_recording(cli: Any) -> None:
    code, _, err = cli(["replay-trial", "--scenario", "12", "-o", "x", "--format", "mcap"])
    assert code == 2
    assert "need --from-recording" in err
