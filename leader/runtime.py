"""Process settings that make CPU training fast: keep freed memory in the malloc heap.

glibc serves every allocation above 32 MB (and, by its sliding threshold, many smaller ones)
with a fresh ``mmap``, so each large temporary of a sparse convolution (gathered pair rows,
pair products) pays a page fault per 4 KB page on first touch, every step. Measured on the
2-core CPU machine: gathering 405,734 rows of 32 floats takes 17.8 ms into fresh mmap'd memory
and 5.5 ms into reused heap memory; the tiny training step falls from ~380 to ~300 ms.
:func:`tune_cpu_allocator` turns mmap off for malloc and never trims the heap, like the
jemalloc/tcmalloc setups PyTorch recommends for CPU training. It is process-wide and applied by
the trainer and the inference facade; ``LEADER_MALLOC_TUNING=0`` leaves malloc alone.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4  # glibc <malloc.h>
_done = False


def tune_cpu_allocator() -> bool:
    """Apply the malloc settings once per process; True when they are in effect."""
    global _done
    if _done:
        return True
    if os.environ.get("LEADER_MALLOC_TUNING", "1") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (e.g. musl): nothing to tune
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _done = bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, 2**31 - 1))
    return _done
