"""How a process's C heap (glibc's malloc) keeps and hands back memory: torch allocates and frees the same large
activations at every training step, and glibc by default serves those from fresh zeroed pages (mmap) each time.

Measured here (3 epochs of the write-b quick preset's LSTM AR 1 on one thread, 25 Dec): 11.6 M page faults and
28.6 s of system time in a 52.7 s training; kept in the heap, 0.31 M and 3.0 s in a 23.9-28.8 s training. The
validation loss moved in its 8th digit (MKL's sums depend on where the buffers lie); the same seed gave the same
losses run after run, and the experiments' tables stayed cell for cell the same.
"""

from __future__ import annotations

import ctypes
import functools

_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4  # mallopt's parameters (malloc.h)
_TRIM_THRESHOLD_BYTES = 2**31 - 1  # mallopt takes an int: a heap gives memory back once 2 GB at its top are free


@functools.cache
def _libc():
    try:
        libc = ctypes.CDLL("libc.so.6")
        return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None
    except OSError:  # not glibc (macOS, musl): its malloc is left as it is
        return None


def keep_freed_memory() -> None:
    """Serve every allocation of the main thread from the heap (no mmap) and keep what is freed there for the next
    step, up to 2 GB free at the heap's top. Once per process, before training; `release_freed_memory` hands it back."""
    libc = _libc()
    if libc is not None:
        libc.mallopt(_M_MMAP_MAX, 0)
        libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES)


def release_freed_memory() -> None:
    """Hand the heap's free memory back to the system (after a task, before the next big one beside it)."""
    libc = _libc()
    if libc is not None:
        libc.malloc_trim(0)
