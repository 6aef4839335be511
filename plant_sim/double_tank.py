"""Nonlinear double tank: a pump fills the upper tank, which drains into the lower one.

States: the levels h₁ (upper) and h₂ (lower), in m.  Torricelli outflow q = a·√(2 g h)::

    A₁ dh₁/dt = k_p·sat(V) − a₁√(2 g h₁)
    A₂ dh₂/dt = a₁√(2 g h₁) − a₂√(2 g h₂) + q_load

- Pump: flow k_p·V with V saturated to [0, V_max] (a pump does not run backwards).
- Levels limited to [0, H]: water above the rim overflows and is lost (the upper tank's
  overflow does not reach the lower tank); an empty tank cannot drain further.
- ``q_load`` (m³/s) is an extra flow **into** the lower tank (positive = inflow, e.g. a
  second feed; negative = outflow, e.g. an opened tap).
- Integration: classical RK4 with a fixed number of substeps per sample period h (default
  ⌈h / 0.05 s⌉), the input held over the period (zero-order hold); the levels are clamped
  to [0, H] after each substep.  Fixed steps make every run bit-for-bit reproducible.

Default parameters, SI units, from the Quanser Coupled-Tanks laboratory process (user
manual values; the LTH double tank used in the paper's lab is of the same size class):
tank inside diameter 4.445 cm (A = π·0.022225² = 1.552·10⁻³ m²), both outlets of the
"medium" orifice diameter 0.47625 cm (3/16 in, a = 1.781·10⁻⁵ m²), pump flow constant
3.3 cm³/(s·V) = 3.3·10⁻⁶ m³/(s·V), tank height 30 cm, pump voltage 0…22 V, g = 9.81 m/s².
At h₂ = 15 cm the linearised time constants are ≈ 15 s each (tens of seconds, as in the lab).
"""

from __future__ import annotations

import math
from typing import NamedTuple

G = 9.81


class Levels(NamedTuple):
    """Tank levels in m."""

    upper: float
    lower: float


