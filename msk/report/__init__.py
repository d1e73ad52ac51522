"""Run metrics, tables, plots and the HTML report (``msk report``).

    from msk.report import read_run_log, run_metrics
    log = read_run_log("run.parquet")
    run_metrics(log.frame, log.joints)   # [{rep, dq_mean, dq_max, dv_mean, dv_max, angle_mean, angle_max}]

One concept per module: :mod:`~msk.io.runlog` (the run/1 file), :mod:`~msk.report.metrics` (the
figures), :mod:`~msk.report.artifacts` (the inputs of a report: runs, fitted models, tune-force
documents), :mod:`~msk.report.tables`, :mod:`~msk.report.plots`, :mod:`~msk.report.html`.
"""

from msk.io.runlog import RunLog, read_run_log
from msk.report.artifacts import Report, build_report
from msk.report.metrics import run_metrics, summarize_run

__all__ = ["Report", "RunLog", "build_report", "read_run_log", "run_metrics", "summarize_run"]
