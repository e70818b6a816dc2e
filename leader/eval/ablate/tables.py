"""Result tables of the studies: markdown shaped like the paper's, rich for the terminal, and a
dict with every number (the cells round; the JSON does not)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rich.table import Table as RichTable


def pair(t_m: float, r_deg: float) -> str:
    """The paper's "m, deg" cell."""
    if not (np.isfinite(t_m) and np.isfinite(r_deg)):
        return "failed"
    return f"{t_m:.2f}, {r_deg:.2f}"


def mark(on: bool) -> str:
    return "✓" if on else "✗"


@dataclass
class Table:
    """One study's table: display cells per row and the numbers behind each row."""

    key: str
    title: str
    columns: list[str]
    rows: list[list[str]] = field(default_factory=list)
    values: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def add(self, cells: list[str], values: dict[str, Any]) -> None:
        if len(cells) != len(self.columns):
            raise ValueError(f"{self.key}: row of {len(cells)} cells for {self.columns}")
        self.rows.append(cells)
        self.values.append(values)

    def markdown(self) -> str:
        lines = [f"### {self.title}", "", "| " + " | ".join(self.columns) + " |",
                 "|" + "|".join(":---" if i == 0 else "---:" for i in range(len(self.columns)))
                 + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in self.rows]
        lines += [""] + [f"{n}" for n in self.notes]
        return "\n".join(lines).rstrip() + "\n"

    def rich(self) -> RichTable:
        table = RichTable(title=self.title)
        for i, c in enumerate(self.columns):
            table.add_column(c, justify="left" if i == 0 else "right")
        for r in self.rows:
            table.add_row(*r)
        return table

    def as_dict(self) -> dict[str, Any]:
        return {"key": self.key, "title": self.title, "columns": self.columns,
                "rows": self.rows, "values": self.values, "notes": self.notes}
