import subprocess
import sys

import pytest

from bilateral_il.memory import _libc

# In a fresh interpreter, so that the heap holds nothing of earlier tests: the buffer then lies at the heap's top,
# where a trim threshold under its size would hand it back as soon as it is freed.
_BUFFER_KEPT_AND_RELEASED = """
import ctypes, gc, os
import numpy as np
from bilateral_il.memory import keep_freed_memory, release_freed_memory

class Mallinfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                     "fsmblks", "uordblks", "fordblks", "keepcost")]

def resident():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Mallinfo2
gc.disable()
keep_freed_memory()
size = 256 << 20  # bytes
buffer = np.ones(size // 8)
assert libc.mallinfo2().hblkhd < size, "mmapped"
held = resident()
del buffer
assert resident() > held - size // 10, "handed back when freed"
release_freed_memory()
assert resident() < held - size * 9 // 10, "kept after the release"
"""


@pytest.mark.skipif(_libc() is None or not hasattr(_libc(), "mallinfo2"), reason="glibc >= 2.33's malloc")
@pytest.mark.parametrize("keep", [True, False])
def test_a_big_buffer_comes_from_the_heap_stays_there_when_freed_and_is_released_on_request(keep):
    code = _BUFFER_KEPT_AND_RELEASED if keep else _BUFFER_KEPT_AND_RELEASED.replace("\nkeep_freed_memory()", "\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if keep:
        assert run.returncode == 0, run.stderr
    else:  # glibc's defaults: the check itself can fail
        assert "AssertionError: mmapped" in run.stderr
