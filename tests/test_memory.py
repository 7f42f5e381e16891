import ctypes
import os
import sys

import numpy as np
import pytest

from bilateral_il.memory import keep_freed_memory, release_freed_memory


class _Mallinfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]


def _resident_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_a_big_buffer_comes_from_the_heap_stays_there_when_freed_and_is_released_on_request():
    libc = ctypes.CDLL("libc.so.6")
    if not hasattr(libc, "mallinfo2"):
        pytest.skip("glibc < 2.33")
    libc.mallinfo2.restype = _Mallinfo2
    keep_freed_memory()
    mb = 256 << 20
    mmapped = libc.mallinfo2().hblkhd
    buffer = np.ones(mb // 8)
    assert libc.mallinfo2().hblkhd - mmapped < mb  # not mmapped (glibc's default for anything over 32 MB)
    resident = _resident_bytes()
    del buffer
    assert _resident_bytes() > resident - mb // 10  # kept in the process for the next step's buffer
    release_freed_memory()
    assert _resident_bytes() < resident - mb * 9 // 10  # handed back
