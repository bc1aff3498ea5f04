"""Run a blocking ``run(duration)`` on a daemon thread, re-raising its error on stop."""

from __future__ import annotations

import threading


class Background:
    """Mixin: :meth:`start` runs ``self.run(duration)`` on a thread; :meth:`stop` ends it.

    Subclasses define ``run(duration)`` (returning when ``self._stop`` is set) and
    ``close()`` (release sockets); ``stop()`` sets the event, joins, closes, and re-raises
    whatever ended the run abnormally (no silent death of a node or plant).
    """

    _thread_name = "mavlink"

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def run(self, duration: float | None = None) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def start(self, duration: float | None = None) -> None:
        if self._thread is not None:
            raise RuntimeError(f"{self._thread_name} already started")

        def target() -> None:
            try:
                self.run(duration)
            except BaseException as exc:  # re-raised by stop()
                self._error = exc

        self._thread = threading.Thread(target=target, name=self._thread_name, daemon=True)
        self._thread.start()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the run to end; True if it did."""
        if self._thread is not None:
            self._thread.join(timeout)
        return not self.running

    def stop(self) -> None:
        """Stop the run, close, and re-raise an error of the run."""
        self._stop.set()
        self.join()
        self.close()
        error, self._error = self._error, None
        if error is not None:
            raise error
