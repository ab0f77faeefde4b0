"""The real Prophesee EVT 2.0 recording against ground_truth.json and expelliarmus."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from nrtool.core.geometry import SensorGeometry
from nrtool.io import detect_format, open_recording
from nrtool.io.convert import summarize

pytestmark = pytest.mark.realdata

REL = "prophesee/evt2_sample.raw"


def test_evt2_sample_matches_ground_truth(realdata: Any) -> None:
    path = realdata.path(REL)
    gt = realdata.gt(REL)["consensus"]
    assert detect_format(path) == "prophesee-raw"
    with open_recording(path) as rec:
        (s,) = summarize(rec)
        ev = rec.read_events()
        assert rec.metadata["serial"] == "30384338"
    assert s.sensor == SensorGeometry(*gt["sensor"])  # from plugin_name hal_plugin_gen3_fx3
    assert (s.count, s.n_on, s.n_off) == (gt["n_events"], gt["n_on"], gt["n_off"])
    assert (s.t_start_us, s.t_end_us) == (gt["t_first_us"], gt["t_last_us"])
    assert (int(ev.x.max()), int(ev.y.max())) == (599, 475)


def test_evt2_sample_equals_expelliarmus_event_for_event(realdata: Any) -> None:
    from expelliarmus import Wizard  # a dev dependency: ImportError fails this test

    path = realdata.path(REL)
    ref = Wizard(encoding="evt2").read(path)
    with open_recording(path) as rec:
        parts = list(rec.events(chunk_size=100_000))
    assert max(len(c) for c in parts) == 100_000
    for name in "xytp":
        got = np.concatenate([getattr(c, name) for c in parts])
        np.testing.assert_array_equal(got.astype(np.int64), ref[name].astype(np.int64), name)


def test_cli_inspect_json(realdata: Any, cli: Any) -> None:
    path = realdata.path(REL)
    code, out, err = cli("inspect", "--json", path)
    assert code == 0, err
    (s,) = json.loads(out)["streams"]
    assert (s["count"], s["n_on"], s["width"], s["height"]) == (539481, 367855, 640, 480)
