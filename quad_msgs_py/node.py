"""``run_node``: the one ``main()`` of every quad node process (see :mod:`quad_msgs_py.lifecycle`).

1. SIGINT/SIGTERM set a flag (:class:`~quad_msgs_py.lifecycle.StopSignals`), installed
   before anything else and unblocked then (the orchestrator spawns nodes with them blocked);
   with ``QUAD_START_GATE`` set, the process waits for that file first.
2. ``rclpy.init`` without rclpy's signal handlers: nothing shuts the context down behind
   the executor's back.
3. The node is built (a :class:`~quad_msgs_py.errors.QuadError`, e.g. a bad parameter or
   config file, is printed and exits 2), then spun in steps of at most ``SPIN_STEP_S`` until
   the flag is set: a signal is seen between two callbacks, within one step. The executor is
   :func:`default_executor`'s: rclpy's ``EventsExecutor`` where it works.
4. In order: ``on_stop(node, reason)``, its publications acknowledged (at most
   ``FLUSH_TIMEOUT_S``), executor shutdown, ``destroy_node``, context shutdown;
   exit 0, without finalising the interpreter (it only frees memory: 0.5-0.8 s under load).
   An exception out of a callback (a bug; the nodes guard their callbacks) is logged with its
   traceback, the node is torn down the same way, and the exit code is 1.
"""

from __future__ import annotations

import inspect
import math
import os
import sys
import time
import traceback
from collections.abc import Callable
from typing import TypeVar

import rclpy
from rclpy.duration import Duration
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from quad_msgs_py.errors import QuadError
from quad_msgs_py.lifecycle import (
    START_GATE_ENV,
    StopSignals,
    ignore_stop_signals,
    node_timing_line,
)

__all__ = [
    "SPIN_STEP_S",
    "run_node",
]


#: Longest wait of one spin step [s]: the bound on how long a signal waits to be seen
#: when no callback is ready.
SPIN_STEP_S = 0.05

N = TypeVar("N", bound=Node)

GATE_POLL_S = 0.01  # how often a gated node looks for its gate file [s]
#: at a stop, how long a node waits for its publications to be acknowledged [s]
FLUSH_TIMEOUT_S = 1.0

#: ``QUAD_EXECUTOR=single`` puts every node on rclpy's SingleThreadedExecutor (the fallback)
EXECUTOR_ENV = "QUAD_EXECUTOR"
#: ``QUAD_PROFILE_DIR=DIR``: each node process runs under cProfile and writes ``DIR/NAME.prof``
#: (``python -m pstats``) at its stop; how the nodes' per-message costs were found
PROFILE_ENV = "QUAD_PROFILE_DIR"


def _takes_message_info(callback: Callable[..., object]) -> bool:
    """rclpy's own test (``Subscription.callback``): a callback that cannot take one
    argument but takes two gets the message info too."""
    try:
        inspect.signature(callback).bind(object())
        return False
    except TypeError:
        return True


def flush_publications(node: Node, timeout_s: float) -> None:
    """Wait (at most ``timeout_s`` in all) until every matched subscriber has acknowledged
    each of ``node``'s reliable publications. A publisher destroyed with samples still
    unacknowledged loses them for a subscriber that lags (the recorder, behind a lockstep
    burst): the LQR stopped at the run-ending event took its last 2 commands with it."""
    deadline = time.monotonic() + timeout_s
    for pub in list(node.publishers):
        left = deadline - time.monotonic()
        if left <= 0.0:
            return
        try:
            pub.wait_for_all_acked(Duration(seconds=left))
        except Exception:  # a context already gone: nothing more can be delivered
            return


