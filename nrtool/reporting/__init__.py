"""Reporting: tidy run tables, paper-style tables and figures over saved results.

* :mod:`nrtool.reporting.collect` — run directories → one pandas table (one row per run);
* :mod:`nrtool.reporting.tables` — Markdown / CSV / LaTeX tables (trials, compute times,
  offline SNN and emulation summaries);
* :mod:`nrtool.reporting.plots` — figure basics (new figure, atomic saving, colours) and the
  ``compare-methods`` figures; :mod:`~nrtool.reporting.run_plots` (``report plot``),
  :mod:`~nrtool.reporting.paper_plots` (``report paper``) and
  :mod:`~nrtool.reporting.snn_plots` (``snn --plot``) and
  :mod:`~nrtool.reporting.trial_plots` (``replay-trial``: 3D plot, camera/events video) hold
  the others;
* :mod:`nrtool.reporting.paper` — ``nrtool report paper`` (with ``paper_model``,
  ``paper_sources``, ``paper_stats``, ``paper_tables``, ``paper_figures``, ``paper_display``,
  ``paper_values`` and ``html``).

``collect`` and the plot modules import pandas and matplotlib at module level; import them only
where a table or figure is made, so that ``import nrtool.reporting`` stays light.
"""

__all__: list[str] = []
