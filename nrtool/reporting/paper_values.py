"""The paper's published numbers, as data, each with where in the paper it stands.

Source: "A Neuromorphic Approach to Obstacle Avoidance in Robot Manipulation" (``paper.tex``).
Only numbers the paper prints are here; what it shows only in a figure is absent (a lookup gives
None, and the report says "no paper value"). Every value keeps the number of decimals it is
printed with, so a comparison can allow for the paper's rounding (half a unit of the last
printed digit, :attr:`PaperValue.tolerance`).

Units: success rates in %, lengths and distances in m, times in s, collisions per trial.

* :data:`PAPER_TESTING` — the testing table ("Quantitative results of the testing phase runs",
  label ``testing_scenarios_metrics_table``), per scenario 12–31 with SNN feedback:
  ``(S, N_collisions, d_G, l_Y, T)``; :data:`PAPER_TESTING_TASKS` its task-average rows.
* The further analyses (Sec. "Further Analyses"): the emulation-method comparison in scenario
  30 (mean success over M1–M5 94 %, M5 85 %; the others only in a figure), the decoding
  controls in scenario 25 (raw and random events "failed in all trials"), the weight-seed study
  in scenario 31 (success "varied around 90.5 % with a standard deviation of 3.5 %"; seed 1 is
  the batch of the original experiments, i.e. the testing table's 92.5 %).
* The baseline (no feedback): the abstract's "where the baseline consistently failed" and the
  pre-tuning phase's "the trajectories executed in the baseline case all fail by colliding with
  the obstacle": S = 0 % wherever a baseline batch was run.
* :data:`PAPER_COMPUTE_TIMES` — the table "Mean computation times (in seconds)" (label
  ``computation_times``): mean ± std per perception iteration, during executions and with no
  stimuli.
* :data:`PAPER_REAL` — the real-robot table ("Quantitative results of the real experiment
  runs", label ``real_robot_experiment_scenarios_metrics_table``): ``(S, d_G, l_Y, T)`` per
  scenario R1–R4 with SNN feedback, 30 trials each, and its "Task Average" row (``all``);
  :data:`PAPER_THETA` the emulator threshold θ of the simulation and of the real camera
  (Sec. Real Experiments: "θ: 28 → 45").

:func:`paper_value` looks a value up by table id, scenario, variant and metric.
"""

from __future__ import annotations

from dataclasses import dataclass

from nrtool.reporting.paper_model import table_base

__all__ = [
    "BASELINE_SOURCE",
    "COMPUTE_SOURCE",
    "PAPER_COMPUTE_TIMES",
    "PAPER_REAL",
    "PAPER_TESTING",
    "PAPER_TESTING_TASKS",
    "PAPER_THETA",
    "REAL_METRICS",
    "REAL_SOURCE",
    "TESTING_METRICS",
    "TESTING_SOURCE",
    "PaperValue",
    "paper_compute_time",
    "paper_value",
]


@dataclass(frozen=True, slots=True)
class PaperValue:
    """One published number.

    Attributes:
        value: the number, in the unit of its metric (module docstring).
        source: where the paper prints it (table label or section and quotation).
        decimals: decimals it is printed with (95.0 → 1, 94 → 0).
        std: the spread printed beside it (``± std``), or None.
    """

    value: float
    source: str
    decimals: int
    std: float | None = None

    @property
    def tolerance(self) -> float:
        """Half a unit of the last printed digit: the paper's rounding, same unit as value."""
        return 0.5 * 10.0 ** (-self.decimals)


#: Metric order of the testing table's columns.
TESTING_METRICS: tuple[str, ...] = ("S", "N_collisions", "d_G", "l_Y", "T")
#: Decimals of each testing-table column.
_TESTING_DECIMALS: tuple[int, ...] = (1, 3, 3, 3, 3)
TESTING_SOURCE = (
    "Table 'Quantitative results of the testing phase runs' (testing_scenarios_metrics_table)"
)

