"""Velocity from poses alone: a finite difference over a short window, low-pass filtered.

Motion capture gives positions; the policies also need velocities. A difference of consecutive
samples amplifies noise by 1/dt (5 mm of noise at 100 Hz is 0.7 m/s), so the difference spans
at least `window_s`, and an exponential filter (`alpha`: weight of the newest difference)
smooths what is left.
"""

from __future__ import annotations

import math
from collections import deque


class VelocityEstimator:
    def __init__(self, window_s: float = 0.1, alpha: float = 0.5, max_gap_s: float = 1.0) -> None:
        if window_s <= 0 or not 0 < alpha <= 1:
            raise ValueError(f"need window_s > 0 and 0 < alpha <= 1, got {window_s}, {alpha}")
        self.window_s, self.alpha, self.max_gap_s = window_s, alpha, max_gap_s
        self.samples: deque[tuple[float, float, float]] = deque()
        self.vx = self.vy = 0.0

    def reset(self) -> None:
        self.samples.clear()
        self.vx = self.vy = 0.0

    def update(self, t: float, x: float, y: float) -> str | None:
        """Add a pose sample (t in s); returns why it was refused, or None."""
        if not all(map(math.isfinite, (t, x, y))):
            return "non-finite pose"
        if self.samples:
            last_t = self.samples[-1][0]
            if t <= last_t:
                return f"stamp {t:.3f} s not after the previous {last_t:.3f} s"
            if t - last_t > self.max_gap_s:  # the robot was lost: start again from rest
                self.reset()
        self.samples.append((t, x, y))
        while len(self.samples) > 2 and t - self.samples[1][0] >= self.window_s:
            self.samples.popleft()  # keep the oldest sample at least window_s back
        t0, x0, y0 = self.samples[0]
        if t - t0 >= self.window_s:
            raw_x, raw_y = (x - x0) / (t - t0), (y - y0) / (t - t0)
            self.vx += self.alpha * (raw_x - self.vx)
            self.vy += self.alpha * (raw_y - self.vy)
        return None
