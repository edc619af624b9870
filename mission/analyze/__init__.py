"""Offline analysis of recorded missions: ``python -m mission.analyze logs/<run-id>/`` (docs/ANALYSIS.md).

``metrics`` recomputes the mission figures from the raw log messages, ``figures`` draws them,
``report`` writes the Markdown report / comparison / CSV tables. The log reader is
:mod:`mission.logread`; the scripted mission log the tests analyse is tests/mission/synthlog.py.
"""

from mission.analyze.metrics import compute_metrics
from mission.analyze.report import build_comparison, build_report, write_csv

__all__ = ["compute_metrics", "build_report", "build_comparison", "write_csv"]
