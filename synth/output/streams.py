"""Sequence-level packet streams (a pcap, velodyne_hits.bin) written frame by frame.

The generator writes frames in any order, in shards and across resumes, one atomic file per
frame; a stream file covers a whole sequence. So each frame's packets go to a piece (a complete
file of the format) under ``.<name>.parts/``, and once every frame's piece exists they are
concatenated in frame order into the stream file (each piece after the first without the
format's file header), atomically, and the pieces removed. A frame is done when its piece or
the assembled file exists, so shards and resumes still give the same bytes.
"""

from __future__ import annotations

import contextlib
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from leader.io import atomic_open, atomic_write_bytes


@dataclass(frozen=True)
class FrameStream:
    """``path``: the stream file; ``header``: the file header every piece starts with."""

    path: Path
    header: bytes = b""

    @property
    def parts(self) -> Path:
        return self.path.parent / f".{self.path.name}.parts"

    def piece(self, time_us: int) -> Path:
        return self.parts / f"{int(time_us)}{self.path.suffix}"

    def frame_files(self, time_us: int) -> list[Path]:
        return [] if self.path.is_file() else [self.piece(time_us)]

    def assemble(self, times_us: Sequence[int]) -> bool:
        """Concatenate the pieces of ``times_us`` if all exist; True when the file exists."""
        if self.path.is_file():
            return True
        pieces = [self.piece(t) for t in times_us]
        if not all(p.is_file() for p in pieces):
            return False
        if not pieces:
            atomic_write_bytes(self.path, self.header)
            return True
        try:
            self._concatenate(pieces)
        except FileNotFoundError:  # another shard assembled it and removed the pieces
            if not self.path.is_file():
                raise
            return True
        for p in pieces:
            p.unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            self.parts.rmdir()
        return True

    def _concatenate(self, pieces: list[Path]) -> None:
        with atomic_open(self.path, "wb") as out:
            for i, piece in enumerate(pieces):
                with open(piece, "rb") as handle:
                    if i:
                        handle.seek(len(self.header))
                    shutil.copyfileobj(handle, out)
