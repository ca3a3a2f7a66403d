"""Replay of session logs: the report, side-by-side comparisons, plots and CSV export.

``channels.py`` streams a session once into arrays; ``report.py`` computes and prints the report;
``compare.py`` checks a re-run's commands against the log's bit for bit; ``plots.py`` draws PNG figures
(matplotlib Agg); ``csv_export.py`` writes one CSV per channel.
"""

from orchard_hil.replay.channels import Channels, Series, collect
from orchard_hil.replay.compare import CommandComparison, compare_commands, format_command_comparison
from orchard_hil.replay.report import (
    SessionReport,
    format_comparison,
    format_report,
    metric_values,
    report_json,
    report_session,
)

__all__ = [
    "Channels",
    "CommandComparison",
    "Series",
    "SessionReport",
    "collect",
    "compare_commands",
    "format_command_comparison",
    "format_comparison",
    "format_report",
    "metric_values",
    "report_json",
    "report_session",
]
