"""H-representation polytopes {z : H z <= h} and the set arithmetic the MPC needs.

Disturbance sets are kept as sums of linear images of centred boxes ("generators"), so
their support function is exact and cheap: h_{sum_g M_g B(r_g)}(c) = sum_g |c' M_g| r_g.
The Pontryagin difference {Hz <= h} - S = {Hz <= h - h_S(H_i)} is then exact too, and a
Minkowski sum of generator sets is the concatenation of their generators.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Generator:
    """M @ xi with xi_i independent in [-r_i, r_i], std s_i (for the stochastic case).

    m: (n, q) matrix; r: (q,) half-widths; s: (q,) standard deviations.
    """

    m: np.ndarray
    r: np.ndarray
    s: np.ndarray

    def mapped(self, t: np.ndarray) -> Generator:
        """The image t @ (this set)."""
        return Generator(t @ self.m, self.r, self.s)


@dataclass(frozen=True)
class GeneratorSet:
    """Minkowski sum of generators (a zonotope-like, centred, symmetric set)."""

    gens: tuple[Generator, ...] = field(default_factory=tuple)

    def mapped(self, t: np.ndarray) -> GeneratorSet:
        return GeneratorSet(tuple(g.mapped(t) for g in self.gens))

    def __add__(self, other: GeneratorSet) -> GeneratorSet:
        return GeneratorSet(self.gens + other.gens)

    def support(self, directions: np.ndarray) -> np.ndarray:
        """h(c) for each row c of directions (k, n) -> (k,)."""
        out = np.zeros(directions.shape[0])
        for g in self.gens:
            out += np.abs(directions @ g.m) @ g.r
        return out

    def sample(self, rng: np.random.Generator, n: int, vertices: bool = False) -> np.ndarray:
        """n points (n, dim): uniform per coordinate inside, or random vertices."""
        dim = self.gens[0].m.shape[0]
        out = np.zeros((n, dim))
        for g in self.gens:
            if vertices:
                xi = rng.choice([-1.0, 1.0], size=(n, g.r.size)) * g.r
            else:
                xi = rng.uniform(-1.0, 1.0, size=(n, g.r.size)) * g.r
            out += xi @ g.m.T
        return out


@dataclass(frozen=True)
class HPolytope:
    """{z : H z <= h}; H (k, n), h (k,)."""

    H: np.ndarray
    h: np.ndarray

    @staticmethod
    def box(lo: np.ndarray, hi: np.ndarray) -> HPolytope:
        n = lo.size
        return HPolytope(np.vstack([np.eye(n), -np.eye(n)]), np.concatenate([hi, -lo]))

    def pontryagin(self, s: GeneratorSet) -> HPolytope:
        """self - S (exact for H-rep minus a set with a known support function)."""
        return HPolytope(self.H, self.h - s.support(self.H))

    def contains(self, z: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(self.H @ z <= self.h + tol))

    def support(self, c: np.ndarray) -> float:
        """max c'z over the set (LP); -inf when empty."""
        from scipy.optimize import linprog  # scipy only where an LP runs (lean MPC node)
        res = linprog(-c, A_ub=self.H, b_ub=self.h, bounds=[(None, None)] * c.size,
                      method="highs")
        if res.status == 2:
            return -np.inf
        if res.status != 0:
            raise ValueError(f"support LP failed: {res.message}")
        return float(-res.fun)

    def is_empty(self, margin: float = 0.0) -> bool:
        """True when no point satisfies H z <= h - margin * ||H_i|| (Chebyshev-ball test)."""
        norms = np.linalg.norm(self.H, axis=1)
        n = self.H.shape[1]
        a = np.hstack([self.H, norms[:, None]])
        from scipy.optimize import linprog
        res = linprog(np.r_[np.zeros(n), -1.0], A_ub=a, b_ub=self.h,
                      bounds=[(None, None)] * n + [(0.0, None)], method="highs")
        return res.status != 0 or -res.fun < margin

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.H.shape[1]
        eye = np.eye(n)
        hi = np.array([self.support(eye[i]) for i in range(n)])
        lo = np.array([-self.support(-eye[i]) for i in range(n)])
        return lo, hi

    def without_redundant(self, tol: float = 1e-9) -> HPolytope:
        """Drop rows implied by the others (one LP per row)."""
        from scipy.optimize import linprog
        keep = np.ones(self.h.size, dtype=bool)
        for i in range(self.h.size):
            keep[i] = False
            others = HPolytope(self.H[keep], self.h[keep])
            res = linprog(-self.H[i], A_ub=others.H, b_ub=others.h,
                          bounds=[(None, None)] * self.H.shape[1], method="highs")
            if res.status != 0 or -res.fun > self.h[i] + tol:
                keep[i] = True
        return HPolytope(self.H[keep], self.h[keep])