#: The paper's testing-phase results with SNN feedback: S [%], N_collisions, d_G [m], l_Y [m],
#: T [s] per scenario (copied from the table; 40 trials each).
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
#: The testing table's "Task Average" rows (means over the task's five scenarios).
PAPER_TESTING_TASKS: dict[str, tuple[float, float, float, float, float]] = {
    "T1": (92.5, 0.320, 0.027, 0.966, 12.526),
    "T2": (61.0, 1.000, 0.037, 0.850, 11.691),
    "T3": (74.5, 2.435, 0.028, 1.152, 14.892),
    "T4": (66.0, 1.025, 0.017, 0.507, 10.538),
}
_TESTING_ALL = PaperValue(
    74.0,
    "Sec. Testing Results: success per scenario 'the average of which is 74%' (median 84%)",
    0,
)

BASELINE_SOURCE = (
    "Abstract: 'where the baseline consistently failed'; Sec. Pre-Tuning Phase: 'the "
    "trajectories executed in the baseline case all fail by colliding with the obstacle'"
)
_BASELINE_S = PaperValue(0.0, BASELINE_SOURCE, 1)

_METHODS_SOURCE = "Sec. Further Analyses, Comparing Event Emulation Methods (scenario 30)"
_DECODING_SOURCE = "Sec. Further Analyses, Decoding Avoidance Behaviour From Raw Event Data"
_SEEDS_SOURCE = "Sec. Further Analyses, Testing Effects of SNN Weight Initializations"

#: Further analyses: (table id, variant) → success S [%] (scenario fixed per table).
_FURTHER_S: dict[tuple[str, str], PaperValue] = {
    ("methods_s30", "M5"): PaperValue(85.0, f"{_METHODS_SOURCE}: 'M5's success rate of 85%'", 0),
    ("methods_s30", "mean M1-M5"): PaperValue(
        94.0, f"{_METHODS_SOURCE}: 'deviated most notably from the mean (94%)'", 0
    ),
    ("decoding_s25", "snn"): PaperValue(
        PAPER_TESTING["25"][0], f"{TESTING_SOURCE}, scenario 25 (the SNN batch of this figure)", 1
    ),
    ("decoding_s25", "raw-events"): PaperValue(
        0.0, f"{_DECODING_SOURCE}: 'the robot failed in all trials'", 1
    ),
    ("decoding_s25", "random-events"): PaperValue(
        0.0, f"{_DECODING_SOURCE}: 'the robot failed in all trials'", 1
    ),
    ("seeds_s31", "seed-1"): PaperValue(
        PAPER_TESTING["31"][0],
        f"{_SEEDS_SOURCE}: 'Seed 1 refers to the batch from the original experiments' "
        f"({TESTING_SOURCE}, scenario 31)",
        1,
    ),
    ("seeds_s31", "seeds mean"): PaperValue(
        90.5,
        f"{_SEEDS_SOURCE}: 'The success rate varied around 90.5% with a standard deviation of "
        "3.5%'",
        1,
        std=3.5,
    ),
}

#: Metric order of the real-robot table's columns (it prints no N_collisions).
REAL_METRICS: tuple[str, ...] = ("S", "d_G", "l_Y", "T")
_REAL_DECIMALS: tuple[int, ...] = (1, 3, 3, 3)
REAL_SOURCE = (
    "Table 'Quantitative results of the real experiment runs' "
    "(real_robot_experiment_scenarios_metrics_table)"
)
#: The paper's real-robot results with SNN feedback: S [%], d_G [m], l_Y [m], T [s] per
#: scenario (30 trials each) and the "Task Average" row over R1–R4 (``all``).
PAPER_REAL: dict[str, tuple[float, float, float, float]] = {
    "R1": (90.0, 0.026, 1.151, 7.885),
    "R2": (93.3, 0.024, 0.915, 6.482),
    "R3": (100.0, 0.026, 0.908, 6.374),
    "R4": (66.7, 0.027, 0.915, 6.492),
    "all": (87.5, 0.026, 0.972, 6.808),
}
_THETA_SOURCE = "Sec. Real Experiments: the parameters changed for the real arm, 'θ: 28 → 45'"
#: The paper's M1 emission threshold θ [grey levels]: ``sim`` (tuned in simulation) and ``real``
#: (the Kinova's camera).
PAPER_THETA: dict[str, PaperValue] = {
    "sim": PaperValue(28.0, _THETA_SOURCE, 0),
    "real": PaperValue(45.0, _THETA_SOURCE, 0),
}

