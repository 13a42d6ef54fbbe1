"""Reports of finished runs: the paper's §Experiments figures, their data as CSV, and one
self-contained HTML page (`robomorph report`, docs/reports.md).

`data` holds the pure tables, `load` the database reads, `figures` the matplotlib
drawing (Agg), `html` the page and `build` the whole report. Importing this package
imports neither matplotlib nor SQLAlchemy.
"""

from __future__ import annotations

__all__ = ["build_report"]


def build_report(*args, **kwargs):
    """See `robomorph.shared.report.build.build_report`."""
    from robomorph.shared.report.build import build_report as build

    return build(*args, **kwargs)
