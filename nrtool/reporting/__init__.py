"""Reporting: figures (Agg backend) and tables over saved results.

:mod:`nrtool.reporting.plots` imports matplotlib at module level; import it only where a figure
is made, so that ``import nrtool.reporting`` stays light.
"""

__all__: list[str] = []
