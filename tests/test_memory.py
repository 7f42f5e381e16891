import ctypes
import sys

import numpy as np
import pytest

from bilateral_il.memory import keep_freed_memory, release_freed_memory


class _Mallinfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_a_big_buffer_comes_from_the_heap_stays_there_when_freed_and_is_released_on_request():
    libc = ctypes.CDLL("libc.so.6")
    if not hasattr(libc, "mallinfo2"):
        pytest.skip("glibc < 2.33")
    libc.mallinfo2.restype = _Mallinfo2
    keep_freed_memory()
    mb = 256 << 20
    buffer = np.ones(mb // 8)
    assert libc.mallinfo2().hblkhd < mb  # not mmapped (glibc's default for anything over 32 MB)
    del buffer
    assert libc.mallinfo2().fordblks >= mb  # kept free in the heap for the next step's buffer
    release_freed_memory()
    assert libc.mallinfo2().fordblks < mb  # handed back
