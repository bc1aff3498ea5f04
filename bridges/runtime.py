"""Bus-independent node machinery shared by the CAN and MAVLink bridges.

* :class:`Ticker`: ticks at a fixed rate on absolute deadlines ``t0 + k / rate`` of a monotonic
  clock, so sleeping late never accumulates into drift; late ticks are counted as overruns.
* :class:`Freshness`: the last sample of each named input with the time it arrived; an input
  older than its timeout reads as ``None`` (the controller then holds it for ``input_timeout``
  and falls back to its safe command, see :class:`ppc_embedded.VehicleController`).
* :class:`RealTimeDriver` / :class:`LockStepDriver`: who decides when tick k happens. Real time:
  a thread runs a :class:`Ticker`. Lock-step: the plant's sync message for tick k calls
  :meth:`LockStepDriver.sync`; time is then ``k / rate_hz`` exactly, so a run is deterministic
  and as fast as the computers allow. Both call the same ``on_tick(k, t)`` and expose ``now()``
  (the time base for :class:`Freshness`) and ``lateness`` (of the current tick, for the
  watchdog of :class:`bridges.service.NodeService`).
* :class:`Shutdown`: a stop event set by SIGINT/SIGTERM or by a caller, and an ordered list of
  clean-up callbacks run once in reverse order of registration.
* :func:`startup_check`: the verdict record of ``ppc check`` before a node starts; refuse
  (default) or warn.

Nothing here knows about CAN or MAVLink; everything is injectable (clock, sleep) for tests.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import FrameType
from typing import Protocol

__all__ = [
    "CHECK_POLICIES",
    "Driver",
    "Freshness",
    "LockStepDriver",
    "RealTimeDriver",
    "Shutdown",
    "TickHandler",
    "Ticker",
    "add_check_arguments",
    "startup_check",
]

TickHandler = Callable[[int, float], None]
"""``on_tick(k, t)``: tick number k >= 0 and its time t [s] since the driver started."""


class Ticker:
    """Absolute-deadline ticker: tick k is due at ``t0 + k * period`` of ``clock``.

    :meth:`wait` sleeps until the next deadline. When a tick is already late by a whole period or
    more, the missed deadlines are skipped (counted in :attr:`overruns`) instead of being run in
    a burst, and the phase of the grid is kept: no drift, however late a tick was.
    """

    def __init__(
        self,
        rate_hz: float,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.clock = clock
        self.sleep = sleep
        self.t0 = clock()
        self.tick = -1  #: the last tick returned by wait(); -1 before the first
        self.overruns = 0  #: deadlines skipped because the caller was late

    def deadline(self, k: int) -> float:
        """The clock time at which tick ``k`` is due."""
        return self.t0 + k * self.period

    def wait(self) -> int:
        """Sleep until the next tick's deadline and return its number k."""
        k = self.tick + 1
        now = self.clock()
        late = now - self.deadline(k)
        if late >= self.period:
            skipped = int(late * self.rate_hz)
            self.overruns += skipped
            k += skipped
        remaining = self.deadline(k) - now
        if remaining > 0:
            self.sleep(remaining)
        self.tick = k
        return k

    def time(self, k: int) -> float:
        """Nominal time of tick ``k`` since ``t0``."""
        return k * self.period


@dataclass
class _Sample:
    value: float
    stamp: float


class Freshness:
    """Last sample per input with its arrival time; older than the input's timeout reads None.

    ``update`` may be called from a receive thread while ``get`` is called from the tick thread:
    each sample is replaced as one object, so a reader sees either the old or the new sample.
    """

    def __init__(self, timeouts: Mapping[str, float]) -> None:
        for name, timeout in timeouts.items():
            if not (math.isfinite(timeout) and timeout >= 0):
                raise ValueError(f"timeout of {name!r} must be finite and >= 0, got {timeout!r}")
        self.timeouts = dict(timeouts)
        self._samples: dict[str, _Sample | None] = dict.fromkeys(self.timeouts)

    def update(self, name: str, value: float | None, stamp: float) -> None:
        """Record a sample of ``name`` at ``stamp``; ``None`` (an invalid reading) clears it."""
        if name not in self._samples:
            raise KeyError(f"unknown input {name!r} (known: {', '.join(self.timeouts)})")
        self._samples[name] = None if value is None else _Sample(value, stamp)

    def get(self, name: str, now: float) -> float | None:
        """The sample of ``name`` if it is at most its timeout old at ``now``, else None."""
        sample = self._samples[name]
        if sample is None or now - sample.stamp > self.timeouts[name]:
            return None
        return sample.value

    def age(self, name: str, now: float) -> float:
        """Seconds since the last valid sample of ``name`` (inf if none yet)."""
        sample = self._samples[name]
        return math.inf if sample is None else now - sample.stamp

    def stale(self, now: float) -> list[str]:
        """Names of the inputs that currently read as None."""
        return [name for name in self.timeouts if self.get(name, now) is None]

    def clear(self) -> None:
        """Forget every sample (e.g. after a restart)."""
        for name in self._samples:
            self._samples[name] = None


