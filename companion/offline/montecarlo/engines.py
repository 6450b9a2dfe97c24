"""Where the runs execute. Both engines run `runner.run_one(spec, i)` on the same `RunSpec` and
yield results as they finish (any order; the study sorts by run index), so the per-run results
are the same bit for bit whichever engine, worker count or finishing order:

- `PoolEngine(workers)`: this process (1 worker) or a pool of worker processes (fork where
  available, the numba kernels loaded once in the parent and inherited). A worker that dies
  (killed, out of memory, a crash in native code) breaks the pool: the runs not yet finished are
  resubmitted to a fresh pool, at most `retries` times, then the study stops with one line
  (the finished runs are kept: `--resume`). `multiprocessing.Pool` would wait forever there;
  `concurrent.futures.ProcessPoolExecutor` reports it (`BrokenProcessPool`);
- `DaskEngine(scheduler)`: Dask distributed (`pip install 'cargo-dq[cluster]'`), on an existing
  scheduler `tcp://HOST:PORT` or on `local:N`, a LocalCluster of N single-threaded worker
  processes bound to 127.0.0.1. Each worker warms numba up once (a worker plugin, so workers
  that join later do too); a run whose worker is lost is rescheduled by the scheduler, and
  retried up to `retries` times more if it raises. Runs go to the cluster in tasks of a few
  runs (`task_chunks`): one task per run cost the scheduler and the workers ~5 ms a run of
  CPU, which on a machine whose cores all run workers comes off the study's wall.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import re
import socket
import uuid
from collections.abc import Generator, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from types import TracebackType
from typing import Any

from companion.offline.montecarlo.runner import RunSpec, run_one, warm_up
from companion.offline.montecarlo.store import MonteCarloError

CLUSTER_EXTRA = "pip install 'cargo-dq[cluster]'"
_TCP = re.compile(r"^(tcp|tls)://[^\s:/]+:\d{1,5}$")
_LOCAL = re.compile(r"^local:(\d+)$")

log = logging.getLogger(__name__)

_POOL_SPEC: dict[str, RunSpec] = {}

# Dask task sizes (`task_chunks`): about this many tasks per worker while many runs are left,
# so the last ones are small and no worker idles long at the end; at most this many runs a
# task, so results reach runs.jsonl (and the progress bar) every second or so
TASKS_PER_WORKER = 4
MAX_RUNS_PER_TASK = 8


def _pool_init(spec: RunSpec) -> None:
    _POOL_SPEC["spec"] = spec


def _pool_run(i: int) -> dict[str, Any]:
    return run_one(_POOL_SPEC["spec"], i)


class PoolEngine:
    def __init__(self, workers: int, *, retries: int = 2) -> None:
        if workers < 1:
            raise ValueError("workers must be >= 1")
        if retries < 0:
            raise ValueError("retries must be >= 0")
        self.workers = workers
        self.retries = retries
        self.description = f"{workers} worker process{'es' if workers > 1 else ''}"

    def __enter__(self) -> PoolEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def map(self, spec: RunSpec, indices: Sequence[int]) -> Iterator[dict[str, Any]]:
        if not indices:
            return
        if self.workers == 1:
            for i in indices:
                yield run_one(spec, i)
            return
        warm_up(spec)  # forked workers inherit the loaded kernels
        methods = mp.get_all_start_methods()
        ctx = mp.get_context("fork" if "fork" in methods else "spawn")
        todo = list(indices)
        for attempt in range(self.retries + 1):
            broken = yield from self._map_once(ctx, spec, todo)
            if not broken:
                return
            todo = broken
            if attempt < self.retries:
                log.warning("a worker process died; resubmitting %d unfinished run(s) to a new pool "
                            "(retry %d of %d)", len(todo), attempt + 1, self.retries)
        raise MonteCarloError(
            f"a worker process died {self.retries + 1} times (runs {_runs_text(todo)} not finished); "
            "the finished runs are kept: rerun with --resume", field="--workers")

    def _map_once(self, ctx: Any, spec: RunSpec,
                  todo: list[int]) -> Generator[dict[str, Any], None, list[int]]:
        """Run `todo` on one pool, yielding results as they finish; returns the runs left
        unfinished when a worker died (empty when all finished)."""
        pool = ProcessPoolExecutor(min(self.workers, len(todo)), mp_context=ctx, initializer=_pool_init,
                                   initargs=(spec,))
        pending: dict[Future[dict[str, Any]], int] = {}
        try:
            pending = {pool.submit(_pool_run, i): i for i in todo}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                lost = False
                for fut in done:
                    try:
                        r = fut.result()
                    except BrokenProcessPool:
                        lost = True
                        continue
                    del pending[fut]
                    yield r
                if lost:
                    return sorted(pending.values())
            return []
        finally:
            for fut in pending:
                fut.cancel()
            pool.shutdown(wait=True, cancel_futures=True)


def _runs_text(indices: Sequence[int]) -> str:
    shown = ", ".join(str(i) for i in indices[:5])
    return shown + (f" and {len(indices) - 5} more" if len(indices) > 5 else "")


def task_chunks(indices: Sequence[int], workers: int) -> list[list[int]]:
    """`indices` in order, cut into tasks of ceil(left / (TASKS_PER_WORKER × workers)) runs,
    at most MAX_RUNS_PER_TASK, at least 1 (guided scheduling: big tasks first, single runs at
    the end). A few runs give single-run tasks."""
    todo = list(indices)
    per = max(1, workers) * TASKS_PER_WORKER
    chunks: list[list[int]] = []
    j = 0
    while j < len(todo):
        n = min(MAX_RUNS_PER_TASK, max(1, -(-(len(todo) - j) // per)))
        chunks.append(todo[j:j + n])
        j += n
    return chunks


def run_chunk(spec: RunSpec, indices: Sequence[int]) -> list[dict[str, Any]]:
    """One Dask task: `run_one` for each index, in order."""
    return [run_one(spec, i) for i in indices]


def check_scheduler(text: str) -> str:
    """`tcp://HOST:PORT` (or tls://) or `local:N` (N >= 1); anything else is one line."""
    m = _LOCAL.match(text)
    if m and int(m.group(1)) >= 1:
        return text
    if _TCP.match(text):
        return text
    raise MonteCarloError(f"expected tcp://HOST:PORT or local:N (N >= 1), got {text!r}", field="--scheduler")


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise MonteCarloError(f"Dask distributed is not installed: {CLUSTER_EXTRA}",
                              field="--scheduler") from None
    return distributed


def _probe_tcp(address: str, timeout_s: float) -> None:
    """Raise OSError unless something accepts TCP connections at `address` (tcp://HOST:PORT)."""
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise OSError(f"not a tcp://HOST:PORT address: {address!r}")
    with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
        pass


class DaskEngine:
    def __init__(self, scheduler: str, *, retries: int = 2, connect_timeout_s: float = 30.0) -> None:
        self.scheduler = check_scheduler(scheduler)
        self.retries = retries
        self.connect_timeout_s = connect_timeout_s
        self.description = f"Dask {scheduler}"
        self._client: Any = None
        self._cluster: Any = None
        self._warmed: set[str] = set()
        _distributed()  # fail before any work when the extra is missing

    def __enter__(self) -> DaskEngine:
        d = _distributed()
        m = _LOCAL.match(self.scheduler)
        try:
            if m:
                self._cluster = d.LocalCluster(n_workers=int(m.group(1)), threads_per_worker=1,
                                               processes=True, host="127.0.0.1",
                                               dashboard_address="127.0.0.1:0")
                self._client = d.Client(self._cluster, timeout=self.connect_timeout_s)
            else:
                # probe first: a Client that fails to connect leaves its IO loop thread running
                _probe_tcp(self.scheduler, self.connect_timeout_s)
                self._client = d.Client(self.scheduler, timeout=self.connect_timeout_s)
        except OSError as exc:
            self.__exit__(None, None, None)
            raise MonteCarloError(f"cannot reach the Dask scheduler {self.scheduler}: {exc}",
                                  field="--scheduler") from None
        return self

    def __exit__(self, exc_type: type[BaseException] | None = None, exc: BaseException | None = None,
                 tb: TracebackType | None = None) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def _warm(self, spec: RunSpec) -> None:
        key = spec.attitude_path
        if key in self._warmed:
            return
        d = _distributed()

        class WarmUp(d.WorkerPlugin):  # type: ignore[misc,name-defined]
            """Load the numba kernels once on every worker, including those that join later."""

            name = f"cargo-dq-warmup-{key}"

            def __init__(self, spec: RunSpec) -> None:
                self.spec = spec

            def setup(self, worker: Any) -> None:
                warm_up(self.spec)

        self._client.register_plugin(WarmUp(spec))
        self._warmed.add(key)

    def map(self, spec: RunSpec, indices: Sequence[int]) -> Iterator[dict[str, Any]]:
        if not indices:
            return
        d = _distributed()
        client = self._client
        self._warm(spec)
        [spec_f] = client.scatter([spec], broadcast=True)
        tag = uuid.uuid4().hex[:8]
        # the cluster's task slots now (threads over all workers; `scheduler_info` lists only a
        # few workers on some Dask versions)
        workers = sum(client.nthreads().values())
        futures = [client.submit(run_chunk, spec_f, chunk, key=f"mc-runs-{tag}-{chunk[0]}-{chunk[-1]}",
                                 retries=self.retries, pure=False)
                   for chunk in task_chunks(indices, workers)]
        try:
            for fut in d.as_completed(futures):
                try:
                    rs = fut.result()
                except Exception as exc:  # run_one catches the run's own errors: this is the cluster
                    raise MonteCarloError(
                        f"a run was lost by the cluster ({type(exc).__name__}: {exc}); the finished runs "
                        "are kept: rerun with --resume", field="--scheduler") from None
                yield from rs
                fut.release()
        finally:
            client.cancel([f for f in futures if not f.done()])
