"""Ctrl-C and SIGTERM as a request to stop at the next safe point (no heavy imports: the
thin CLIs install it before importing JAX)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from typing import Any


class StopSignals:
    """SIGINT (Ctrl-C) and SIGTERM ask the loop to stop after the current evaluation, so a
    checkpoint is never interrupted half-way; a second one interrupts at once.

    The handler only sets a flag: a KeyboardInterrupt raised by Python's default handler can
    land in a garbage-collector callback (JAX registers one), where Python prints and drops
    it, and the run then went on to finish with exit 0. Entries nest: train.py installs it
    at its very start, train_runs again, and the flag set early is seen by the loop.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested: int | None = None  # the signal number asking to stop
        self.log: Callable[[str], None] = print
        self._depth = 0
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested is not None:
            raise KeyboardInterrupt
        self.requested = signum
        name = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        self.log(f"{name}: stopping after the current evaluation ({name} again to stop now)")

    def __enter__(self) -> StopSignals:
        if self._depth == 0 and threading.current_thread() is threading.main_thread():
            self.requested = None  # signals reach only the main thread
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        self._depth += 1
        return self

    def __exit__(self, *exc: object) -> None:
        self._depth -= 1
        if self._depth == 0:
            for s, previous in self._previous.items():
                signal.signal(s, previous if previous is not None else signal.SIG_DFL)
            self._previous = {}

    def raise_if_requested(self) -> None:
        if self.requested is not None:
            raise KeyboardInterrupt


STOP = StopSignals()
