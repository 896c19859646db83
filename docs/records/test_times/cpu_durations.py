"""A pytest plugin (``-p cpu_durations`` with this folder on PYTHONPATH): each test's CPU time
(setup, call and teardown; this process and the children it reaped, user + system), the 40
largest printed at the end. Workers forked by a fork server are its children, not this process's:
their CPU shows only in ``cpu_wrap.py``'s total."""

import resource

_cpu: dict[str, float] = {}
_start: dict[str, float] = {}


def _now() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def pytest_runtest_logstart(nodeid, location):
    _start[nodeid] = _now()


def pytest_runtest_logfinish(nodeid, location):
    _cpu[nodeid] = _now() - _start.pop(nodeid)


def pytest_terminal_summary(terminalreporter):
    write = terminalreporter.write_line
    write(f"==== cpu per test (s), top 40 of {len(_cpu)}; all tests {sum(_cpu.values()):.1f} s; session {_now():.1f} s ====")
    for nodeid, seconds in sorted(_cpu.items(), key=lambda kv: -kv[1])[:40]:
        write(f"{seconds:7.2f} {nodeid}")
