"""Atomic writes and the background writer."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from leader.io import WriteBehind, atomic_open, atomic_path, atomic_write_bytes


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "a.bin"
    atomic_write_bytes(target, b"old")
    with pytest.raises(RuntimeError), atomic_open(target) as handle:
        handle.write(b"half")
        raise RuntimeError("interrupted")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]  # no temporary left


def test_atomic_path_renames_what_a_library_wrote(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "x.npy"
    with atomic_path(target) as tmp:
        with open(tmp, "wb") as handle:  # np.save(path) would append ".npy" to the name
            np.save(handle, np.arange(3))
        assert not target.exists()
    assert np.array_equal(np.load(target), np.arange(3))
    with pytest.raises(ValueError), atomic_path(tmp_path / "y.npy") as tmp:
        tmp.write_bytes(b"partial")
        raise ValueError("bad")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sub"]


def test_write_behind_runs_jobs_in_order_off_the_caller_thread(tmp_path: Path) -> None:
    done: list[tuple[int, str]] = []
    with WriteBehind(max_pending=2) as behind:
        for k in range(10):
            behind.submit(lambda k=k: done.append((k, threading.current_thread().name)))
    assert [k for k, _ in done] == list(range(10))
    assert all(name.startswith("leader-write") for _, name in done)


def test_write_behind_bounds_the_queue() -> None:
    release, started = threading.Event(), []
    with WriteBehind(max_pending=2) as behind:
        behind.submit(lambda: (started.append(0), release.wait(5)))
        behind.submit(lambda: started.append(1))
        t = time.perf_counter()
        threading.Timer(0.2, release.set).start()
        behind.submit(lambda: started.append(2))  # waits until the first job finished
        assert time.perf_counter() - t > 0.15
    assert started == [0, 1, 2]


def test_write_behind_reraises_the_first_failure() -> None:
    def fail() -> None:
        raise OSError("disk full")

    behind = WriteBehind()
    behind.submit(fail)
    with pytest.raises(OSError, match="disk full"):
        for _ in range(100):  # a later submit (or close) reports it
            behind.submit(time.sleep, 0.001)
        behind.close()


def test_write_behind_drops_unstarted_jobs_when_the_block_fails() -> None:
    release, ran = threading.Event(), []
    with pytest.raises(KeyboardInterrupt), WriteBehind(max_pending=8) as behind:
        behind.submit(release.wait, 5)
        for k in range(5):
            behind.submit(ran.append, k)
        threading.Timer(0.2, release.set).start()  # the running job ends after the exit began
        raise KeyboardInterrupt
    assert release.is_set() and ran == []  # waited for the running job, dropped the rest
    with pytest.raises(ValueError):
        WriteBehind(max_pending=0)
