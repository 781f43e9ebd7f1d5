"""Ctrl-C and SIGTERM, the same way in every entry point (no heavy imports: the thin CLIs
install it before importing JAX).

Training (train.py, sweeps.run) treats a signal as a request to stop at the next safe point;
every other command (evaluate, rollout, export, report, transfer, bench) stops at once. Either
way the command ends with one line on stderr and exit 130, never a traceback (`command`).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

EXIT_INTERRUPTED = 130


class StopSignals:
    """SIGINT (Ctrl-C) and SIGTERM ask the loop to stop after the current evaluation, so a
    checkpoint is never interrupted half-way; a second one interrupts at once. With
    `immediate` (commands with no safe point to wait for) the first one interrupts at once.

    The handler only sets a flag until it must interrupt: a KeyboardInterrupt raised by
    Python's default handler can land in a garbage-collector callback (JAX registers one),
    where Python prints and drops it, and the run then went on to finish with exit 0. A
    KeyboardInterrupt dropped that way is delivered again (`_unraisable`). Entries nest:
    the thin CLIs install it at their very start, `command` and train_runs again, and the
    flag set early is seen later.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested: int | None = None  # the signal number asking to stop
        self.immediate = False
        self.log: Callable[[str], None] = print
        self._depth = 0
        self._previous: dict[int, Any] = {}
        self._previous_hook: Any = None
        # A re-delivered signal (`_unraisable`) may still be on its way when the outermost entry
        # exits: it is awaited and swallowed there, never left to the restored default handler
        # (which would end a command that already returned 130 by the signal itself).
        self._lock = threading.Lock()
        self._pending = False
        self._exiting = False

    def _handle(self, signum: int, frame: Any) -> None:
        redelivered, self._pending = self._pending, False
        if self._exiting and redelivered:
            return  # the stop it repeats was seen already
        if self.requested is not None or self.immediate:
            self.requested = self.requested or signum
            raise KeyboardInterrupt
        self.requested = signum
        name = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        self.log(f"{name}: stopping after the current evaluation ({name} again to stop now)")

    def _unraisable(self, unraisable: Any) -> None:
        """A KeyboardInterrupt raised inside a callback Python cannot propagate from: signal again
        from a helper thread, so the handler runs once that callback has returned."""
        if issubclass(unraisable.exc_type, KeyboardInterrupt) and self._depth > 0 and self.requested is not None:
            signum = self.requested

            def again() -> None:
                with self._lock:
                    if self._depth > 0 and not self._exiting:
                        self._pending = True
                        os.kill(os.getpid(), signum)

            threading.Timer(0.05, again).start()
            return
        (self._previous_hook or sys.__unraisablehook__)(unraisable)

    def __enter__(self) -> StopSignals:
        if self._depth == 0 and threading.current_thread() is threading.main_thread():
            self.requested = None  # signals reach only the main thread
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
            self._previous_hook, sys.unraisablehook = sys.unraisablehook, self._unraisable
        self._depth += 1
        return self

    def __exit__(self, *exc: object) -> None:
        if self._depth == 1:
            with self._lock:
                self._exiting = True
            deadline = time.monotonic() + 0.5
            while self._pending and time.monotonic() < deadline:
                time.sleep(0.005)  # the pending signal's handler runs here, and swallows it
        self._depth -= 1
        if self._depth == 0:
            self._exiting = False
            for s, previous in self._previous.items():
                signal.signal(s, previous if previous is not None else signal.SIG_DFL)
            if self._previous:
                sys.unraisablehook = self._previous_hook or sys.__unraisablehook__
            self._previous = {}
            self.immediate = False

    def raise_if_requested(self) -> None:
        if self.requested is not None:
            raise KeyboardInterrupt

    def early(self) -> None:
        """Installed before the heavy imports by a thin CLI: a signal then is remembered (quietly:
        nothing has started) and seen when the command starts."""
        self.log = lambda _: None
        self.__enter__()


STOP = StopSignals()


def command(prog: str, main: Callable[[], int], immediate: bool = True) -> int:
    """Run a command's `main` under STOP: a signal before or during it is exit 130 and one line on
    stderr. `immediate`: stop at once (False: the command's training loop stops at a safe point
    and says so itself)."""
    with STOP:
        try:
            STOP.raise_if_requested()  # one that came during the imports
            STOP.immediate = immediate
            if not immediate:
                STOP.log = print
            code = main()
            if code != EXIT_INTERRUPTED:
                STOP.raise_if_requested()  # asked to stop: the command did not finish as asked
            return code
        except KeyboardInterrupt:
            return _interrupted(prog)
        except Exception as error:
            # A C extension's module init turns an interrupt raised inside it into an ImportError
            # ("initialization failed", tensorstore's under orbax) caused by it: still the stop.
            if not _caused_by_interrupt(error):
                raise
            return _interrupted(prog)


def _interrupted(prog: str) -> int:
    STOP.immediate = False  # the line below must not be interrupted by a second signal
    name = "SIGTERM" if STOP.requested == signal.SIGTERM else "Ctrl-C"
    print(f"{prog}: interrupted ({name})", file=sys.stderr)
    return EXIT_INTERRUPTED


def _caused_by_interrupt(error: BaseException) -> bool:
    """Whether `error` was raised from, or while handling, a KeyboardInterrupt."""
    seen: set[int] = set()
    cause: BaseException | None = error
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return True
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return False
