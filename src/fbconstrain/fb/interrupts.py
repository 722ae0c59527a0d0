"""Stopping a checkpointed training run cleanly on SIGINT (Ctrl-C) or SIGTERM.

While the loop runs, a signal only sets a flag; the loop checkpoints at the step reached and raises
:class:`Interrupted`, so a resumed run continues from that step exactly.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Any, Iterator

#: Signals that stop a checkpointed run at the step reached, after a checkpoint there (a second one: at once).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """Training stopped by ``signum`` (SIGINT or SIGTERM) after checkpoint ``model_id`` was written at ``step``."""

    def __init__(self, signum: int, step: int, total: int, model_id: str | None):
        super().__init__(f"interrupted by {signal.Signals(signum).name} at step {step} of {total}")
        self.signum, self.step, self.total, self.model_id = signum, step, total, model_id

    @property
    def exit_code(self) -> int:
        """The shell's code for death by that signal: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + int(self.signum)


@contextlib.contextmanager
def deferred_stop(enabled: bool) -> Iterator[dict[str, int | None]]:
    """While training, SIGINT/SIGTERM only note the signal (the loop checkpoints and stops at the next step
    boundary); the same signal again raises :class:`KeyboardInterrupt` at once. Off the main thread (where Python
    cannot set handlers) and with ``enabled`` false, signals keep their handlers."""
    state: dict[str, int | None] = {"signum": None}
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield state
        return

    def note(signum: int, frame: Any) -> None:
        if state["signum"] == signum:  # pressed again: stop at once (the previous checkpoint stays whole)
            raise KeyboardInterrupt
        state["signum"] = state["signum"] or signum  # SIGINT then SIGTERM (or back): already stopping

    # a signal the process ignores stays ignored (``nohup``, a sweep's pool worker, which the driver stops
    # with SIGTERM)
    old = {s: signal.signal(s, note) for s in STOP_SIGNALS if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        yield state
    finally:
        for s, handler in old.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