def default_executor(node: Node) -> Executor:
    """rclpy's ``EventsExecutor`` for ``node``, else the ``SingleThreadedExecutor``.

    The events executor (a C++ event queue, no wait set rebuilt per callback) costs a
    fraction of the wait-set executor per message: measured here, a publish-to-callback in
    one process 262 us against 3482 us, an empty ``spin_once`` 226 us against 820 us (loaded
    machine). Used only through ``spin_once`` (its ``spin()`` was seen to dispatch nothing and
    ignore SIGTERM), and not for a node with a callback that takes the message info (the
    recorder, the planner's request topic): in these wheels it raises ``SystemError: null
    argument to internal routine`` on the first such message. ``QUAD_EXECUTOR=single``
    forces the wait-set executor for every node.
    """
    wants_info = any(_takes_message_info(sub.callback) for sub in node.subscriptions)
    if wants_info or os.environ.get(EXECUTOR_ENV, "events") == "single":
        return SingleThreadedExecutor(context=node.context)
    return EventsExecutor(context=node.context)


def run_node(
    make_node: Callable[[], N],
    *,
    name: str,
    args: list[str] | None = None,
    make_executor: Callable[[], Executor] | None = None,
    on_stop: Callable[[N, str], None] | None = None,
    round_s: float = 0.0,
) -> int:
    """Build, spin and tear down one node; the process exit code (0 on SIGINT/SIGTERM).

    ``round_s`` > 0: executor rounds at least that far apart (wall time). For a node on the
    wait-set executor that only follows a lockstep stream (the planner, the recorder): each
    round rebuilds the wait set of every entity, and unpaced the node paid one per message;
    paced, its drained subscriptions take a whole burst per round, for at most ``round_s``
    more latency.
    """
    entered_s = time.time()
    stop = StopSignals().install()
    if stop.requested:  # a signal was pending since the spawn
        ignore_stop_signals()
        return 0
    gate = os.environ.get(START_GATE_ENV)
    while gate and not stop.requested and not os.path.exists(gate):
        stop.wait(GATE_POLL_S)  # imports done; the node is built once the gate opens
    gate_s = time.time()
    profile_dir = os.environ.get(PROFILE_ENV)
    profiler = None
    if profile_dir:
        import cProfile

        profiler = cProfile.Profile()
        profiler.enable()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: N | None = None
    executor: Executor | None = None
    code = 0
    try:
        try:
            if not stop.requested:  # building a node takes seconds on a loaded machine
                node = make_node()
        except QuadError as exc:  # a bad parameter or config file: say so, no traceback
            print(f"{name}: {exc}", file=sys.stderr, flush=True)
            code = 2
        if node is not None:
            # for the orchestrator's phase breakdown (quad bench run)
            print(node_timing_line(entered_s, time.time(), gate_s), file=sys.stderr, flush=True)
            executor = make_executor() if make_executor is not None else default_executor(node)
            executor.add_node(node)
            last_round_s = -math.inf
            while not stop.requested:
                if round_s > 0.0:
                    wait_s = last_round_s + round_s - time.monotonic()
                    if wait_s > 0.0 and stop.wait(wait_s):
                        break
                    last_round_s = time.monotonic()
                executor.spin_once(timeout_sec=SPIN_STEP_S)
                if not rclpy.ok():  # someone shut the context down on purpose
                    stop.request("shutdown")
    except Exception:
        print(f"{name}: a callback raised:\n{traceback.format_exc()}", file=sys.stderr, flush=True)
        code = 1
    finally:
        if node is not None and on_stop is not None:
            on_stop(node, stop.reason or "shutdown")
        if node is not None:
            flush_publications(node, FLUSH_TIMEOUT_S)
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        # from here the process only exits: a late signal must not turn that into -SIGTERM
        ignore_stop_signals()
        if profiler is not None and profile_dir:
            profiler.disable()
            os.makedirs(profile_dir, exist_ok=True)
            profiler.dump_stats(os.path.join(profile_dir, f"{name}.prof"))
    # Everything is torn down and flushed: leave without finalising the interpreter. What it
    # would do is free memory, and that took 0.5-0.8 s per node on a loaded machine (measured
    # from the end of this function to the exit the orchestrator sees: LQR 0.47, sim 0.57,
    # planner 0.81 s), which every `quad run` waited for before stopping the recorder. And a
    # daemon thread may still be inside native code (the planner's worker in IPOPT, which
    # cannot be interrupted): finalising under it can crash (seen: SIGSEGV, SIGABRT at exit).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
