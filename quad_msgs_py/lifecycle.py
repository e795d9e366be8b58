"""How a quad process stops: SIGINT and SIGTERM only set a flag (no rclpy here).

Why not rclpy's own handlers: ``rclpy.init`` installs C-level handlers that, on SIGINT or
SIGTERM, shut every context down *from another thread* (rclpy's deferred signal thread) and,
for SIGINT, chain to Python's handler, which raises ``KeyboardInterrupt`` at whatever
bytecode the main thread is running. The executor checks ``context.ok()`` and then builds a
wait set on the context, and a callback publishes on it; a shutdown that lands in between
makes ``spin()`` raise ``RCLError`` ("failed to initialize wait set: the given context is not
valid", "Failed to publish: publisher's context is invalid") instead of
``ExternalShutdownException``. The ros2/examples idiom (catch ``KeyboardInterrupt`` and
``ExternalShutdownException``) lets that ``RCLError`` through: a traceback and exit code 1, a
few times in a hundred stops under load. A ``KeyboardInterrupt`` raised inside
``destroy_node`` or during imports is another way out.

So a quad node initialises rclpy without signal handlers, and :class:`StopSignals` turns
SIGINT/SIGTERM into a flag that the node's spin loop checks between callbacks; the context is
shut down by the main thread after the node is destroyed, in order, and the process exits 0.

Signals that arrive before the handlers exist (while Python imports rclpy, numpy, CasADi:
seconds on a loaded machine) get the default action. :func:`stop_signals_blocked` closes that
window for processes the orchestrator starts: they are spawned with SIGINT and SIGTERM
blocked, the signal stays pending, and :meth:`StopSignals.install` unblocks it once the flag
handler is in place.
"""

from __future__ import annotations

import json
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

__all__ = [
    "STOP_SIGNALS",
    "StopSignals",
    "ignore_stop_signals",
    "stop_requested",
    "stop_signals_blocked",
]


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: A file a node process waits for before it joins the graph (quad_msgs_py.node.run_node):
#: the orchestrator starts every process at once, so their imports overlap, and the nodes
#: join once the recorder's subscriptions exist, so nothing they publish goes unrecorded
START_GATE_ENV = "QUAD_START_GATE"


#: set by the first stop asked of any :class:`StopSignals` of this process
_PROCESS_STOP = threading.Event()


def stop_requested() -> bool:
    """Whether this process has been asked to stop (by a signal or :meth:`StopSignals.request`):
    a callback that loops over a backlog (a drained subscription) ends its loop then."""
    return _PROCESS_STOP.is_set()


class StopSignals:
    """SIGINT/SIGTERM -> :attr:`requested`; the first signal's name is :attr:`reason`."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.reason: str | None = None
        self._previous: dict[int, Any] = {}

    def install(self) -> StopSignals:
        """Install the flag handlers (main thread only), then unblock the stop signals."""
        for sig in STOP_SIGNALS:
            self._previous[sig] = signal.signal(sig, self._handle)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
        return self

    def restore(self) -> None:
        """Put the handlers that were there before :meth:`install` back."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        self.request(signal.Signals(signum).name)

    def request(self, reason: str) -> None:
        """Ask for a stop (what a signal does); the first reason is kept."""
        if self.reason is None:
            self.reason = reason
        self._event.set()
        _PROCESS_STOP.set()

    @property
    def requested(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout_s: float) -> bool:
        """Sleep until a stop is requested or ``timeout_s`` has passed; True if requested."""
        return self._event.wait(timeout_s)


def ignore_stop_signals() -> None:
    """Ignore SIGINT/SIGTERM from here on: call it when the process is about to exit.

    Python's finalisation puts the default action back on every signal with a Python handler
    (not on ignored ones), so without this a stop signal that lands while the interpreter
    finalises (slow on a loaded machine; the orchestrator sends SIGTERM 5 s after SIGINT)
    kills a process that had already stopped cleanly, with -SIGTERM instead of 0.
    """
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


@contextmanager
def stop_signals_blocked() -> Iterator[None]:
    """Block SIGINT/SIGTERM in this thread meanwhile: children spawned inside inherit the mask.

    A signal sent to this process meanwhile is delivered when the block ends.
    """
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


#: the line a node process prints to its log once it is built (:func:`node_timing_line`)
NODE_TIMING_PREFIX = "quad-timing "


def node_timing_line(entered_s: float, ready_s: float, gate_s: float | None = None) -> str:
    """A node's start-up timing for the orchestrator's phase breakdown: the epoch seconds at
    which its ``main()`` was entered (interpreter started, modules imported), at which its
    start gate opened (``gate``, = entered without one) and at which the node was built
    (every publisher and subscription created)."""
    gate = entered_s if gate_s is None else gate_s
    return NODE_TIMING_PREFIX + json.dumps({"entered": entered_s, "gate": gate, "ready": ready_s})


def parse_node_timing(log_text: str) -> tuple[float, float, float] | None:
    """(entered, gate, ready) epoch seconds from a node's log (the last timing line)."""
    for line in reversed(log_text.splitlines()):
        if line.startswith(NODE_TIMING_PREFIX):
            try:
                body = json.loads(line[len(NODE_TIMING_PREFIX) :])
                entered = float(body["entered"])
                return entered, float(body.get("gate", entered)), float(body["ready"])
            except (ValueError, KeyError, TypeError):
                return None
    return None
