"""One seam for every fan-out of episodes: a local process pool, or a Ray cluster.

Collection, the expert, evaluation and cross-simulator conversion all run the same shape of work:
every worker builds an environment once (``init(*init_args)``), then runs jobs, each a function of
its episode seed alone (``work(job)``). :meth:`Executor.map` runs that shape

- ``local``, 1 worker: in this process (no pickling; the debugger works);
- ``local``, N workers: N ``spawn`` processes (SAPIEN and MuJoCo state must not be forked);
- ``ray``: one Ray task per job, at most ``workers`` in flight (default: every CPU of the cluster).
  Ray keeps its worker processes, so each builds its environment on its first job and reuses it
  after. A task whose worker or node dies is retried elsewhere by Ray (``RAY_RETRIES``), so a lost
  node loses no episode; the driver receives each job's result once.

Results come in completion order; callers key them by episode index or seed, which makes every
output independent of the executor and the worker count. Ray is an optional extra
(``pip install -e '.[ray]'``), imported only when ``kind="ray"``; ``address`` (or ``RAY_ADDRESS``)
joins an existing cluster, otherwise ``ray.init()`` starts a local one.
"""

from __future__ import annotations

import contextlib
import functools
import os
import pickle
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator, Optional, Union

EXECUTORS = ("local", "ray")
RAY_RETRIES = 3
"""How often Ray reruns a job whose worker process or node died (its default for tasks)."""
RAY_INSTALL_HINT = "--executor ray needs Ray: pip install -e '.[ray]' (or pip install 'ray==2.61.0')"
RAY_CONNECT_TIMEOUT_S = 10.0
"""How long to wait for a TCP connection to a named Ray cluster before giving up: ``ray.init``
itself retries an address where nothing listens for minutes, silently."""
RAY_CLIENT_PORT = 10001
"""The port of a ``ray://host`` address that names none (Ray Client's default)."""
WORKER_START_ENV = "DTHRL_WORKER_START"
"""How local worker processes start, a hook for the test suite (tests/conftest.py sets it). Unset or
``spawn``, what every command uses: each worker a fresh interpreter that imports what its jobs need
(torch alone is about 2 s of CPU). ``forkserver``: workers forked from one server process per driver
that has imported ``FORKSERVER_PRELOAD`` and never a simulator (SAPIEN and MuJoCo must not be forked
once started, a fresh server holds neither). Each worker takes the driver's environment of the moment
(``_pool_worker_init``), as a spawned one does, not the server's of when it started."""
FORKSERVER_PRELOAD = ("torch", "policies")
WORKER_STARTS = ("spawn", "forkserver")


class ExecutorNotAvailableError(RuntimeError):
    """The chosen executor cannot run: its package is not installed, or its cluster is out of reach."""


