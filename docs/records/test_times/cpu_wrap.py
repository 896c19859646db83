"""``python cpu_wrap.py COMMAND...``: run COMMAND as this process's child, this process a child
subreaper (Linux), so that every descendant, orphaned ones included (a multiprocessing fork server
outlives the pool that started it), is reaped here; prints the wall time and the CPU time (user +
system) of the whole process tree to stderr, and exits with COMMAND's status."""

import ctypes
import os
import resource
import subprocess
import sys
import time

PR_SET_CHILD_SUBREAPER = 36

ctypes.CDLL(None).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)
start = time.time()
status = subprocess.call(sys.argv[1:])
wall = time.time() - start
while True:  # the orphans that came to this process
    try:
        os.wait()
    except ChildProcessError:
        break
tree = resource.getrusage(resource.RUSAGE_CHILDREN)
print(f"[cpu_wrap] rc={status} wall={wall:.1f}s user={tree.ru_utime:.1f}s sys={tree.ru_stime:.1f}s "
      f"cpu={tree.ru_utime + tree.ru_stime:.1f}s", file=sys.stderr)
sys.exit(status)
