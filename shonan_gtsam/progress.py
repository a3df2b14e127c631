"""Progress of a solve: what it is doing now, never quiet for long.

:func:`shonan_gtsam.solve` opens a :func:`reporting` scope; inside it the solvers mark their
phases with :func:`phase` ("solve", "component", "setup", "start", "optimize", "rounding",
"certificate", "escape"). The scope's ``on_phase`` callable receives a
:class:`~shonan_gtsam.result.PhaseRecord` when a phase begins, when it ends, and, from a
helper thread, after every :data:`HEARTBEAT_S` seconds without any record ("running", for
the innermost open phase): also while a factorization or an eigensolver runs in C++, which
releases the GIL. The scope's :meth:`Reporter.serialized` callbacks (LM iterations, levels)
share its lock, so no two callbacks of a solve ever run at once.
"""

from __future__ import annotations

import contextlib
import contextvars
import threading
import time
from dataclasses import dataclass

from .result import PhaseRecord

#: Seconds without a record after which the innermost open phase reports "running".
HEARTBEAT_S = 0.5

_CURRENT: contextvars.ContextVar[Reporter | None] = contextvars.ContextVar(
    "shonan_gtsam_progress", default=None
)


@dataclass
class Outcome:
    """What a phase found, set by its body: the ``outcome`` of its "end" record."""

    text: str = ""


class Reporter:
    """Delivers one solve's progress records, one at a time (module docstring)."""

    def __init__(self, on_phase=None, interval: float | None = None):
        self.on_phase = on_phase
        self.interval = HEARTBEAT_S if interval is None else interval
        self._lock = threading.RLock()
        self._open: list[tuple[str, str, float]] = []  # (phase, detail, began)
        self._last = time.perf_counter()
        self._stop: threading.Event | None = None
        self._thread: threading.Thread | None = None

    def serialized(self, callback):
        """``callback`` called under the reporter's lock (None stays None)."""
        if callback is None:
            return None

        def deliver(record):
            with self._lock:
                self._last = time.perf_counter()
                callback(record)

        return deliver

    @contextlib.contextmanager
    def phase(self, name: str, detail: str = ""):
        """A phase: "begin" now, "running" heartbeats, "end" (with the yielded
        :class:`Outcome`'s text) when the block completes; an exception ends it silently."""
        began = time.perf_counter()
        with self._lock:
            self._open.append((name, detail, began))
            self._emit(PhaseRecord(name, "begin", 0.0, detail))
            if self._thread is None:
                self._stop = threading.Event()
                self._thread = threading.Thread(
                    target=self._beat, args=(self._stop,), name="shonan-progress", daemon=True
                )
                self._thread.start()
        outcome = Outcome()
        try:
            yield outcome
        except BaseException:
            self._close(None)
            raise
        self._close(PhaseRecord(name, "end", time.perf_counter() - began, detail, outcome.text))

    def _emit(self, record: PhaseRecord) -> None:
        self._last = time.perf_counter()
        self.on_phase(record)

    def _close(self, record: PhaseRecord | None) -> None:
        """Close the innermost phase (reporting ``record``); the heartbeat stops with the
        outermost."""
        with self._lock:
            self._open.pop()
            if record is not None:
                self._emit(record)
            if self._open:
                return
            # The outermost phase started the heartbeat, so both are set until here.
            assert self._stop is not None and self._thread is not None
            self._stop.set()
            thread, self._stop, self._thread = self._thread, None, None
        thread.join()

    def _beat(self, stop: threading.Event) -> None:
        """The heartbeat: a "running" record of the innermost phase after every
        :attr:`interval` seconds without a record, until ``stop``."""
        wait = self.interval
        while not stop.wait(wait):
            with self._lock:
                if stop.is_set():  # the last phase closed while this waited
                    return
                now = time.perf_counter()
                wait = self._last + self.interval - now
                if wait <= 0:
                    name, detail, began = self._open[-1]
                    self._emit(PhaseRecord(name, "running", now - began, detail))
                    wait = self.interval


@contextlib.contextmanager
def reporting(reporter: Reporter):
    """Within the block, :func:`phase` reports to ``reporter``."""
    token = _CURRENT.set(reporter)
    try:
        yield reporter
    finally:
        _CURRENT.reset(token)


@contextlib.contextmanager
def phase(name: str, detail: str = ""):
    """A phase of the enclosing :func:`reporting` scope (nothing outside one, or without an
    ``on_phase``); yields an :class:`Outcome` whose text the "end" record carries."""
    reporter = _CURRENT.get()
    if reporter is None or reporter.on_phase is None:
        yield Outcome()
        return
    with reporter.phase(name, detail) as outcome:
        yield outcome
