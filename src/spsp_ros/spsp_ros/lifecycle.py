"""The executor the swarm's nodes spin (the ROS layer): rclpy's EventsExecutor where available.

A tick of N robots moves N(N-1) semantic vectors through Python callbacks. rclpy's classic
SingleThreadedExecutor rebuilds a wait set in Python for every callback it runs; the events
executor (rclpy >= 7.1, `rclpy.experimental`) dispatches from C++ queues. `SPSP_EXECUTOR=single`
selects the classic one, for comparison (`bench/swarm_latency.py --executor`) or should the
experimental one misbehave on some install.

Spin it with `spin_until`: the events executor's own `spin()` (rclpy 7.1.6) ran no callbacks
here and ignored SIGINT, while its `spin_once` works and returns to Python for signals.

A node's teardown is bounded (`TEARDOWN_S`, `exit_after`). Fast DDS 2.14.5 can livelock while
it deletes the DDS participant when peers leave at the same moment (the swarm launcher stops
every process at once): the main thread spins in `DomainParticipant::set_listener(nullptr)`,
holding the GIL, while a receive thread, in the discovery callback for a leaving peer's reader,
waits on a mutex. Seen in about 1 of 300 fake_robot stops, never ending by itself (watched for
70 s, at 60-70 % CPU); SIGINT and SIGTERM cannot reach Python then, so the launcher ended it
with SIGKILL ("fake_robot_0 exited with -9").
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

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
TEARDOWN_S = 5.0  # the most a node's teardown may take before its process just ends


class _TimeSpec(ctypes.Structure):
    _fields_ = [("sec", ctypes.c_long), ("nsec", ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [("interval", _TimeSpec), ("value", _TimeSpec)]


class _SigEvent(ctypes.Structure):  # Linux `struct sigevent`, SIGEV_THREAD member (64 bytes)
    _fields_ = [
        ("value", ctypes.c_void_p),
        ("signo", ctypes.c_int),
        ("notify", ctypes.c_int),
        ("function", ctypes.c_void_p),
        ("attributes", ctypes.c_void_p),
        ("pad", ctypes.c_int * 8),
    ]


_SIGEV_THREAD, _CLOCK_MONOTONIC = 2, 1


def exit_after(seconds: float, status: int = 0) -> Callable[[], None]:
    """End this process with `status` in `seconds`, whatever it is doing then, unless the
    returned function is called first (it disarms the timer).

    A libc timer calls `_exit(status)` from a thread of its own, so that it fires even while
    the main thread holds the GIL inside a stuck C call (a Python thread could not run then).
    Standard streams are flushed now; nothing is flushed when it fires. Where libc has no POSIX
    timers nothing is armed.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        exit_now = ctypes.cast(libc._exit, ctypes.c_void_p).value
        create, settime, delete = libc.timer_create, libc.timer_settime, libc.timer_delete
    except (OSError, AttributeError):
        return lambda: None
    event = _SigEvent(status, 0, _SIGEV_THREAD, exit_now, None)  # value: _exit's argument
    timer = ctypes.c_void_p()
    if create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        return lambda: None
    whole = int(seconds)
    spec = _ITimerSpec(_TimeSpec(0, 0), _TimeSpec(whole, int((seconds - whole) * 1e9)))
    settime(timer, 0, ctypes.byref(spec), None)
    return lambda: delete(timer)


SLICE_S = 0.05  # the longest `spin_until` runs callbacks before it looks at its conditions


def spin_until(executor: Executor, done: Callable[[], bool] = lambda: False) -> None:
    """Run callbacks until `done()`, Ctrl-C / SIGTERM or shutdown, in slices of SLICE_S.

    The events executor runs a slice in C++ (`spin_until_future_complete` of a future that
    never completes): its `spin_once` returns to Python after every callback, which cost a
    policy node of a 24-robot swarm the Python loop's overhead 25 times a tick."""
    never = Future()
    while rclpy.ok() and not done() and not _STOP.is_set():
        if isinstance(executor, Executor):  # the classic one (SPSP_EXECUTOR=single)
            executor.spin_once(timeout_sec=SLICE_S)
        else:
            executor.spin_until_future_complete(never, timeout_sec=SLICE_S)


@contextmanager
def ros_node(
    program: str,
    make_node: Callable[[], Node],
    errors: tuple[type[Exception], ...] = (ValueError,),
    args: list[str] | None = None,
    on_stop: Callable[[Node, Executor], None] | None = None,
) -> Iterator[tuple[Node, Executor]]:
    """A node's process life: init, the node and its executor, then a clean shutdown.

    Ctrl-C and SIGTERM only set a flag that `spin_until` checks, so that no callback is cut
    short (the events executor would log a KeyboardInterrupt raised inside one as a fatal
    error) and the node is destroyed in order. One of `errors` (a bad parameter or file)
    prints one line naming `program` and exits 2, the code the swarm launcher reports.

    `on_stop(node, executor)`, if given, runs once when the node's life ends however it ends
    (the body returned, Ctrl-C or SIGTERM, an error raised while spinning), before the node is
    destroyed and while the context is valid: its last words, such as the bridge's zero
    velocities. It may publish and spin; signals meanwhile only set the flag again.

    The teardown after it (executor, node, context) gets `TEARDOWN_S`; a process still in it
    then ends (`exit_after`) with the status it was heading for (0 after a stop, 2 after one of
    `errors`): its work and its last words are done by then.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):  # before init: no window for a traceback
        signal.signal(sig, lambda *_: _STOP.set())
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = executor = None
    status = 1  # the exit status, should the teardown hang: 1 unless the life ends as planned
    try:
        node = make_node()
        executor = make_executor()
        executor.add_node(node)
        for hosted in getattr(node, "hosted", ()):  # a container's robots: their parameter
            executor.add_node(hosted)  # services answer too (node.destroy_node frees them)
        yield node, executor
        status = 0
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 0
    except errors as err:
        status = 2
        print(f"{program}: error: {err}", flush=True)
        raise SystemExit(2) from None
    finally:
        try:
            if on_stop is not None and executor is not None and rclpy.ok():
                with suppress(KeyboardInterrupt, ExternalShutdownException):
                    on_stop(node, executor)
        finally:
            disarm = exit_after(TEARDOWN_S, status)  # a DDS livelock must not hold the process
            try:
                if executor is not None:
                    executor.shutdown()  # releases the node's entities: destroy_node frees them
                if node is not None:
                    node.destroy_node()  # the DDS participant goes with the process's only node
                rclpy.try_shutdown()
            finally:
                disarm()
