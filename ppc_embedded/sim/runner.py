"""Many independent runs on ``dask.distributed``: a LocalCluster on this machine or a scheduler.

:func:`run_many` is the engine of ``ppc campaign``, meant for every batch of independent
simulations (the seed runs of ``ppc check`` and ``ppc tune``, the cases of ``ppc compare``). To
share one cluster between several calls, start it once: ``with local_cluster(2) as cluster:
run_many(..., scheduler=cluster.scheduler_address)``. What it promises:

* every item gives exactly one :class:`Result`, in the order of ``items``: an exception raised
  by ``function`` becomes that item's failed Result with the error text (it is not retried: a
  simulation that raises does so again);
* a run lost with its worker (killed, out of memory) is re-run elsewhere: the scheduler re-runs
  a lost task up to its ``distributed.scheduler.allowed-failures`` times, and a task that still
  ends in an error (``KilledWorker``) is resubmitted up to ``retries`` more times before it
  becomes a failed Result;
* Ctrl-C cancels every pending run, closes the client and the cluster it started, and
  re-raises ``KeyboardInterrupt`` (results already passed to ``on_result`` are kept by the
  caller);
* ``stop(result)`` returning True (after ``on_result``) cancels every pending run and returns
  the results finished so far (``ppc campaign`` stops at the first run that makes its verdict
  NO);
* the local cluster listens on 127.0.0.1 only (its HTTP status page too), one single-threaded
  worker process per core (``workers``).

With ``scheduler="tcp://HOST:8786"`` the workers of that cluster run the items; they need this
package (and the function's module) importable, the same version as the caller.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

__all__ = ["MissingDependency", "Result", "run_many", "shared_scheduler", "values_or_raise"]

INSTALL_HINT = "pip install 'ppc-embedded[sim]'"


class MissingDependency(ImportError):
    """dask.distributed is not installed; the message is one line with the fix."""


@dataclass(frozen=True)
class Result:
    """The outcome of one item: ``value`` when ``ok``, else ``error`` (the exception's text)."""

    index: int
    value: Any = None
    error: str | None = None
    wall_s: float = math.nan  # time spent in ``function`` on the worker (the last attempt)
    attempts: int = 1  # submissions (1 + resubmissions after lost workers)

    @property
    def ok(self) -> bool:
        return self.error is None


def _distributed():
    try:
        import distributed
    except ImportError as exc:
        raise MissingDependency(
            f"dask.distributed is not installed ({exc}): {INSTALL_HINT}"
        ) from None
    return distributed


def error_text(exc: BaseException) -> str:
    """``Type: message (file:line of the innermost frame)``: one line for a results table."""
    text = "".join(traceback.format_exception_only(type(exc), exc)).strip().replace("\n", " ")
    frames = traceback.extract_tb(exc.__traceback__)
    if frames:
        text += f" ({os.path.basename(frames[-1].filename)}:{frames[-1].lineno})"
    return text


def _attempt(function: Callable[[Any], Any], item: Any) -> tuple[Any, str | None, float]:
    """Runs on a worker: ``function(item)`` with its exception caught as text."""
    started = time.perf_counter()
    try:
        value = function(item)
    except Exception as exc:  # a failed run is a result, not a lost one
        return None, error_text(exc), time.perf_counter() - started
    return value, None, time.perf_counter() - started


class _Progress:
    """``runs 12/50 done (1 failed), 0:34 elapsed, about 1:10 left`` on stderr."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total = total
        self.enabled = enabled and total > 0
        self.tty = sys.stderr.isatty()
        self.started = time.monotonic()
        self.done = 0
        self.failed = 0
        self.every = max(1, total // 20)

    def update(self, result: Result) -> None:
        self.done += 1
        self.failed += not result.ok
        if not self.enabled or not (self.tty or self.done % self.every == 0):
            return
        elapsed = time.monotonic() - self.started
        left = elapsed / self.done * (self.total - self.done)
        line = (
            f"runs {self.done}/{self.total} done ({self.failed} failed), "
            f"{_clock(elapsed)} elapsed, about {_clock(left)} left"
        )
        print(f"\r{line}" if self.tty else line, end="" if self.tty else "\n", file=sys.stderr)
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.tty and self.done:
            print(file=sys.stderr)


def _clock(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    return (
        f"{minutes // 60}:{minutes % 60:02d}:{secs:02d}"
        if minutes >= 60
        else f"{minutes}:{secs:02d}"
    )


def local_cluster(workers: int | None = None):
    """A LocalCluster of ``workers`` single-threaded processes, all on 127.0.0.1.

    The workers' statistical profiler is off: it samples the running task's stack every 10 ms,
    which cost up to 15 % of the CPU time of an N = 150 simulation (benchmarks/
    campaign_throughput.py) and only feeds the dashboard's profile page. The event loop's
    housekeeping ticks (20 ms: a blocked-loop warning; 100 ms: the memory monitor) run at 1 s:
    each wake-up takes the GIL from the simulation's thread.
    """
    distributed = _distributed()
    import dask

    quiet_workers = {
        "distributed.worker.profile.enabled": False,
        "distributed.admin.tick.interval": "1s",
        "distributed.worker.memory.monitor-interval": "1s",
    }
    with dask.config.set(quiet_workers):  # read by the nannies when they start the workers
        return distributed.LocalCluster(
            n_workers=max(1, workers or os.cpu_count() or 1),
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",  # None would still bind :8787; HTTP stays local
            silence_logs=logging.CRITICAL,  # a heartbeat racing the close logged a traceback
        )


@contextlib.contextmanager
def shared_scheduler(workers: int, scheduler: str | None = None) -> Iterator[str | None]:
    """The scheduler address that several :func:`run_many` calls can share.

    ``scheduler`` as given; else a LocalCluster of ``workers`` processes for the duration of the
    ``with`` block; ``None`` for ``workers <= 1`` (callers then run in this process).
    """
    if scheduler is not None or workers <= 1:
        yield scheduler
        return
    with local_cluster(workers) as cluster:
        yield cluster.scheduler_address


def values_or_raise(results: list[Result], describe: Callable[[int], str]) -> list[Any]:
    """The values of ``results``; a failed one raises RuntimeError naming ``describe(index)``."""
    for result in results:
        if not result.ok:
            raise RuntimeError(f"{describe(result.index)}: {result.error}")
    return [result.value for result in results]


def run_many(
    function: Callable[[Any], Any],
    items: Iterable[Any],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    retries: int = 2,
    on_result: Callable[[Result], None] | None = None,
    connect_timeout: float = 20.0,
    stop: Callable[[Result], bool] | None = None,
) -> list[Result]:
    """``function(item)`` for every item on Dask; one :class:`Result` per item, in order.

    ``function`` must be picklable by reference (a module-level function). ``scheduler``: a
    ``tcp://HOST:PORT`` address, else a LocalCluster of ``workers`` processes (default: one per
    core) is started and closed. ``on_result(result)`` is called on this process as each run
    finishes (completion order), e.g. to store rows as they come. ``connect_timeout`` [s]: an
    unreachable ``scheduler`` raises ConnectionError after it. ``stop(result)`` True: the
    pending runs are cancelled, the finished ones returned (fewer Results than items). See the
    module doc.
    """
    items = list(items)
    if not items:
        return []
    distributed = _distributed()
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    cluster = None if scheduler else local_cluster(min(workers or os.cpu_count() or 1, len(items)))
    try:
        try:
            client = distributed.Client(scheduler or cluster, timeout=f"{connect_timeout}s")
        except (OSError, TimeoutError) as exc:
            raise ConnectionError(
                f"cannot reach the Dask scheduler at {scheduler}: {exc}"
            ) from None
        with client:
            return _gather(distributed, client, function, items, progress, retries, on_result, stop)
    finally:
        if cluster is not None:
            cluster.close()


def _gather(
    distributed, client, function, items, progress, retries, on_result, stop
) -> list[Result]:
    results: list[Result | None] = [None] * len(items)
    attempts = [1] * len(items)
    futures = {}
    for index, item in enumerate(items):
        future = client.submit(_attempt, function, item, pure=False)
        futures[future] = index
    bar = _Progress(len(items), progress)
    pending = distributed.as_completed(list(futures))
    try:
        for future in pending:
            index = futures.pop(future)
            if future.status == "finished":
                value, error, wall = future.result()
                result = Result(index, value, error, wall, attempts[index])
            elif attempts[index] <= retries:  # the wrapper itself failed: a lost worker
                attempts[index] += 1
                again = client.submit(_attempt, function, items[index], pure=False)
                futures[again] = index
                pending.add(again)
                continue
            else:
                result = Result(index, None, _future_error(future), math.nan, attempts[index])
            results[index] = result
            bar.update(result)
            if on_result is not None:
                on_result(result)
            if stop is not None and stop(result):
                client.cancel(list(futures), force=True)
                break
    except BaseException:
        client.cancel(list(futures), force=True)
        raise
    finally:
        bar.close()
    return [r for r in results if r is not None]


def _future_error(future) -> str:
    try:
        exc = future.exception(timeout=5)
    except Exception as exc_:  # cancelled: no exception object
        return error_text(exc_)
    return error_text(exc) if exc is not None else f"run ended as {future.status}"