@dataclass
class Executor:
    """Where a fan-out runs.

    Attributes:
        kind: "local" (a process pool on this machine) or "ray".
        workers: local: processes (1 = this process); ray: jobs in flight at once (None: the
            cluster's CPU count).
        address: ray only: the cluster to join (None: ``RAY_ADDRESS``, else a new local cluster).
        jobs_per_node: filled by :meth:`map`: node (Ray node id, or "local") -> jobs that
            finished there, over every map so far.
    """

    kind: str = "local"
    workers: Optional[int] = None
    address: Optional[str] = None
    jobs_per_node: Counter = field(default_factory=Counter, compare=False, repr=False)

    def __post_init__(self):
        if self.kind not in EXECUTORS:
            raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {self.kind!r}")
        if self.workers is not None and (not isinstance(self.workers, int) or self.workers <= 0):
            raise ValueError(f"workers must be a positive integer, got {self.workers!r}")
        if self.address is not None and self.kind != "ray":
            raise ValueError("an address names a Ray cluster: it needs --executor ray")

    @property
    def in_process(self) -> bool:
        """True when jobs run in the calling process (local, one worker)."""
        return self.kind == "local" and (self.workers or 1) == 1

    def require(self) -> None:
        """Raise :class:`ExecutorNotAvailableError` now if this executor's package is missing or
        the Ray cluster it names does not answer (before a command creates any output)."""
        if self.kind == "ray":
            _import_ray()
            check_ray_address_reachable(self.address)

    def describe(self) -> str:
        if self.kind == "local":
            return "this process" if self.in_process else f"{self.workers} local processes"
        where = self.address or os.environ.get("RAY_ADDRESS") or "a local Ray cluster"
        return f"Ray ({where}, {self.workers or 'every CPU'} in flight)"

    def map(self, init: Callable[..., None], init_args: tuple, work: Callable[[Any], Any], jobs: Iterable,
            close: Optional[Callable[[], None]] = None) -> Iterator:
        """``work(job)`` for every job, in completion order, in workers set up by ``init(*init_args)``.

        ``init``, ``work`` and ``close`` must be module-level functions (they travel by name) that
        keep the worker's state in their module; ``close`` releases it (called in this process
        after an in-process run, and in a Ray worker before it is set up for other ``init_args``).
        An exception raised by ``init`` or ``work`` reaches the caller.
        """
        jobs = list(jobs)
        if not jobs:
            return iter(())
        if self.kind == "ray":
            return self._ray_map(init, init_args, work, jobs, close)
        if self.in_process:
            return self._in_process_map(init, init_args, work, jobs, close)
        return self._pool_map(init, init_args, work, jobs)

    @contextlib.contextmanager
    def rounds(self, init: Callable[..., None], init_args: tuple, close: Optional[Callable[[], None]] = None):
        """Workers set up once by ``init(*init_args)`` for several rounds of jobs whose next round
        depends on the last one's results (an online learner's episodes): yields
        ``run(work, jobs) -> [work(job) for job in jobs]``, results in job order. Local only (one
        process, or a ``spawn`` pool kept for the whole ``with`` block)."""
        if self.kind != "local":
            raise ValueError("rounds of jobs run on local processes only (not on Ray)")
        if self.in_process:
            with one_torch_thread():
                init(*init_args)
                try:
                    yield lambda work, jobs: [work(job) for job in jobs]
                finally:
                    if close is not None:
                        close()
            return
        with _worker_pool(self.workers, init, init_args) as pool:
            yield lambda work, jobs: pool.map(functools.partial(_pool_worker_job, work), list(jobs), chunksize=1)

    # ---- local ----

    def _in_process_map(self, init, init_args, work, jobs, close) -> Iterator:
        with one_torch_thread():
            init(*init_args)
            try:
                for job in jobs:
                    result = work(job)
                    self.jobs_per_node["local"] += 1
                    yield result
            finally:
                if close is not None:
                    close()

    def _pool_map(self, init, init_args, work, jobs) -> Iterator:
        with _worker_pool(min(self.workers, len(jobs)), init, init_args) as pool:
            for result in pool.imap_unordered(functools.partial(_pool_worker_job, work), jobs, chunksize=1):
                self.jobs_per_node["local"] += 1
                yield result

    # ---- ray ----

    def _ray_map(self, init, init_args, work, jobs, close) -> Iterator:
        ray = _ray(self.address)
        in_flight_max = self.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        remote = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(_ray_job)
        init_key = pickle.dumps((init.__module__, init.__qualname__, init_args))
        pending = iter(jobs)
        in_flight: dict = {}

        def submit() -> None:
            for job in pending:
                in_flight[remote.remote(init, init_args, init_key, close, work, job)] = job
                return

        try:
            for _ in range(in_flight_max):
                submit()
            while in_flight:
                (done,), _ = ray.wait(list(in_flight), num_returns=1)
                del in_flight[done]
                node, result = _ray_result(ray, done)
                self.jobs_per_node[node] += 1
                submit()
                yield result
        finally:
            for ref in in_flight:  # an interrupted or failed map leaves nothing running
                ray.cancel(ref, force=True)


Workers = Union[int, Executor, None]
"""What a fan-out function takes: a local process count (None or 1: this process) or an executor."""


def executor_of(workers: Workers) -> Executor:
    """An :class:`Executor` from what the fan-out functions take: a worker count (a local pool;
    None or 1: this process) or an executor."""
    if isinstance(workers, Executor):
        return workers
    return Executor("local", workers)


# ---- the worker side -----------------------------------------------------------------------------

_POOL_INIT_ERROR: list = []
_RAY_WORKER: dict = {"key": None, "close": None}


@contextlib.contextmanager
def one_torch_thread():
    """Torch on one thread while episodes run in this process, as in every worker process
    (``_worker_process_setup``): the models are tiny, and a second intra-op thread only waits on
    a core that the simulator and the other processes are using (on 2 cores, a tiny model's
    forward pass took milliseconds per layer with two threads while other processes ran); one
    thread also makes an in-process run's logits those of the pool's workers. Torch is not
    imported for it: one imported inside the block reads ``OMP_NUM_THREADS``."""
    import sys

    torch = sys.modules.get("torch")
    if torch is None:
        saved = os.environ.get("OMP_NUM_THREADS")
        os.environ["OMP_NUM_THREADS"] = "1"
        try:
            yield
        finally:
            if saved is None:
                os.environ.pop("OMP_NUM_THREADS", None)
            else:
                os.environ["OMP_NUM_THREADS"] = saved
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _worker_process_setup() -> None:
    """What every worker process needs: one torch thread (the workers are the parallelism) and
    Ctrl-C left to the driver, which stops the pool. Torch is not imported for it (about 1.5 s of
    a worker's start): a torch already imported gets one thread, one imported later by a job
    reads ``OMP_NUM_THREADS``."""
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["OMP_NUM_THREADS"] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def worker_context():
    """The multiprocessing context of local worker processes (``WORKER_START_ENV``; default spawn)."""
    import multiprocessing as mp

    method = os.environ.get(WORKER_START_ENV) or "spawn"
    if method not in WORKER_STARTS:
        raise ValueError(f"{WORKER_START_ENV} must be one of {', '.join(WORKER_STARTS)}, got {method!r}")
    context = mp.get_context(method)
    if method == "forkserver":
        context.set_forkserver_preload(list(FORKSERVER_PRELOAD))  # read when the server starts, once per driver
    return context


