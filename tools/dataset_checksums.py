"""SHA-256 of every file of a generated dataset root, and a comparison of two roots.

    python tools/dataset_checksums.py ROOT                # print "sha256  path" lines
    python tools/dataset_checksums.py ROOT --save FILE    # ... and store them in FILE
    python tools/dataset_checksums.py ROOT --against REF  # REF: a root or a saved FILE

``--against`` prints the files that differ, are missing or are new, and exits 1 when any do:
used to show that a refactoring of ``synth`` leaves generated datasets byte-identical.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path


def checksums(root: Path) -> dict[str, str]:
    """``relative path -> sha256 hex`` of every file under ``root``, sorted by path."""
    out = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        out[path.relative_to(root).as_posix()] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def load(ref: Path) -> dict[str, str]:
    """The checksums of a root directory, or those saved in a file by ``--save``."""
    if ref.is_dir():
        return checksums(ref)
    pairs = (line.split("  ", 1) for line in ref.read_text(encoding="utf-8").splitlines())
    return {path: digest for digest, path in pairs}


def compare(new: dict[str, str], old: dict[str, str]) -> list[str]:
    """One line per file that differs between the two manifests (empty: identical)."""
    lines = [f"differs  {p}" for p in sorted(set(new) & set(old)) if new[p] != old[p]]
    lines += [f"missing  {p}" for p in sorted(set(old) - set(new))]
    lines += [f"new      {p}" for p in sorted(set(new) - set(old))]
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path)
    parser.add_argument("--save", type=Path, help="write the manifest to this file")
    parser.add_argument("--against", type=Path, help="a root or a saved manifest to compare")
    args = parser.parse_args(argv)
    sums = checksums(args.root)
    text = "".join(f"{digest}  {path}\n" for path, digest in sums.items())
    if args.save:
        args.save.write_text(text, encoding="utf-8")
    if args.against is None:
        sys.stdout.write(text)
        return 0
    diff = compare(sums, load(args.against))
    print("\n".join(diff) if diff else f"identical: {len(sums)} files")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
