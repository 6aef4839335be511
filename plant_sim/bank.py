"""Many LTI processes of one order stepped together as arrays (a plant's worth of loops).

``LTIBank`` holds N processes ``num_j(s)/den_j(s)·e^{-s L_j}`` of the same order, each
discretised exactly as :class:`plant_sim.lti.LTIProcess` discretises it (zero-order hold,
fractional delay), and advances all of them in one step: the state update is one batched
matrix product, the delay lines one ring buffer. Each process's outputs equal those of its
own ``LTIProcess`` to rounding (~1e-15 relative; the sums are taken in another order).

Input policy as the single process: a step with any non-finite input raises
``ValueError`` before the state changes. Measurement noise, when asked for, is one
seeded normal draw per step for the whole bank.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from plant_sim.lti import LTIProcess


class LTIBank:
    """N processes; ``step(u) -> y`` (arrays of N) with u held over one period h."""

    def __init__(self, models: Sequence[tuple[Sequence[float], Sequence[float], float]],
                 h: float, noise_sigma: float | Sequence[float] = 0.0,
                 seed: int | None = None) -> None:
        if not models:
            raise ValueError("LTIBank: no processes")
        self.processes = [LTIProcess(num, den, delay, h) for num, den, delay in models]
        orders = {p.order for p in self.processes}
        if len(orders) != 1:
            raise ValueError(f"LTIBank: the processes must have one order, got orders "
                             f"{sorted(orders)}")
        self.n = len(self.processes)
        self.order = orders.pop()
        self.h = float(h)
        self.Phi = np.array([p.Phi for p in self.processes]).reshape(self.n, self.order,
                                                                      self.order)
        self.Gamma0 = np.array([p.Gamma0 for p in self.processes]).reshape(self.n, self.order)
        self.Gamma1 = np.array([p.Gamma1 for p in self.processes]).reshape(self.n, self.order)
        self.C = np.array([p.C for p in self.processes]).reshape(self.n, self.order)
        self.D = np.array([p.D for p in self.processes], dtype=float)
        self.delay_steps = np.array([p.delay_steps for p in self.processes], dtype=int)
        self._rows = np.arange(self.n)
        self._m = int(self.delay_steps.max()) + 1  # the ring holds u_{k-m} .. u_{k-1}
        self._hist = np.zeros((self.n, self._m))
        self._w = 0
        self._x = np.zeros((self.n, self.order))
        self._y = np.zeros(self.n)
        sigma = np.broadcast_to(np.asarray(noise_sigma, dtype=float), (self.n,))
        if not np.all(np.isfinite(sigma) & (sigma >= 0.0)):
            raise ValueError("LTIBank: noise_sigma must be finite and >= 0")
        self.noise_sigma = sigma.copy()
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self.reset(np.zeros(self.n))

    def reset(self, u0: Sequence[float] | np.ndarray) -> np.ndarray:
        """Each process at the steady state of its constant input (see ``LTIProcess``);
        returns the measured outputs."""
        u0 = np.broadcast_to(np.asarray(u0, dtype=float), (self.n,))
        if not np.all(np.isfinite(u0)):
            raise ValueError("LTIBank.reset: u0 must be finite")
        for j, p in enumerate(self.processes):
            p.reset(float(u0[j]))
            x, _ = p.get_state()
            self._x[j] = x
            self._y[j] = p.output
        self._hist[:] = u0[:, None]
        self._w = 0
        self._rng = np.random.default_rng(self._seed)
        return self._measured()

    def step(self, u: Sequence[float] | np.ndarray) -> np.ndarray:
        """Advance every process one period with its u held; the measured outputs."""
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n,) or not np.all(np.isfinite(u)):
            raise ValueError("LTIBank.step: u must be N finite numbers (state unchanged)")
        m, d, w = self._m, self.delay_steps, self._w
        ua = self._hist[self._rows, (w - d - 1) % m]
        ub = np.where(d >= 1, self._hist[self._rows, (w - d) % m], u)
        self._hist[:, w % m] = u
        self._w = w + 1
        if self.order:
            x = np.einsum("nij,nj->ni", self.Phi, self._x)
            x += self.Gamma1 * ua[:, None]
            x += self.Gamma0 * ub[:, None]
            self._x = x
            self._y = np.einsum("ni,ni->n", self.C, x) + self.D * ub
        else:
            self._y = self.D * ub
        return self._measured()

    @property
    def output(self) -> np.ndarray:
        """The noise-free outputs now."""
        return self._y.copy()

    def _measured(self) -> np.ndarray:
        if not self.noise_sigma.any():
            return self._y.copy()
        return self._y + self.noise_sigma * self._rng.standard_normal(self.n)

    def static_gains(self) -> np.ndarray:
        """P_j(0) of every process (inf for an integrating one)."""
        return np.array([p.static_gain for p in self.processes])


__all__ = ["LTIBank"]
