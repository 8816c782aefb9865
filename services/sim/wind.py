"""Wind: a steady mean plus a bounded Ornstein-Uhlenbeck gust per NED axis.

OU process dw = -w/tau dt + sigma sqrt(2/tau) dW, sampled exactly at the update period:
w_{k+1} = a w_k + sigma sqrt(1 - a^2) n_k with a = exp(-dt/tau), n_k ~ N(0, 1), then
clipped to +-gust_max (bounded). Between updates the gust is held.
"""
from __future__ import annotations

import math

import numpy as np

from services.sim.vehicle import WindConfig


class WindModel:
    """``wind_at(t_ns) -> (n, e, d)`` [m/s]; call with non-decreasing times."""

    def __init__(self, cfg: WindConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self._gust = [0.0, 0.0, 0.0]
        self._next_ns: int | None = None
        self._period_ns = int(round(cfg.update_period_s * 1e9))
        self._a = math.exp(-cfg.update_period_s / cfg.gust_time_constant_s)
        m = cfg.mean_ned_mps
        self._value: tuple[float, float, float] = (float(m[0]), float(m[1]), float(m[2]))

    def wind_at(self, t_ns: int) -> tuple[float, float, float]:
        if self.cfg.gust_std_mps <= 0.0:
            return self._value
        if self._next_ns is None:
            self._next_ns = t_ns
        while t_ns >= self._next_ns:
            self._advance()
            self._next_ns += self._period_ns
        return self._value

    def _advance(self) -> None:
        c = self.cfg
        n = self.rng.standard_normal(3)
        s = c.gust_std_mps * math.sqrt(1.0 - self._a * self._a)
        lim = c.gust_max_mps
        for i in range(3):
            g = self._a * self._gust[i] + s * float(n[i])
            self._gust[i] = max(-lim, min(lim, g))
        m = c.mean_ned_mps
        self._value = (m[0] + self._gust[0], m[1] + self._gust[1], m[2] + self._gust[2])
