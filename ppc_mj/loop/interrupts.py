"""Which KeyboardInterrupts are real. Ctrl-C raises KeyboardInterrupt wherever the main thread is, also
inside a controller's code, and a controller may raise one itself; only the first is the user's Ctrl-C.
While ``watched()`` holds, the testbed's own SIGINT handler records the signal before it raises, so an
interrupt that no signal preceded is the controller's. SIGTERM and SIGHUP raise ``Terminated`` (the
command line's handler), which is real by its type."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from ..errors import Terminated

_received: list[int] = []  # SIGINTs received while watched() holds, in this process


def _on_sigint(signum: int, frame: Any) -> None:
    _received.append(signum)
    raise KeyboardInterrupt


@contextmanager
def watched() -> Iterator[None]:
    """Record SIGINT while the block runs (Python's default handler else stays: one that a program set,
    or SIGINT ignored, is left as it is). Only the main thread receives signals; nested blocks share one
    record."""
    ours = threading.current_thread() is threading.main_thread() and \
        signal.getsignal(signal.SIGINT) is signal.default_int_handler
    if not ours:
        yield
        return
    _received.clear()
    signal.signal(signal.SIGINT, _on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def is_real(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt came from a signal to the testbed (SIGINT while watched, SIGTERM or SIGHUP
    through the command line), not from a controller's ``raise``."""
    return isinstance(exc, Terminated) or bool(_received)


def forget() -> None:
    """Start a new record (a controller's process: the testbed's signals are not its own)."""
    _received.clear()
