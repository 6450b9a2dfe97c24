"""Where the runs execute. Both engines run `runner.run_one(spec, i)` on the same `RunSpec` and
yield results as they finish (any order; the study sorts by run index), so the per-run results
are the same bit for bit whichever engine, worker count or finishing order:

- `PoolEngine(workers)`: this process (1 worker) or a `multiprocessing` pool (fork where
  available, the numba kernels loaded once in the parent and inherited);
- `DaskEngine(scheduler)`: Dask distributed (`pip install 'cargo-dq[cluster]'`), on an existing
  scheduler `tcp://HOST:PORT` or on `local:N`, a LocalCluster of N single-threaded worker
  processes bound to 127.0.0.1. Each worker warms numba up once (a worker plugin, so workers
  that join later do too); a run whose worker is lost is rescheduled by the scheduler, and
  retried up to `retries` times more if it raises.
"""

from __future__ import annotations

import multiprocessing as mp
import re
import socket
import uuid
from collections.abc import Iterator, Sequence
from types import TracebackType
from typing import Any

from companion.offline.montecarlo.runner import RunSpec, run_one, warm_up
from companion.offline.montecarlo.store import MonteCarloError

CLUSTER_EXTRA = "pip install 'cargo-dq[cluster]'"
_TCP = re.compile(r"^(tcp|tls)://[^\s:/]+:\d{1,5}$")
_LOCAL = re.compile(r"^local:(\d+)$")

_POOL_SPEC: dict[str, RunSpec] = {}


def _pool_init(spec: RunSpec) -> None:
    _POOL_SPEC["spec"] = spec


def _pool_run(i: int) -> dict[str, Any]:
    return run_one(_POOL_SPEC["spec"], i)


class PoolEngine:
    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError("workers must be >= 1")
        self.workers = workers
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
        with ctx.Pool(min(self.workers, len(indices)), initializer=_pool_init, initargs=(spec,)) as pool:
            yield from pool.imap_unordered(_pool_run, indices, chunksize=1)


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
        futures = [client.submit(run_one, spec_f, i, key=f"mc-run-{tag}-{i}", retries=self.retries,
                                 pure=False) for i in indices]
        try:
            for fut in d.as_completed(futures):
                try:
                    r = fut.result()
                except Exception as exc:  # run_one catches the run's own errors: this is the cluster
                    raise MonteCarloError(
                        f"a run was lost by the cluster ({type(exc).__name__}: {exc}); the finished runs "
                        "are kept: rerun with --resume", field="--scheduler") from None
                yield r
                fut.release()
        finally:
            client.cancel([f for f in futures if not f.done()])
