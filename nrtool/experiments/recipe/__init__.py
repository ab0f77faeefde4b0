"""Experiment recipes: one TOML file → a validated, deterministic list of runs.

A recipe names what to run (``kind``), the stage parameters, the seed and a ``[sweep]`` grid::

    name = "ablation_decoders"
    kind = "trials"                  # trials | snn | emulate | compare | methods
    seed = 0                         # root seed of every run (unless swept as trial_seed)
    params = "paper-sim"             # a named parameter set or a TOML file (default paper-sim)

    [set]                            # stage parameters, keys as in --set (nested or dotted)
    "motion.timeout_s" = 15.0
    [set.decode.pf]
    phi_max = 150.0

    [trials]                         # the kind's own options (one table, named after the kind)
    scenario = "12"
    feedback = "snn"

    [sweep]                          # a grid: every combination is one run
    feedback = ["snn", "raw-events", "random-events", "none"]
    scenario = ["12", "13"]
    trial_seed = "0..4"              # inclusive integer range: 0, 1, 2, 3, 4
    "decode.t_act" = [0.3, 0.5]

Kinds and their option tables:

* ``trials`` (``[trials]``, :class:`TrialsOptions`) — closed-loop replay trials
  (:func:`nrtool.experiments.trial.replay_trial`); stage parameters are the loop's and the
  feedback's keys (:func:`nrtool.experiments.params.resolve_params` validates them);
* ``snn`` (``[offline]``, :class:`OfflineOptions`) — the C-SNN and a decoder over an event
  recording (the wiring of ``nrtool snn``); stage parameters ``snn.*`` and ``decode.*``
  (decoder ablations: ``"decode.decoder" = ["fst", "raw-events", "random-events"]``; weight
  seeds: ``"snn.weight_seed" = [1, 2, 3]``);
* ``emulate`` (``[emulation]``, :class:`EmulationOptions`) — emulation of an input with one
  method per run: stage parameters ``method`` and ``emulate.*`` (the method's own config, e.g.
  ``"emulate.theta" = [20, 28, 36]``);
* ``compare`` (``[compare]``, :class:`CompareOptions`) — the paper's "emulator vs DAVIS346":
  :func:`nrtool.experiments.compare.compare_methods` on a recording with frames and real events
  (``nrtool compare-methods``); stage parameters ``METHOD.FIELD`` (``"m1.theta" = 30``, the
  ``--set`` items of ``compare-methods``), validated against that method's config; the params set
  is not used (the methods run at their own defaults, as ``compare-methods`` runs them);
* ``methods`` (``[methods]``, :class:`MethodsOptions`) — the paper's appendix F: event images
  and C-SNN responses of each method on the same frame pairs
  (:mod:`nrtool.experiments.methods_offline`); stage parameters ``emulate.METHOD.FIELD`` (θ per
  method, e.g. ``"emulate.m4.theta" = 1.2``; default each method's own config default),
  ``snn.*`` and ``decode.*`` (on top of the params set's ``snn``/``decode`` values).

For ``compare`` and ``methods``, a per-method key of a method that a run does not include is
left out of that run (so a sweep over ``methods`` can share one ``[set]``); the method name and
the field are still validated.

``[variants]`` names variants of a run, each a table of option fields, stage parameters and
per-variant sweep axes; they form one more sweep axis, ``variant`` (outermost unless
``[sweep] variant`` lists them elsewhere or picks some)::

    [variants.baseline]              # the paper's 30 baseline trials
    feedback = "none"
    trial_seed = "0..29"             # replaces the trial_seed axis for this variant
    [variants.M2]
    method = "m2"
    "emulate.theta" = 19.0           # a stage parameter of this variant only

``[quick]`` holds ``--set`` items (dotted keys) that ``nrtool run --quick`` (or
``--set quick=true``) applies first: the same recipe with 1–2 trials per cell, under the name
``<name>_quick`` (so its runs never mix with the full ones). The table is not part of the hash.

A ``[sweep]`` key is either a field of the kind's option table (``scenario``, ``feedback``,
``input`` …), ``trial_seed`` (the run's root seed) or a dotted stage parameter. A value is a
list, an inclusive integer range ``"a..b"`` or a scalar (one value). Runs are the Cartesian
product in the order the keys appear (first key outermost), so the expansion is deterministic;
runs whose effective parameters are identical are run once (a ``none`` baseline trial ignores
the feedback's ``method``/``emulate``/``snn``/``decode`` keys, so a weight-seed sweep does not
repeat it).

Every key is validated before anything runs: an unknown recipe key, option, stage parameter or
sweep value is a :class:`~nrtool.errors.RecipeError` naming the file and the key. Relative
paths (``params`` files, ``input``, ``scenarios_file``) are resolved against the recipe file's
folder. The content hash of a recipe covers its canonical form (``description`` excluded,
input and parameter files replaced by their sha256) and the nrtool version.

Modules, one job each: :mod:`~nrtool.experiments.recipe.models` (the recipe, option tables and
runs), :mod:`~nrtool.experiments.recipe.loading` (TOML, ``--set``, ``[quick]``),
:mod:`~nrtool.experiments.recipe.sweep` (axes and their values),
:mod:`~nrtool.experiments.recipe.stages` (stage parameters: validation and the offline kinds'
configs), :mod:`~nrtool.experiments.recipe.inputs` (option tables against the machine),
:mod:`~nrtool.experiments.recipe.expand` (runs) and :mod:`~nrtool.experiments.recipe.digest`
(canonical form, hashes, input digests). This package exports their public API.
"""

from nrtool.experiments.recipe.digest import (
    canonical_json,
    canonical_recipe,
    input_digest,
    recipe_hash,
)
from nrtool.experiments.recipe.expand import expand_recipe, validate_recipe
from nrtool.experiments.recipe.loading import (
    QUICK_SUFFIX,
    apply_recipe_overrides,
    load_recipe,
    quick_items,
    recipe_from_dict,
    recipe_schema,
)
from nrtool.experiments.recipe.models import (
    COMPARE_METHODS,
    KIND_TABLES,
    METHODS_METHODS,
    CompareOptions,
    EmulationOptions,
    MethodsOptions,
    OfflineOptions,
    Recipe,
    RunSpec,
    TrialsOptions,
)
from nrtool.experiments.recipe.stages import (
    compare_set_items,
    emulate_stage_config,
    methods_stage_config,
    snn_stage_config,
)
from nrtool.experiments.recipe.sweep import SEED_AXIS, VARIANT_AXIS, flatten, parse_sweep_values

__all__ = [
    "COMPARE_METHODS",
    "KIND_TABLES",
    "METHODS_METHODS",
    "QUICK_SUFFIX",
    "SEED_AXIS",
    "VARIANT_AXIS",
    "CompareOptions",
    "EmulationOptions",
    "MethodsOptions",
    "OfflineOptions",
    "Recipe",
    "RunSpec",
    "TrialsOptions",
    "apply_recipe_overrides",
    "canonical_json",
    "canonical_recipe",
    "compare_set_items",
    "emulate_stage_config",
    "expand_recipe",
    "flatten",
    "input_digest",
    "load_recipe",
    "methods_stage_config",
    "parse_sweep_values",
    "quick_items",
    "recipe_from_dict",
    "recipe_hash",
    "recipe_schema",
    "snn_stage_config",
    "validate_recipe",
]
