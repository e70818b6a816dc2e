"""Rich tables of a check report: the statistics per sequence and the errors and warnings."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table

from leader.check.findings import CheckReport, Severity

#: Per-sequence statistics shown (the key in the findings' values, the column title, format).
STAT_COLUMNS = (
    ("poses", "poses", "{:.0f}"),
    ("scans", "scans", "{:.0f}"),
    ("points_median", "points", "{:.0f}"),
    ("range_median_m", "range m", "{:.1f}"),
    ("max_scan_pose_gap_s", "max gap s", "{:.3f}"),
    ("speed_max_mps", "max m/s", "{:.1f}"),
    ("test_distance_max_m", "to train m", "{:.1f}"),
)
STYLES = {Severity.ERROR: "bold red", Severity.WARNING: "yellow", Severity.INFO: "dim"}


def stats_table(report: CheckReport) -> Table:
    """One row per sequence with the statistics its info findings carry."""
    table = Table(title=f"{report.dataset} at {report.root}")
    for title in ("sequence", "split", *(c[1] for c in STAT_COLUMNS), "errors", "warnings"):
        table.add_column(title, justify="right")
    for name, split in report.sequences.items():
        values: dict[str, float] = {}
        for f in report.findings:
            if f.sequence == name:
                values.update(f.values)
        counts = [sum(f.severity == s for f in report.findings if f.sequence == name)
                  for s in (Severity.ERROR, Severity.WARNING)]
        table.add_row(name, split, *(fmt.format(values[key]) if key in values else "-"
                                     for key, _, fmt in STAT_COLUMNS), *map(str, counts))
    return table


def findings_table(report: CheckReport, show_info: bool = False) -> Table:
    """The errors and warnings (and the info lines with ``show_info``), one per row."""
    table = Table(title="findings")
    for title in ("severity", "check", "sequence", "count", "message"):
        table.add_column(title, overflow="fold")
    for f in report.findings:
        if f.severity != Severity.INFO or show_info:
            table.add_row(f"[{STYLES[f.severity]}]{f.severity.value}[/]", f.check,
                          f.sequence or "-", str(f.count), f.message)
    return table


def print_check_report(report: CheckReport, console: Console, show_info: bool = False) -> None:
    console.print(stats_table(report))
    if any(f.severity != Severity.INFO for f in report.findings) or show_info:
        console.print(findings_table(report, show_info))
    n_err, n_warn = len(report.of(Severity.ERROR)), len(report.of(Severity.WARNING))
    verdict = "[bold red]FAILED[/]" if n_err else "[bold green]OK[/]"
    console.print(f"{verdict}: {n_err} errors, {n_warn} warnings")