class DoubleTank:
    """The nonlinear double tank, stepped with period ``h`` (see the module docstring)."""

    def __init__(self, h: float = 0.1, *, tank_diameter: float = 0.04445,
                 outlet_diameter_upper: float = 0.0047625,
                 outlet_diameter_lower: float = 0.0047625, pump_gain: float = 3.3e-6,
                 v_max: float = 22.0, height: float = 0.30, g: float = G,
                 substeps: int | None = None) -> None:
        for name, v in (("h", h), ("tank_diameter", tank_diameter),
                        ("outlet_diameter_upper", outlet_diameter_upper),
                        ("outlet_diameter_lower", outlet_diameter_lower),
                        ("pump_gain", pump_gain), ("v_max", v_max), ("height", height),
                        ("g", g)):
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v) \
                    or v <= 0:
                raise ValueError(f"DoubleTank.{name}: must be a number > 0, got {v!r}")
        if substeps is None:
            substeps = max(1, math.ceil(h / 0.05 - 1e-9))
        if not isinstance(substeps, int) or isinstance(substeps, bool) or substeps < 1:
            raise ValueError(f"DoubleTank.substeps: must be an integer ≥ 1, got {substeps!r}")
        self.h = float(h)
        self.area = math.pi * tank_diameter ** 2 / 4          # A₁ = A₂ (m²)
        self.a1 = math.pi * outlet_diameter_upper ** 2 / 4    # outlet areas (m²)
        self.a2 = math.pi * outlet_diameter_lower ** 2 / 4
        self.pump_gain = float(pump_gain)
        self.v_max = float(v_max)
        self.height = float(height)
        self.g = float(g)
        self.substeps = substeps
        self._h1 = 0.0
        self._h2 = 0.0

    # ----------------------------------------------------------------- dynamics
    def pump_flow(self, u: float) -> float:
        """k_p·V with V saturated to [0, V_max] (m³/s)."""
        return self.pump_gain * min(max(u, 0.0), self.v_max)

    def _deriv(self, h1: float, h2: float, qin: float, qload: float) -> tuple[float, float]:
        k = 2.0 * self.g
        q1 = self.a1 * math.sqrt(k * h1) if h1 > 0.0 else 0.0
        q2 = self.a2 * math.sqrt(k * h2) if h2 > 0.0 else 0.0
        d1 = (qin - q1) / self.area
        d2 = (q1 - q2 + qload) / self.area
        H = self.height
        if (h1 >= H and d1 > 0.0) or (h1 <= 0.0 and d1 < 0.0):
            d1 = 0.0
        if (h2 >= H and d2 > 0.0) or (h2 <= 0.0 and d2 < 0.0):
            d2 = 0.0
        return d1, d2

    def step(self, u: float, load: float = 0.0) -> Levels:
        """Advance one period h with pump voltage u and load flow held; return the levels.

        ``ValueError`` (state unchanged) for a NaN or infinite u or load.
        """
        try:
            ok = math.isfinite(u) and math.isfinite(load)
        except TypeError:
            ok = False
        if not ok:
            raise ValueError(f"DoubleTank.step: u and load must be finite numbers, got "
                             f"{u!r}, {load!r} (state left unchanged)")
        qin = self.pump_flow(u)
        dt = self.h / self.substeps
        H = self.height
        h1, h2 = self._h1, self._h2
        f = self._deriv
        for _ in range(self.substeps):
            k11, k12 = f(h1, h2, qin, load)
            k21, k22 = f(h1 + 0.5 * dt * k11, h2 + 0.5 * dt * k12, qin, load)
            k31, k32 = f(h1 + 0.5 * dt * k21, h2 + 0.5 * dt * k22, qin, load)
            k41, k42 = f(h1 + dt * k31, h2 + dt * k32, qin, load)
            h1 += dt / 6.0 * (k11 + 2.0 * k21 + 2.0 * k31 + k41)
            h2 += dt / 6.0 * (k12 + 2.0 * k22 + 2.0 * k32 + k42)
            h1 = min(max(h1, 0.0), H)
            h2 = min(max(h2, 0.0), H)
        self._h1, self._h2 = h1, h2
        return Levels(h1, h2)

    @property
    def levels(self) -> Levels:
        return Levels(self._h1, self._h2)

    def set_levels(self, upper: float, lower: float) -> None:
        """Set the state (clamped to [0, H])."""
        self._h1 = min(max(float(upper), 0.0), self.height)
        self._h2 = min(max(float(lower), 0.0), self.height)

    def reset(self, u0: float = 0.0, load: float = 0.0) -> Levels:
        """Start at the steady state for constant u0 (and load)."""
        lv = self.steady_state(u0, load)
        self._h1, self._h2 = lv.upper, lv.lower
        return lv

    # ----------------------------------------------------------------- operating points
    def steady_state(self, u: float, load: float = 0.0) -> Levels:
        """Levels where the flows balance: a₁√(2gh₁) = k_p·V, a₂√(2gh₂) = a₁√(2gh₁) + q_load.

        A level whose balance lies above the rim stays at the rim (overflow); a lower tank
        whose net inflow is ≤ 0 is empty.
        """
        k = 2.0 * self.g
        qin = self.pump_flow(u)
        h1 = min((qin / self.a1) ** 2 / k, self.height)
        q1 = self.a1 * math.sqrt(k * h1)
        q2 = q1 + load
        h2 = 0.0 if q2 <= 0.0 else min((q2 / self.a2) ** 2 / k, self.height)
        return Levels(h1, h2)

    def voltage_for_level(self, level_lower: float) -> float:
        """Pump voltage whose steady state puts the lower tank at ``level_lower`` (no load)."""
        if not (isinstance(level_lower, int | float) and 0.0 < level_lower < self.height):
            raise ValueError(f"operating_level: must be a level in (0, {self.height}) m, "
                             f"got {level_lower!r}")
        q = self.a2 * math.sqrt(2.0 * self.g * level_lower)
        h1 = (q / self.a1) ** 2 / (2.0 * self.g)
        u = q / self.pump_gain
        if h1 >= self.height:
            raise ValueError(f"operating_level {level_lower} m: the upper tank would overflow "
                             f"(needs {h1:.3f} m > {self.height} m)")
        if u > self.v_max:
            raise ValueError(f"operating_level {level_lower} m: needs {u:.2f} V > "
                             f"v_max = {self.v_max} V")
        return u

    def linearise(self, u0: float, load: float = 0.0
                  ) -> dict[str, tuple[tuple[float, ...], tuple[float, ...], float]]:
        """True transfer functions from pump voltage to each level at the steady state of u0.

        (``load``: the constant load flow at the operating point, m³/s.)

        With c_i = a_i·g/√(2 g h_i) (the slope of the outflow, m²/s) and A the tank area::

            G_upper(s) = (k_p/A) / (s + c₁/A)
            G_lower(s) = (k_p c₁/A²) / ((s + c₁/A)(s + c₂/A))

        Returns ``{"level_upper": (num, den, 0.0), "level_lower": (num, den, 0.0)}``.
        ``ValueError`` if the operating point is not interior (a level at 0 or at the rim,
        or the pump saturated), where no linearisation exists.
        """
        if not 0.0 < u0 < self.v_max:
            raise ValueError(f"linearise: u0 must be inside (0, {self.v_max}) V, got {u0!r}")
        lv = self.steady_state(u0, load)
        if not (0.0 < lv.upper < self.height and 0.0 < lv.lower < self.height):
            raise ValueError(f"linearise: operating point {lv} is not inside the tanks")
        k = 2.0 * self.g
        c1 = self.a1 * self.g / math.sqrt(k * lv.upper)
        c2 = self.a2 * self.g / math.sqrt(k * lv.lower)
        A = self.area
        p1, p2 = c1 / A, c2 / A
        upper = ((self.pump_gain / A,), (1.0, p1), 0.0)
        lower = ((self.pump_gain * c1 / A ** 2,), (1.0, p1 + p2, p1 * p2), 0.0)
        return {"level_upper": upper, "level_lower": lower}


__all__ = ["G", "Levels", "DoubleTank"]
