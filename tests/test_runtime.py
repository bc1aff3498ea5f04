"""bridges.runtime: ticker deadlines, freshness, drivers, shutdown (injected clocks, no sleeps)."""

from __future__ import annotations

import math
import threading

import pytest

from bridges.runtime import Freshness, LockStepDriver, RealTimeDriver, Shutdown, Ticker


class FakeClock:
    """A clock that only moves when slept on, or when the test moves it."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def test_ticker_keeps_absolute_deadlines_without_drift():
    clock = FakeClock()
    ticker = Ticker(100.0, clock=clock, sleep=clock.sleep)
    for k in range(1000):
        assert ticker.wait() == k
        clock.now += 0.003  # work takes 3 ms of the 10 ms period
    assert clock.now - ticker.t0 == pytest.approx(10.0 - 0.01 + 0.003)
    assert ticker.overruns == 0


def test_ticker_skips_and_counts_missed_deadlines():
    clock = FakeClock()
    ticker = Ticker(100.0, clock=clock, sleep=clock.sleep)
    ticker.wait()
    clock.now += 0.0355  # a tick that took 35.5 ms: deadlines 1 and 2 are gone, 3 is due
    assert ticker.wait() == 3 and ticker.overruns == 2
    assert clock.now == pytest.approx(100.0355)  # runs at once, no burst of 1 and 2
    assert ticker.wait() == 4 and clock.now == pytest.approx(ticker.deadline(4))


def test_ticker_rejects_bad_rates():
    for rate in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            Ticker(rate)


def test_freshness_times_out_and_recovers():
    inputs = Freshness({"front": 0.1, "speed": 0.05})
    assert inputs.get("front", 0.0) is None and inputs.stale(0.0) == ["front", "speed"]
    inputs.update("front", 4.0, 1.0)
    inputs.update("speed", 2.0, 1.0)
    assert inputs.get("front", 1.09) == 4.0 and inputs.get("speed", 1.09) is None
    assert inputs.stale(1.09) == ["speed"] and inputs.age("front", 1.09) == pytest.approx(0.09)
    assert inputs.get("front", 1.11) is None
    inputs.update("front", None, 1.2)  # an invalid reading clears the input
    assert inputs.get("front", 1.2) is None and inputs.age("front", 1.2) == math.inf
    inputs.update("speed", 3.0, 2.0)
    assert inputs.get("speed", 2.0) == 3.0
    inputs.clear()
    assert inputs.stale(2.0) == ["front", "speed"]
    with pytest.raises(KeyError):
        inputs.update("rear", 1.0, 0.0)
    with pytest.raises(ValueError):
        Freshness({"front": -1.0})


def test_lockstep_driver_runs_each_tick_once_in_tick_time():
    seen = []
    driver = LockStepDriver(50.0, lambda k, t: seen.append((k, t, driver.now())))
    assert not driver.sync(0)  # not started
    driver.start()
    assert driver.now() == 0.0
    assert driver.sync(0) and driver.sync(1)
    assert not driver.sync(1) and not driver.sync(0) and driver.stale_syncs == 2
    assert driver.sync(10)  # a node that missed ticks jumps, never replays them
    assert seen == [(0, 0.0, 0.0), (1, 0.02, 0.02), (10, 0.2, 0.2)]
    assert driver.now() == pytest.approx(11 / 50)
    driver.stop()
    assert not driver.running and not driver.sync(11)


def test_realtime_driver_ticks_and_stops():
    clock = FakeClock()
    ticks: list[tuple[int, float]] = []
    done = threading.Event()

    def on_tick(k: int, t: float) -> None:
        ticks.append((k, t))
        if k == 99:
            done.set()
            while not driver._stop.is_set():  # hold the thread until stop() is called
                threading.Event().wait(0.001)

    driver = RealTimeDriver(1000.0, on_tick, clock=clock, sleep=clock.sleep)
    driver.start()
    assert done.wait(30.0)
    driver.stop()
    assert [k for k, _ in ticks] == list(range(100))
    assert ticks[-1][1] == pytest.approx(0.099) and driver.overruns == 0
    with pytest.raises(RuntimeError):
        driver.start()


def test_realtime_driver_reraises_a_crash_of_the_loop():
    def on_tick(k: int, t: float) -> None:
        raise ZeroDivisionError("bug in the tick")

    driver = RealTimeDriver(1000.0, on_tick)
    driver.start()
    driver._thread.join(30.0)
    assert not driver.running
    with pytest.raises(ZeroDivisionError):
        driver.stop()


def test_shutdown_runs_callbacks_once_in_reverse_and_reports_errors():
    order: list[str] = []
    shutdown = Shutdown()
    shutdown.on_close(lambda: order.append("bus"))
    shutdown.on_close(lambda: 1 / 0)
    shutdown.on_close(lambda: order.append("node"))
    assert not shutdown.requested and not shutdown.wait(0.0)
    with pytest.raises(ZeroDivisionError):
        shutdown.close()
    assert order == ["node", "bus"] and shutdown.requested
    shutdown.close()
    assert order == ["node", "bus"]


def test_lockstep_tick_error_stops_the_driver_and_is_reraised():
    def broken(k: int, t: float) -> None:
        raise RuntimeError("controller bug")

    driver = LockStepDriver(100.0, broken)
    driver.start()
    with pytest.raises(RuntimeError, match="controller bug"):
        driver.sync(0)
    assert not driver.running  # a node's watchdog sees the dead loop
    assert driver.sync(1) is False
    with pytest.raises(RuntimeError, match="controller bug"):
        driver.stop()
    driver.stop()  # raised once only
