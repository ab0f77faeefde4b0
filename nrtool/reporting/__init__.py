"""Reporting: tidy run tables, paper-style tables and figures over saved results.

* :mod:`nrtool.reporting.collect` — run directories → one pandas table (one row per run);
* :mod:`nrtool.reporting.tables` — Markdown / CSV / LaTeX tables (trials, compute times,
  offline SNN and emulation summaries);
* :mod:`nrtool.reporting.plots` — figures (Agg backend), one function per figure.

``collect`` and ``plots`` import pandas and matplotlib at module level; import them only where a
table or figure is made, so that ``import nrtool.reporting`` stays light.
"""

__all__: list[str] = []
