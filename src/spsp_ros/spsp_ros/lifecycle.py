"""The executor the swarm's nodes spin (the ROS layer): rclpy's EventsExecutor where available.

A tick of N robots moves N(N-1) semantic vectors through Python callbacks. rclpy's classic
SingleThreadedExecutor rebuilds a wait set in Python for every callback it runs; the events
executor (rclpy >= 7.1, `rclpy.experimental`) dispatches from C++ queues. `SPSP_EXECUTOR=single`
selects the classic one, for comparison (`bench/swarm_latency.py --executor`) or should the
experimental one misbehave on some install.

Spin it with `spin_until`: the events executor's own `spin()` (rclpy 7.1.6) ran no callbacks
here and ignored SIGINT, while its `spin_once` works and returns to Python for signals.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

KINDS = ("events", "single")


def make_executor() -> Executor:
    kind = os.environ.get("SPSP_EXECUTOR", "events")
    if kind not in KINDS:
        raise ValueError(f"SPSP_EXECUTOR must be one of {KINDS}, not {kind!r}")
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # an older rclpy: the classic executor does the same job
            pass
        else:
            return EventsExecutor()
    return SingleThreadedExecutor()


_STOP = threading.Event()  # set by SIGINT / SIGTERM in a `ros_node` process


def spin_until(executor: Executor, done: Callable[[], bool] = lambda: False) -> None:
    """Run callbacks until `done()`, Ctrl-C / SIGTERM or shutdown, in short slices."""
    while rclpy.ok() and not done() and not _STOP.is_set():
        executor.spin_once(timeout_sec=0.05)


@contextmanager
def ros_node(
    program: str,
    make_node: Callable[[], Node],
    errors: tuple[type[Exception], ...] = (ValueError,),
    args: list[str] | None = None,
) -> Iterator[tuple[Node, Executor]]:
    """A node's process life: init, the node and its executor, then a clean shutdown.

    Ctrl-C and SIGTERM only set a flag that `spin_until` checks, so that no callback is cut
    short (the events executor would log a KeyboardInterrupt raised inside one as a fatal
    error) and the node is destroyed in order. One of `errors` (a bad parameter or file)
    prints one line naming `program` and exits 2, the code the swarm launcher reports.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: _STOP.set())
    node = None
    try:
        node = make_node()
        executor = make_executor()
        executor.add_node(node)
        yield node, executor
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except errors as err:
        print(f"{program}: error: {err}", flush=True)
        raise SystemExit(2) from None
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