COMPUTE_SOURCE = "Table 'Mean computation times (in seconds)' (computation_times)"
#: (stage, condition) → (mean s, std s) per perception iteration; condition ``all`` = "During
#: Executions", ``no_input`` = "No Stimuli". The paper prints "-" for the avoidance
#: computations without stimuli (absent here).
PAPER_COMPUTE_TIMES: dict[tuple[str, str], tuple[float, float]] = {
    ("emulate", "all"): (0.025, 0.001),
    ("emulate", "no_input"): (0.025, 0.001),
    ("snn", "all"): (0.123, 0.014),
    ("snn", "no_input"): (0.086, 0.007),
    ("decode", "all"): (0.002, 0.001),
    ("total", "all"): (0.150, 0.016),
    ("total", "no_input"): (0.111, 0.009),
}


def paper_value(table: str, scenario: str, variant: str, metric: str) -> PaperValue | None:
    """The paper's value of one cell of a trial table, or None when it prints none.

    Args:
        table: table id (``testing``, ``methods_s30``, ``decoding_s25``, ``seeds_s31``,
            ``real``, or a table of ``TABLE_LIKE`` such as ``testing_tuned``; ``unseen_grid``
            and the others have no paper values).
        scenario: scenario id (``"12"``, ``"R1"``), a task-average row (``"T1"`` … ``"T4"``) or
            ``"all"``.
        variant: ``baseline`` or the variant name (``snn``, ``M5``, ``seed-1``, ``mean M1-M5``,
            ``seeds mean`` …).
        metric: ``S``, ``N_collisions``, ``d_G``, ``l_Y`` or ``T``.
    """
    table = table_base(table)
    if table not in ("testing", "methods_s30", "decoding_s25", "seeds_s31", "real"):
        return None
    if variant == "baseline":
        return _BASELINE_S if metric == "S" else None
    if table == "real":
        real = PAPER_REAL.get(scenario)
        if variant != "snn" or real is None or metric not in REAL_METRICS:
            return None
        i = REAL_METRICS.index(metric)
        where = "its 'Task Average' row (R1-R4)" if scenario == "all" else f"scenario {scenario}"
        return PaperValue(real[i], f"{REAL_SOURCE}, {where}", _REAL_DECIMALS[i])
    if table == "testing":
        if variant != "snn" or metric not in TESTING_METRICS:
            return None
        if scenario == "all":
            return _TESTING_ALL if metric == "S" else None
        row = PAPER_TESTING.get(scenario) or PAPER_TESTING_TASKS.get(scenario)
        if row is None:
            return None
        i = TESTING_METRICS.index(metric)
        where = "task average" if scenario.startswith("T") else "scenario"
        src = f"{TESTING_SOURCE}, {where} {scenario}"
        return PaperValue(row[i], src, _TESTING_DECIMALS[i])
    return _FURTHER_S.get((table, variant)) if metric == "S" else None


def paper_compute_time(stage: str, condition: str) -> PaperValue | None:
    """The paper's mean time per perception iteration [s] (with its std), or None ("-")."""
    v = PAPER_COMPUTE_TIMES.get((stage, condition))
    if v is None:
        return None
    col = "During Executions" if condition == "all" else "No Stimuli"
    return PaperValue(v[0], f"{COMPUTE_SOURCE}, column '{col}'", 3, std=v[1])
