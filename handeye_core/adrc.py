"""The per-axis ADRC of the paper: fal (eq. 13) and the controller of eq. 12.

One :class:`AdrcAxis` controls one image axis. Its state is plain floats so that a step costs
about a microsecond; the same equations vectorised over a batch live in ``batch.py``.

Discretisation (explicit Euler, step h, ``n`` substeps per camera frame with the measurement and
the target held). One substep, in this order:

1. derivatives from the current state and the previous output u:
   dz1 = -r fal(z1 - p*, α0, δ0);  ε0 = z2 - y;
   dz2 = z3 - b1 fal(ε0, α1, δ1) + Ĵ u;  dz3 = -b2 fal(ε0, α2, δ2)
2. z += h dz (all three at once);
3. NLSEF from the updated state: ε1 = z1 - z2;  u0 = k0 fal(ε1, α, δ);  u = u0 - z3 / Ĵ.

The u of the last substep is the command held until the next frame.
"""

from __future__ import annotations

from dataclasses import dataclass

from .params import AxisGains


def fal(e: float, alpha: float, delta: float) -> float:
    """Han's fal (eq. 13): |e|^α sign(e) outside ±δ, the line e / δ^(1-α) inside (δ > 0)."""
    if e > delta:
        return e**alpha
    if e < -delta:
        return -((-e) ** alpha)
    return e / delta ** (1.0 - alpha)


@dataclass
class AdrcAxis:
    """State (z1, z2, z3, u) and gains of the ADRC of one image axis."""

    gains: AxisGains
    z1: float = 0.0  # TD output: the smoothed target, px
    z2: float = 0.0  # ESO estimate of the image position, px
    z3: float = 0.0  # ESO estimate of the total disturbance a(t), px/s
    u: float = 0.0  # command, mm/s

    def __post_init__(self) -> None:
        self.set_gains(self.gains)

    def set_gains(self, gains: AxisGains) -> None:
        """Use new gains from the next update on; the state carries over."""
        self.gains = gains
        g = gains
        # Precompute the linear-zone slopes δ^(α-1): they only change with the gains.
        self._k = (g.r, g.alpha0, g.delta0, g.delta0 ** (g.alpha0 - 1.0),
                   g.b1, g.alpha1, g.delta1, g.delta1 ** (g.alpha1 - 1.0),
                   g.b2, g.alpha2, g.delta2, g.delta2 ** (g.alpha2 - 1.0),
                   g.k0, g.alpha, g.delta, g.delta ** (g.alpha - 1.0), g.j_hat)

    def reset(self, y: float) -> None:
        """Start at rest on the measurement y: z1 = z2 = y, z3 = 0, u = 0."""
        self.z1 = self.z2 = y
        self.z3 = self.u = 0.0

    def update(self, ref: float, y: float, h: float, substeps: int = 1) -> float:
        """Advance the controller by ``substeps`` Euler steps of h seconds; return u, mm/s."""
        r, a0, d0, s0, b1, a1, d1, s1, b2, a2, d2, s2, k0, a, d, s, jh = self._k
        z1, z2, z3, u = self.z1, self.z2, self.z3, self.u
        for _ in range(substeps):
            # fal inlined: this is the hot loop of every run.
            e = z1 - ref
            f0 = e**a0 if e > d0 else (-((-e) ** a0) if e < -d0 else e * s0)
            e = z2 - y
            f1 = e**a1 if e > d1 else (-((-e) ** a1) if e < -d1 else e * s1)
            f2 = e**a2 if e > d2 else (-((-e) ** a2) if e < -d2 else e * s2)
            z1, z2, z3 = z1 - h * r * f0, z2 + h * (z3 - b1 * f1 + jh * u), z3 - h * b2 * f2
            e = z1 - z2
            f = e**a if e > d else (-((-e) ** a) if e < -d else e * s)
            u = k0 * f - z3 / jh
        self.z1, self.z2, self.z3, self.u = z1, z2, z3, u
        return u
