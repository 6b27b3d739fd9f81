"""deploy/process.py: the allocator settings actor and learner processes start with, and the stop watchdog."""

import signal
import subprocess
import sys

from deploy.process import fix_mmap_threshold, heap_for_large_blocks


def test_the_mmap_threshold_is_fixed_on_glibc_and_a_large_block_is_then_returned_when_freed():
    assert fix_mmap_threshold() is True  # this machine's libc is glibc; elsewhere it says False and changes nothing
    # in a fresh process: free a 4 MB block, then allocate 1 MB; with the default the 1 MB block lies in the heap (the
    # threshold rose to 4 MB), with the fixed threshold it is a mapping of its own, returned to the system when freed
    code = """
import ctypes, sys
from deploy.process import fix_mmap_threshold
if sys.argv[1] == "fixed":
    fix_mmap_threshold()
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype = ctypes.c_void_p
libc.free(ctypes.c_void_p(libc.malloc(4 << 20)))
p = libc.malloc(1 << 20)
for line in open("/proc/self/maps"):
    if line.rstrip().endswith("[heap]"):
        start, end = (int(x, 16) for x in line.split()[0].split("-"))
        print(int(start <= p < end))
        break
else:
    print(0)
"""
    in_heap = {m: subprocess.run([sys.executable, "-c", code, m], capture_output=True, text=True,
                                 check=True).stdout.strip() for m in ("default", "fixed")}
    assert in_heap == {"default": "1", "fixed": "0"}, in_heap


def test_the_learners_large_blocks_come_from_the_heap_and_are_touched_again_without_page_faults():
    assert heap_for_large_blocks() is True  # glibc here
    # in a fresh process: a 42 MB block (one minibatch's maps as float32) allocated, filled and freed ten times;
    # mmap'd, each fill faults in all of its 10,250 pages again; from the heap, only the first does
    code = """
import ctypes, resource, sys
from deploy.process import heap_for_large_blocks
if sys.argv[1] == "heap":
    heap_for_large_blocks()
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype = ctypes.c_void_p
n = 42 << 20
libc.memset(ctypes.c_void_p(p := libc.malloc(n)), 1, ctypes.c_size_t(n)); libc.free(ctypes.c_void_p(p))
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    p = libc.malloc(n)
    libc.memset(ctypes.c_void_p(p), 1, ctypes.c_size_t(n))
    libc.free(ctypes.c_void_p(p))
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
"""
    faults = {m: int(subprocess.run([sys.executable, "-c", code, m], capture_output=True, text=True,
                                    check=True).stdout) for m in ("default", "heap")}
    assert faults["default"] > 10 * 10_000 and faults["heap"] < 1_000, faults


def test_a_stop_that_hangs_past_its_grace_leaves_the_stacks_and_exits_with_1():
    code = """
import time
from deploy.process import process_hooks
hooks = process_hooks("hanger", stop_grace_s=1.0)
print("ready", flush=True)
hooks.stop.wait()
time.sleep(60)  # a close that never returns
"""
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGTERM)
    rc = proc.wait(timeout=20)  # 60 s without the grace
    stderr = proc.stderr.read()
    assert rc == 1, stderr
    assert "Timeout" in stderr and "line 7 in <module>" in stderr, stderr  # the sleep (the string opens with a newline)


def test_without_a_grace_a_stop_takes_as_long_as_it_takes():
    code = """
import time
from deploy.process import process_hooks
hooks = process_hooks("patient")
print("ready", flush=True)
hooks.stop.wait()
time.sleep(2)
print("closed", flush=True)
"""
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=20) == 0
    assert proc.stdout.read().strip() == "closed"
