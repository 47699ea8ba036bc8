"""Where a policy process's CPU goes, for bench/swarm_latency.py's breakdown of a tick.

A node given `stats_path` wraps its callbacks and the parts inside them (the observation, the
forward passes, publishing) with `CpuAccount.wrap`, which adds each call's CPU time on the
calling thread to its kind. At exit `write` records them beside the process's total CPU time
(every thread: Fast DDS's own threads too) and the main thread's, all from the first tick
(`mark`), so that what no wrapper saw
can be told apart: the executor taking and deserializing messages (main thread, outside the
callbacks) and the DDS threads (the rest of the process).
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

F = TypeVar("F", bound=Callable)


class CpuAccount:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.base: tuple[float, float, float, dict[str, float]] | None = None

    def mark(self) -> None:
        """Count from now (the first tick): start-up (imports, loading) is not a tick's."""
        if self.base is None:
            now = (time.monotonic(), time.process_time(), time.thread_time())
            self.base = (*now, dict(self.seconds))

    def wrap(self, kind: str, fn: F) -> F:
        def timed(*args, **kwargs):
            start = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[kind] += time.thread_time() - start
                self.calls[kind] += 1

        return timed  # type: ignore[return-value]

    def write(self, path: str | Path, **extra: object) -> None:
        """The CPU seconds since `mark` (nothing if it was never called: no tick played)."""
        if self.base is None:
            return
        wall, process, thread, seconds = self.base
        record = {
            "seconds": {k: v - seconds.get(k, 0.0) for k, v in self.seconds.items()},
            "process_cpu_s": time.process_time() - process,
            "main_thread_cpu_s": time.thread_time() - thread,
            "wall_s": time.monotonic() - wall,
            **extra,
        }
        Path(path).write_text(json.dumps(record))
