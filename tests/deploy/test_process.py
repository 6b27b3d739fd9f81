"""deploy/process.py: the allocator setting actor processes start with."""

import subprocess
import sys

from deploy.process import fix_mmap_threshold


def test_the_mmap_threshold_is_fixed_on_glibc_and_a_large_block_is_then_returned_when_freed():
    assert fix_mmap_threshold() is True  # this machine's libc is glibc; elsewhere it says False and changes nothing
    # in a fresh process: free a 4 MB block, then allocate 1 MB; with the default the second comes from the heap
    # (the threshold rose to 4 MB), with the fixed threshold it is its own mapping and leaves the heap as it was
    code = """
import ctypes, sys
from deploy.process import fix_mmap_threshold
if sys.argv[1] == "fixed":
    fix_mmap_threshold()
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype = ctypes.c_void_p
libc.free(ctypes.c_void_p(libc.malloc(4 << 20)))
def heap_kb():
    for line in open("/proc/self/smaps"):
        if line.rstrip().endswith("[heap]"):
            start, end = (int(x, 16) for x in line.split()[0].split("-"))
            return (end - start) // 1024
    return 0
before = heap_kb()
p = libc.malloc(1 << 20)
print(heap_kb() - before)
"""
    grown = {m: int(subprocess.run([sys.executable, "-c", code, m], capture_output=True, text=True,
                                   check=True).stdout) for m in ("default", "fixed")}
    assert grown["default"] >= 1000 and grown["fixed"] == 0, grown