def _worker_pool(processes: int, init, init_args):
    """A pool of ``processes`` local workers, each set up by ``init(*init_args)`` in the driver's
    environment of now."""
    return worker_context().Pool(processes, initializer=_pool_worker_init, initargs=(init, init_args, dict(os.environ)))


def _pool_worker_init(init, init_args, environ: Optional[dict] = None) -> None:
    if environ is not None:  # the driver's environment now (a forked worker holds its server's, from its start)
        os.environ.clear()
        os.environ.update(environ)
    _worker_process_setup()
    try:
        init(*init_args)
    except Exception as exc:  # raised by the first job: a pool whose initializer fails respawns workers forever
        _POOL_INIT_ERROR.append(exc)


def _pool_worker_job(work, job):
    if _POOL_INIT_ERROR:
        raise _POOL_INIT_ERROR[0]
    return work(job)


def _ray_job(init, init_args, init_key: bytes, close, work, job) -> tuple[str, Any]:
    """One job in a Ray worker process, set up on its first job for these ``init_args``."""
    import ray

    if _RAY_WORKER["key"] != init_key:
        if _RAY_WORKER["close"] is not None:
            _RAY_WORKER["close"]()
        _RAY_WORKER.update(key=None, close=None)
        _worker_process_setup()
        init(*init_args)
        _RAY_WORKER.update(key=init_key, close=close)
    return ray.get_runtime_context().get_node_id(), work(job)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ExecutorNotAvailableError(RAY_INSTALL_HINT) from None
    return ray


def _ray(address: Optional[str]):
    ray = _import_ray()
    if not ray.is_initialized():
        check_ray_address_reachable(address)
        ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
    return ray


def ray_host_and_port(address: str) -> Optional[tuple[str, int]]:
    """(host, port) of a Ray address ``host:port``, ``[v6]:port`` or ``ray://host[:port]``; None
    for what names no machine (``auto``, ``local``) or is no such address (Ray judges it)."""
    client = address.startswith("ray://")
    rest = address[len("ray://"):] if client else address
    if rest in ("", "auto", "local") or "://" in rest:
        return None
    host, sep, port = rest.rpartition(":")
    if not sep or host.endswith(":"):  # no port (or a bare IPv6 address)
        host, port = rest, str(RAY_CLIENT_PORT) if client else ""
    if not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def check_ray_address_reachable(address: Optional[str], timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """:class:`ExecutorNotAvailableError`, one line naming the address, if the Ray cluster that
    ``address`` names (None or ``auto``: ``RAY_ADDRESS``, as ``ray.init`` reads it) accepts no TCP
    connection within ``timeout_s``; nothing where none is named (Ray starts a local cluster or
    looks for one on this machine)."""
    import socket

    if address in (None, "", "auto"):
        address = os.environ.get("RAY_ADDRESS") or address
    where = ray_host_and_port(address) if address else None
    if where is None:
        return
    try:
        socket.create_connection(where, timeout=timeout_s).close()
    except OSError as exc:
        reason = f"no answer in {timeout_s:.0f} s" if isinstance(exc, socket.timeout) else (exc.strerror or str(exc))
        raise ExecutorNotAvailableError(
            f"no Ray cluster answers at {address} ({reason.lower()}): start one there with `ray start --head`, "
            "or name none (no --address, no RAY_ADDRESS) for a local cluster") from None


def _ray_result(ray, ref) -> tuple[str, Any]:
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:  # the job's own exception, as the local executor raises it
        cause = exc.as_instanceof_cause()
        raise cause from None



# ---- the command line ----------------------------------------------------------------------------

def add_executor_arguments(parser, what: str = "simulator processes", local_workers: int = 1) -> None:
    """``--workers``, ``--executor`` and ``--address``, the same on every command that fans out
    (``local_workers``: the command's local default, for the help)."""
    from policies.core.arguments import positive_int

    parser.add_argument("--workers", type=positive_int, default=None,
                        help=f"parallel {what} (local default {local_workers}; ray default: every CPU of the cluster)")
    parser.add_argument("--executor", choices=EXECUTORS, default="local",
                        help="local: a process pool on this machine; ray: Ray tasks on a cluster (the ray extra)")
    parser.add_argument("--address", default=None,
                        help="ray: the cluster to join (default RAY_ADDRESS, else a new local cluster)")


def executor_from_args(args) -> Executor:
    """The :class:`Executor` of parsed :func:`add_executor_arguments` options (a usage error,
    raised as ``ValueError``, for ``--address`` without ``--executor ray``)."""
    return Executor(args.executor, args.workers, args.address)