class Driver(Protocol):
    """What a node needs from its time source."""

    rate_hz: float

    def now(self) -> float:
        """Current time [s] in the driver's time base (the one ticks are stamped in)."""
        ...

    def start(self) -> None: ...

    def stop(self) -> None: ...


class RealTimeDriver:
    """Runs ``on_tick(k, t)`` on a thread at ``rate_hz`` with a :class:`Ticker`.

    ``t = k / rate_hz`` (the nominal tick time since start, so ``t`` never jitters); ``now()``
    is the monotonic clock since start. An exception in ``on_tick`` stops the driver and is
    re-raised by :meth:`stop` (no silent death of the control loop).
    """

    def __init__(
        self,
        rate_hz: float,
        on_tick: TickHandler,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
        name: str = "tick",
    ) -> None:
        self.rate_hz = float(rate_hz)
        self.on_tick = on_tick
        self.clock = clock
        self._sleep = sleep
        self._name = name
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.ticker: Ticker | None = None
        #: how late [s] the current tick started after the deadline that followed the previous
        #: tick (a whole period or more: deadlines were missed and skipped)
        self.lateness = 0.0

    def now(self) -> float:
        return self.clock() - self.ticker.t0 if self.ticker else 0.0

    @property
    def overruns(self) -> int:
        """Deadlines skipped so far because a tick ran late."""
        return self.ticker.overruns if self.ticker else 0

    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError("driver already started")
        # Default sleep waits on the stop event, so stop() interrupts a long period at once.
        self.ticker = Ticker(self.rate_hz, clock=self.clock, sleep=self._sleep or self._stop.wait)
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        ticker = self.ticker
        assert ticker is not None
        try:
            while not self._stop.is_set():
                due = ticker.deadline(ticker.tick + 1)  # before wait() skips missed deadlines
                k = ticker.wait()
                if self._stop.is_set():
                    break
                self.lateness = self.clock() - due
                self.on_tick(k, ticker.time(k))
        except BaseException as exc:  # re-raised in stop()
            self._error = exc

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stop(self) -> None:
        """Stop the thread (waits for the current tick to finish); re-raise its exception."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        error, self._error = self._error, None
        if error is not None:
            raise error


class LockStepDriver:
    """Ticks when the plant says so: :meth:`sync` (k) runs ``on_tick(k, k / rate_hz)``.

    ``now()`` is ``k / rate_hz`` while tick k runs and ``(k + 1) / rate_hz`` after it: inputs
    that arrive between sync k and sync k+1 are stamped with tick k+1's time, so
    :class:`Freshness` ages count whole ticks. A sync that is not newer than the last one is
    ignored (counted in :attr:`stale_syncs`): a repeated or reordered sync never runs a tick
    twice. Before the first sync ``now()`` is 0, so samples received before a node joins a
    running plant are stale at its first tick. As with :class:`RealTimeDriver`, an exception in
    ``on_tick`` stops the driver (``running`` becomes False, so a watchdog sees it) and is
    re-raised by :meth:`stop`.
    """

    def __init__(self, rate_hz: float, on_tick: TickHandler) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.on_tick = on_tick
        self.last_tick = -1
        self.stale_syncs = 0
        self.lateness = 0.0  #: always 0: a tick runs when its sync arrives, it cannot be late
        self._running = False
        self._now = 0.0
        self._error: BaseException | None = None

    def now(self) -> float:
        return self._now

    def start(self) -> None:
        self._running = True

    def stop(self) -> None:
        """Stop ticking; re-raise the exception that stopped a tick, if any."""
        self._running = False
        error, self._error = self._error, None
        if error is not None:
            raise error

    @property
    def running(self) -> bool:
        return self._running

    def sync(self, k: int) -> bool:
        """Run tick ``k`` now (called by the receiver of the plant's sync). True if it ran."""
        if not self._running:
            return False
        if k <= self.last_tick:
            self.stale_syncs += 1
            return False
        self.last_tick = k
        t = k / self.rate_hz
        self._now = t
        try:
            self.on_tick(k, t)
        except BaseException as exc:  # the control loop died: stop, and tell stop()'s caller
            self._error = exc
            self._running = False
            raise
        finally:
            self._now = (k + 1) / self.rate_hz
        return True


class Shutdown:
    """A stop event plus clean-up callbacks, run once, last registered first.

    ``install_signals()`` makes SIGINT and SIGTERM set the event (main thread only), so a node
    under systemd stops cleanly: the loop sees :attr:`requested`, then :meth:`close` runs the
    callbacks (stop ticking, stop the notifier, send a last safe command, close the bus).
    A failing callback does not prevent the others from running; the first error is re-raised.
    """

    def __init__(self) -> None:
        self.event = threading.Event()
        self._callbacks: list[Callable[[], object]] = []
        self._closed = False
        self._lock = threading.Lock()

    @property
    def requested(self) -> bool:
        return self.event.is_set()

    def request(self, *_: object) -> None:
        """Ask everything to stop (usable as a signal handler)."""
        self.event.set()

    def install_signals(self) -> None:
        def handler(signum: int, frame: FrameType | None) -> None:
            self.request()

        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, handler)

    def wait(self, timeout: float | None = None) -> bool:
        """Block until stop is requested (or ``timeout``); True if it was requested."""
        return self.event.wait(timeout)

    def on_close(self, callback: Callable[[], object]) -> None:
        """Register a clean-up callback."""
        self._callbacks.append(callback)

    def close(self) -> None:
        """Request stop and run the callbacks once, in reverse order."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self.request()
        first: BaseException | None = None
        for callback in reversed(self._callbacks):
            try:
                callback()
            except BaseException as exc:
                first = first or exc
        if first is not None:
            raise first


CHECK_POLICIES = ("refuse", "warn")


def add_check_arguments(parser) -> None:
    """The start-up check options shared by the nodes (see :func:`startup_check`)."""
    parser.add_argument(
        "--check",
        choices=CHECK_POLICIES,
        default="refuse",
        help="what to do without an OK `ppc check` verdict record for exactly this config "
        "(default refuse)",
    )
    parser.add_argument(
        "--check-simulate",
        action="store_true",
        help="run `ppc check` here first and record an OK verdict (needs the sim extra; "
        "minutes on a Pi)",
    )


def startup_check(config, policy: str = "refuse", simulate: bool = False, log=None) -> bool:
    """The start-up gate: an OK verdict record of ``ppc check`` for this exact config and rate.

    The record beside the YAML (:mod:`ppc_embedded.verdict`) is verified in milliseconds without
    numpy; a missing, stale (config changed, other rate, other library version) or NO record
    refuses the start (False). ``simulate`` first runs the full ``ppc check`` in-process and
    writes the record when the verdict is OK. ``policy="warn"`` starts anyway.
    """
    import logging

    from ppc_embedded.verdict import verify_verdict

    log = log or logging.getLogger(__name__)
    if simulate:
        _check_and_record(config, log)
    verdict = verify_verdict(config)
    if verdict.ok:
        log.info("check: %s", verdict.message)
        return True
    log.error("check: %s", verdict.message)
    if policy == "warn":
        log.warning("check: no OK verdict; starting anyway (--check warn)")
        return True
    log.error("check: refusing to start (--check warn overrides)")
    return False


def _check_and_record(config, log) -> None:
    """``ppc check`` with its defaults, in-process; an OK verdict is recorded beside the YAML."""
    from ppc_embedded.sim.check import check_config
    from ppc_embedded.verdict import write_verdict

    report = check_config(config)
    for reason in report.reasons:
        log.error("check: %s", reason)
    if report.ok:
        path = write_verdict(
            config,
            ok=True,
            rate_hz=report.rate_hz,
            margins=[run["margin"] for run in report.simulated],
            seeds=[run["seed"] for run in report.simulated],
            evidence=f"ppc check, {len(report.simulated)} seeds (node --check-simulate)",
        )
        log.info("check: OK, recorded in %s", path)
