"""Split files of the SGLoc release: one sequence name per line, '#' comments a line out.

The last line may lack its newline; blank lines are ignored. Names carry no suffix (Oxford
directories add ``-radar-oxford-10k``).
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from pathlib import Path

from leader.data.formats.base import PathLike, format_error
from leader.io import atomic_write_text


def parse_split_lines(text: str, path: PathLike | None = None) -> tuple[list[str], list[str]]:
    """(active, commented-out) sequence names of a split file's text, in file order."""
    active: list[str] = []
    commented: list[str] = []
    for number, line in enumerate(text.splitlines(), start=1):
        entry = line.strip()
        if not entry:
            continue
        target = commented if entry.startswith("#") else active
        name = entry.lstrip("#").strip()
        if not name or any(c.isspace() for c in name):
            raise format_error(path, f"line {number}", "one sequence name without spaces",
                               repr(line))
        target.append(name)
    seen = active + commented
    duplicates = sorted({n for n in seen if seen.count(n) > 1})
    if duplicates:
        raise format_error(path, "sequences", "each name once", f"repeated {duplicates}")
    return active, commented


def read_split(path: PathLike) -> list[str]:
    """Active (not commented-out) sequence names of a split file, in file order."""
    return parse_split_lines(Path(path).read_text(encoding="utf-8"), path)[0]


def read_split_all(path: PathLike) -> tuple[list[str], list[str]]:
    """(active, commented-out) sequence names of a split file."""
    return parse_split_lines(Path(path).read_text(encoding="utf-8"), path)


def write_split(
    path: PathLike, sequences: Sequence[str], *, commented_out: Collection[str] = ()
) -> None:
    """Write a split file; names in ``commented_out`` get a leading '#'. Ends with a newline."""
    unknown = set(commented_out) - set(sequences)
    if unknown:
        raise format_error(path, "commented_out", "names among the sequences", sorted(unknown))
    lines = [("#" if name in commented_out else "") + name for name in sequences]
    text = "".join(line + "\n" for line in lines)
    parse_split_lines(text, path)  # same validation as the reader
    atomic_write_text(path, text)
