"""A local stability certificate of the ADRC loop: fal() in a sector, a discrete Lur'e LMI.

What is certified, exactly. The model (:func:`adrc_model`) is the ADRC loop as the kernel steps it
about one equilibrium: a constant target at the hand's start pose, the TD, ESO and NLSEF of
laws/adrc.py per axis and per substep (explicit Euler, the same order), the hand over a
frame (its velocity lag and the kernel's hand steps, exact at the frame instants), the camera
linearised at the start pose (the true 2x2 image Jacobian over the driven axes, cross terms
included) and the measurement delay. Left out: the command limits (speed norm, workspace), the
camera's projection beyond its linearisation, and noise.

Each of the loop's 4 fal() per axis and substep (TD, ESO z2, ESO z3, NLSEF) is replaced by an
unknown function in its sector over |e| <= E (:func:`fal_sector`): fal(e) / e lies in
[max(E, δ)^(α-1), δ^(α-1)] for 0 < |e| <= E (α <= 1). A quadratic Lyapunov function per substep,
V_s(x) = x' P_s x (P_n = P_0: periodic over the frame), with multipliers τ >= 0 (the S-procedure)
makes the discrete Lur'e condition an LMI (:func:`solve`), solved with cvxpy and SCS. The solver's
answer is then checked in numpy (every P_s positive definite, every LMI matrix negative
definite, with a margin): only then is it a certificate. It says: as long as every fal() input
stays within ±E, V decreases every substep, so the equilibrium is locally exponentially stable;
and every state in the level set {V_0 <= c} (c from :func:`reach`, which keeps every fal() input
within E there) converges. ``reach_px`` is the largest image error of a start at rest (the
kernel's reset: z1 = z2 = y, z3 = u = 0, the hand still) inside that set.

The Ĵ factor range (:func:`certify`): one factor on both axes' controller.x/y.j_hat, on the
margins' grid (margins.RATIO), the boundary found by bisection from 1 outward on each side: the
LMI is feasible at ``lo`` and ``hi`` (and at every factor the bisection tried in between) and not
at the next grid value outside. Not claimed: that every factor between is feasible, stability
beyond the model (the limits, large errors), or anything about tracking a moving target.

The LADRC (:func:`ladrc_range`) is linear: its loop (frequency.ladrc_loop) is stable exactly when
its poles are inside the unit circle, for any error (with the limits left out), so its range needs
no E. IBVS and Broyden have no certificate here.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, get_args

import numpy as np

from .frequency import _hand_frame, nominal_jacobian
from .margins import FACTOR_END, RATIO
from .laws.ladrc import LadrcParams
from .params import JACOBIAN_MAX, Preset
from .sweep import with_values

AXES = ("x", "y")
#: The LADRC observer's discretisations (controller.ladrc.discretisation), compared side by side.
DISCRETISATIONS: tuple[str, ...] = get_args(
    LadrcParams.model_fields["discretisation"].annotation)
#: The fal()s of one axis and substep, in the order of eq. 12: (name, alpha key, delta key).
FALS = (("td", "alpha0", "delta0"), ("eso_z2", "alpha1", "delta1"),
        ("eso_z3", "alpha2", "delta2"), ("nlsef", "alpha", "delta"))
MARGIN = 1e-6  # the strictness demanded of the LMIs (P >= I): what makes SCS's answer strict
EPS = 1e-6  # SCS's tolerances (its answer is checked in numpy anyway)
MAX_ITERS = 10_000  # past it the LMI counts as not certified (SCS proves infeasibility slowly)
MAX_SUBSTEPS_DEFAULT = 200  # a periodic certificate of more substeps is refused (its size)


def fal_sector(alpha: float, delta: float, e_max: float) -> tuple[float, float]:
    """The sector [k1, k2] of fal(·, α, δ) over 0 < |e| <= e_max: fal(e)/e = δ^(α-1) inside ±δ
    and |e|^(α-1) outside, monotone in |e|, so its extremes are at |e| = δ and |e| = max(E, δ)."""
    a = delta ** (alpha - 1.0)
    b = max(e_max, delta) ** (alpha - 1.0)
    return min(a, b), max(a, b)


@dataclass
class LurieModel:
    """The loop over one frame as n substeps w_s = (x_s, φ_s) -> x_{s+1} = M_s w_s, with the
    fal() inputs v_s = C_s w_s (C_s strictly lower-triangular in φ_s: well posed) and each
    φ_s[i] = f_i(v_s[i]) in the sector [k1[i], k2[i]]. ``start`` maps an image error d (px, 2)
    to the state of a start at rest there."""

    m: list[np.ndarray]
    c: list[np.ndarray]
    k1: np.ndarray
    k2: np.ndarray
    start: np.ndarray
    names: list[str]
    nx: int

    @property
    def nphi(self) -> int:
        return len(self.k1)


def adrc_model(preset: Preset, e_max: float, factor: float = 1.0) -> LurieModel:
    """The ADRC loop of ``preset`` (module docstring), Ĵ scaled by ``factor``, its fal()s in
    their sectors over |e| <= e_max px."""
    c = preset.controller
    n = c.substeps
    h = preset.frame_dt_s / n
    d = preset.camera.delay_frames
    j = nominal_jacobian(preset)
    ha, hb = _hand_frame(preset)
    # state: per axis (z1, z2, z3, u) at 4a; hand (W, v) per driven axis at 8 + 2a; the delay
    # line p_{k-1} .. p_{k-d} per axis at 12 + d a
    nx = 12 + 2 * d
    nphi = 4 * len(AXES)
    eye = np.eye(nx + nphi)
    X = eye[:nx]  # rows: the state's coordinates as functions of w = (x, φ)
    PHI = eye[nx:]
    k1, k2, names = [], [], []
    for a, axis in enumerate(AXES):
        g = getattr(c, axis)
        for i, (name, ak, dk) in enumerate(FALS):
            lo, hi = fal_sector(getattr(g, ak), getattr(g, dk), e_max)
            k1.append(lo)
            k2.append(hi)
            names.append(f"{axis}.{name}")
    ms, cs = [], []
    for s in range(n):
        new = [row.copy() for row in X]
        v = np.zeros((nphi, nx + nphi))
        for a, axis in enumerate(AXES):
            g = getattr(c, axis)
            jh = g.j_hat * factor
            z1, z2, z3, u = (X[4 * a + k] for k in range(4))
            y = X[12 + d * a + d - 1] if d else j[a, 0] * X[8] + j[a, 1] * X[10]
            f0, f1, f2, f = (PHI[4 * a + k] for k in range(4))
            v[4 * a] = z1  # the TD's e = z1 - p* (p* = 0 here)
            v[4 * a + 1] = v[4 * a + 2] = z2 - y  # the ESO's ε0
            z1n = z1 - h * g.r * f0
            z2n = z2 + h * (z3 - g.b1 * f1 + jh * u)
            z3n = z3 - h * g.b2 * f2
            v[4 * a + 3] = z1n - z2n  # the NLSEF's ε1
            un = g.k0 * f - z3n / jh
            new[4 * a], new[4 * a + 1], new[4 * a + 2], new[4 * a + 3] = z1n, z2n, z3n, un
        if s == n - 1:  # the frame ends: the hand moves on the command, the delay line shifts
            for a in range(2):
                w_, vel = X[8 + 2 * a], X[9 + 2 * a]
                ua = new[4 * a + 3]
                new[8 + 2 * a] = ha[0, 0] * w_ + ha[0, 1] * vel + hb[0, 0] * ua
                new[9 + 2 * a] = ha[1, 0] * w_ + ha[1, 1] * vel + hb[1, 0] * ua
                if d:
                    new[12 + d * a] = j[a, 0] * X[8] + j[a, 1] * X[10]
                    for k in range(1, d):
                        new[12 + d * a + k] = X[12 + d * a + k - 1]
        ms.append(np.vstack(new))
        cs.append(v)
    # a start at rest at image error dp: z1 = z2 = y = dp, z3 = u = 0, W = J^-1 dp, v = 0, the
    # delay line full of dp
    start = np.zeros((nx, 2))
    jinv = np.linalg.inv(j)
    for a in range(2):
        start[4 * a, a] = start[4 * a + 1, a] = 1.0
        start[8 + 2 * a] = jinv[a]
        for k in range(d):
            start[12 + d * a + k, a] = 1.0
    return LurieModel(ms, cs, np.array(k1), np.array(k2), start, names, nx)


def _sector_forms(model: LurieModel, s: int) -> list[np.ndarray]:
    """Q_i with w' Q_i w = (φ_i - k1 v_i)(k2 v_i - φ_i) >= 0 in the sector."""
    out = []
    for i in range(model.nphi):
        e = np.eye(model.nx + model.nphi)[model.nx + i]
        cv = model.c[s][i]
        a, b = e - model.k1[i] * cv, model.k2[i] * cv - e
        q = np.outer(a, b)
        out.append(0.5 * (q + q.T))
    return out


@dataclass
class Solved:
    """One LMI's outcome: feasible (checked in numpy), and the P_s, τ_s when it is."""

    feasible: bool
    status: str
    p: list[np.ndarray] = field(default_factory=list)
    worst_eig: float = math.nan  # the largest eigenvalue of the LMI matrices (< 0 when checked)
    solve_s: float = 0.0


def _check(model: LurieModel, p: list[np.ndarray], tau: list[np.ndarray]) -> float:
    """The largest eigenvalue over every substep's M' P+ M - blk(P) + Σ τ Q, relative to the
    size of P; negative (with every P positive definite) is a certificate."""
    n = len(model.m)
    worst = -math.inf
    for s in range(n):
        if np.min(np.linalg.eigvalsh(p[s])) <= 0:
            return math.inf
        pn = p[(s + 1) % n]
        m = model.m[s]
        blk = np.zeros((model.nx + model.nphi,) * 2)
        blk[:model.nx, :model.nx] = p[s]
        lmi = m.T @ pn @ m - blk + sum(t * q for t, q in zip(tau[s], _sector_forms(model, s)))
        scale = max(np.max(np.abs(np.linalg.eigvalsh(p[s]))), 1.0)
        worst = max(worst, float(np.max(np.linalg.eigvalsh(0.5 * (lmi + lmi.T)))) / scale)
    return worst


def linear_map(model: LurieModel, slopes: np.ndarray) -> np.ndarray:
    """The frame map x -> x+ with every fal() replaced by the line of its slope (slopes[i])."""
    a = np.eye(model.nx)
    k = np.diag(slopes)
    for m, c in zip(model.m, model.c):
        cx, cphi = c[:, :model.nx], c[:, model.nx:]
        g = np.linalg.solve(np.eye(model.nphi) - k @ cphi, k @ cx)  # φ = K (Cx x + Cφ φ)
        a = (m[:, :model.nx] + m[:, model.nx:] @ g) @ a
    return a


def _scaled(model: LurieModel) -> tuple[np.ndarray, LurieModel]:
    """The model in scaled coordinates x = S x~, φ = σ φ~ (v = σ v~, the sectors unchanged):
    the states are px, px/s, mm and mm/s of very different sizes, which a first-order solver
    such as SCS does not cope with. S whitens the Lyapunov solution of the loop linearised at
    the fal()s' linear-zone slopes (the identity when that loop is unstable); σ normalises the
    fal() inputs. Feasibility is unchanged (a congruence)."""
    from scipy.linalg import solve_discrete_lyapunov

    nx = model.nx
    sx = np.ones(nx)
    a = linear_map(model, model.k2)
    if np.max(np.abs(np.linalg.eigvals(a))) < 1.0:
        p0 = solve_discrete_lyapunov(a.T, np.eye(nx))
        d = np.diag(p0)
        if np.all(d > 0) and np.all(np.isfinite(d)):
            sx = 1.0 / np.sqrt(d)
    ms, cs = [], []
    for m, c in zip(model.m, model.c):
        sig = np.maximum(np.linalg.norm(c[:, :nx] * sx[None, :], axis=1), 1e-12)
        t = np.diag(np.concatenate([sx, sig]))
        ms.append(np.diag(1.0 / sx) @ m @ t)
        cs.append(np.diag(1.0 / sig) @ c @ t)
    return sx, LurieModel(ms, cs, model.k1, model.k2, np.diag(1.0 / sx) @ model.start,
                          model.names, nx)


def solve(model: LurieModel) -> Solved:
    """The periodic discrete Lur'e LMI of ``model`` with cvxpy and SCS: find P_s ≻ 0 and τ_s >= 0
    with M_s' P_{s+1} M_s - blk(P_s) + Σ τ_si Q_si ≺ 0 for every substep s (P_n = P_0)."""
    import cvxpy as cp

    t0 = time.perf_counter()
    n = len(model.m)
    nx, nphi = model.nx, model.nphi
    sx, scaled = _scaled(model)
    ps = [cp.Variable((nx, nx), symmetric=True) for _ in range(n)]
    taus = [cp.Variable(nphi, nonneg=True) for _ in range(n)]
    cons = []
    size = nx + nphi
    for s in range(n):
        m = scaled.m[s]
        pn = ps[(s + 1) % n]
        blk = cp.bmat([[ps[s], np.zeros((nx, nphi))], [np.zeros((nphi, nx)), np.zeros((nphi,
                                                                                       nphi))]])
        qs = _sector_forms(scaled, s)
        sq = sum(taus[s][i] * qs[i] for i in range(nphi))
        top = blk - sq - MARGIN * np.eye(size)
        cons.append(cp.bmat([[top, m.T @ pn], [pn @ m, pn]]) >> 0)
        cons.append(ps[s] >> np.eye(nx))
    prob = cp.Problem(cp.Minimize(0), cons)
    try:
        with warnings.catch_warnings():
            # cvxpy warns of an "optimal_inaccurate" solve; the numpy check below decides whether
            # the P found holds (a terminal or a test log gets no warning that decides nothing).
            warnings.filterwarnings("ignore", message="Solution may be inaccurate",
                                    category=UserWarning)
            prob.solve(solver=cp.SCS, eps_abs=EPS, eps_rel=EPS, max_iters=MAX_ITERS)
    except cp.error.SolverError as exc:
        return Solved(False, f"solver error: {exc}", solve_s=time.perf_counter() - t0)
    if prob.status not in ("optimal", "optimal_inaccurate") or ps[0].value is None:
        return Solved(False, prob.status, solve_s=time.perf_counter() - t0)
    p = [0.5 * (v.value + v.value.T) for v in ps]
    tau = [np.maximum(v.value, 0.0) for v in taus]
    worst = _check(scaled, p, tau)
    p_own = [np.diag(1.0 / sx) @ pi @ np.diag(1.0 / sx) for pi in p]  # V = x' S^-1 P~ S^-1 x
    ok = worst < 0.0
    return Solved(ok, prob.status if ok else f"{prob.status}, but the numpy check fails "
                  f"(largest eigenvalue {worst:.3g})", p_own, worst, time.perf_counter() - t0)


def reach(model: LurieModel, p: list[np.ndarray], e_max: float) -> tuple[float, float]:
    """(c, reach_px): the largest level c of V_0 = x' P_0 x such that on {V_s <= c} every fal()
    input of substep s stays within e_max for every s, bounded through the triangular chain
    |v_i| <= |C_i x| + Σ_j |C_ij| k2_j |v_j|; and the largest image error (px, any direction) of a
    start at rest inside {V_0 <= c}."""
    c_min = math.inf
    for s in range(len(model.m)):
        pinv = np.linalg.inv(p[s])
        cx, cphi = model.c[s][:, :model.nx], model.c[s][:, model.nx:]
        gam = np.zeros(model.nphi)
        for i in range(model.nphi):
            gam[i] = math.sqrt(max(cx[i] @ pinv @ cx[i], 0.0)) + \
                np.sum(np.abs(cphi[i, :i]) * np.abs(model.k2[:i]) * gam[:i])
        worst = float(np.max(gam))
        if worst > 0:
            c_min = min(c_min, (e_max / worst) ** 2)
    g = model.start.T @ p[0] @ model.start
    lam = float(np.max(np.linalg.eigvalsh(0.5 * (g + g.T))))
    return c_min, math.sqrt(c_min / lam) if lam > 0 else math.inf


# -- the LADRC: its linear loop, exactly -----------------------------------------------------------
def ladrc_stable(preset: Preset, factor: float = 1.0) -> tuple[bool, float]:
    """Whether the LADRC's linear loop (frequency.ladrc_loop) with both b0 scaled by ``factor``
    is stable, and its spectral radius."""
    from .frequency import ladrc_loop

    c = preset.controller.ladrc
    scaled = with_values(preset, {"controller.ladrc.x.b0": c.x.b0 * factor,
                                  "controller.ladrc.y.b0": c.y.b0 * factor}, "certificate")
    rho = float(np.max(np.abs(ladrc_loop(scaled).poles())))
    return rho < 1.0, rho


# -- the range ----------------------------------------------------------------------------------
@dataclass
class Certificate:
    """The certified Ĵ (ADRC) or b0 (LADRC) factor range of a preset, or why there is none."""

    kind: str  # "lmi" (ADRC), "exact" (LADRC, linear), "none"
    claim: str
    e_px: float | None = None
    jhat_factor: list[float] | None = None  # [lo, hi]; None: none certified
    outside: list[float | None] | None = None  # the first grid value failing on each side
    reach_px: float | None = None  # at factor 1 (ADRC)
    solves: int = 0
    elapsed_s: float = 0.0
    reason: str = ""
    details: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items()}


def _grid(preset: Preset, base: float) -> tuple[int, int]:
    """The last grid index below and above 1 (margins' grid: ratio RATIO to 1/FACTOR_END, and
    FACTOR_END or |Ĵ| = JACOBIAN_MAX)."""
    end = min(FACTOR_END, JACOBIAN_MAX / base) if base > 0 else FACTOR_END
    return (math.floor(math.log(FACTOR_END) / math.log(RATIO) + 1e-9),
            max(0, math.floor(math.log(end) / math.log(RATIO) + 1e-9)))


def _nice(x: float) -> float:
    return float(f"{x:.4g}")


def _bisect(ok, n: int, value) -> tuple[int, int | None, int]:
    """(the last index that holds, the first that fails or None, tests): index 0 holds; the
    index range 0..n searched by doubling then bisection."""
    held, failed, tests, step = 0, None, 0, 1
    while failed is None:
        i = min(held + step, n)
        tests += 1
        if ok(value(i)):
            held = i
            if i == n:
                return held, None, tests
            step *= 2
        else:
            failed = i
    while failed - held > 1:
        mid = (held + failed) // 2
        tests += 1
        if ok(value(mid)):
            held = mid
        else:
            failed = mid
    return held, failed, tests


def check_e(e_px: float) -> None:
    """Refuse an error range that cannot be certified (PresetError, one line)."""
    from .errors import PresetError, Problem

    if not (isinstance(e_px, (int, float)) and math.isfinite(e_px) and 0 < e_px <= 1e4):
        raise PresetError([Problem("e_px", f"{e_px}", "the error range E must be a number of px "
                                   "in (0, 10000]", "--certificate-e-px")])


def certify(preset: Preset, e_px: float,
            max_substeps: int = MAX_SUBSTEPS_DEFAULT) -> Certificate:
    """The certified factor range of ``preset`` (module docstring) at error range E = e_px."""
    check_e(e_px)
    t0 = time.perf_counter()
    kind = preset.controller.kind
    if kind == "ladrc":
        c = preset.controller.ladrc
        lo_n, hi_n = _grid(preset, max(abs(c.x.b0), abs(c.y.b0)))

        def ok_l(f: float) -> bool:
            return ladrc_stable(preset, f)[0]

        claim = ("exact for the linear loop (poles inside the unit circle), at any error, "
                 "with the command limits left out; b0 of both axes scaled")
        return _range(preset, "exact", claim, None, ok_l, lo_n, hi_n, t0, None)
    if kind != "adrc":
        return Certificate("none", "no certificate", reason=f"controller.kind = {kind!r}: no "
                           "certificate (only the ADRC, by its sector LMI, and the LADRC, "
                           "exactly, have one)")
    if preset.controller.substeps > max_substeps:
        return Certificate("none", "no certificate", e_px, reason=(
            f"controller.substeps = {preset.controller.substeps}: the periodic LMI over more "
            f"than {max_substeps} substeps is not solved here"))
    g = preset.controller
    lo_n, hi_n = _grid(preset, max(abs(g.x.j_hat), abs(g.y.j_hat)))
    cache: dict[float, Solved] = {}

    def ok_a(f: float) -> bool:
        if f not in cache:
            model = adrc_model(preset, e_px, f)
            rho = float(np.max(np.abs(np.linalg.eigvals(linear_map(model, model.k2)))))
            # φ = k2 v is in the sector: when that linear loop is unstable no V can exist
            cache[f] = solve(model) if rho < 1.0 else Solved(
                False, f"the loop with every fal() on its linear-zone slope is unstable "
                f"(spectral radius {rho:.6g} per frame), so no certificate exists")
        return cache[f].feasible

    claim = (f"every fal() input within ±{e_px:g} px: V = x'Px decreases every substep, so the "
             "equilibrium (constant target at the start pose) is locally exponentially stable; "
             "the model leaves out the command limits and linearises the camera")
    return _range(preset, "lmi", claim, e_px, ok_a, lo_n, hi_n, t0, cache)


def _range(preset: Preset, kind: str, claim: str, e_px: float | None, ok, lo_n: int, hi_n: int,
           t0: float, cache: dict[float, Solved] | None) -> Certificate:
    def lo(i: int) -> float:
        return 1.0 if i == 0 else _nice(RATIO ** -i)

    def hi(i: int) -> float:
        return 1.0 if i == 0 else _nice(RATIO ** i)

    if not ok(1.0):
        why = cache[1.0].status if cache else "the linear loop is unstable at the preset's own b0"
        return Certificate(kind, claim, e_px, None, None, None, 1, time.perf_counter() - t0,
                           f"not certified at the preset's own gains ({why})")
    lh, lf, lt = _bisect(ok, lo_n, lo)
    hh, hf, ht = _bisect(ok, hi_n, hi)
    reach_px = None
    details: dict[str, Any] = {}
    if cache is not None:
        model = adrc_model(preset, e_px or 0.0, 1.0)
        level, reach_px = reach(model, cache[1.0].p, e_px or 0.0)
        details = {"lmi_worst_eig": cache[1.0].worst_eig, "substeps": len(model.m),
                   "nonlinearities_per_substep": model.nphi, "states": model.nx,
                   "sectors": {nm: [float(a), float(b)] for nm, a, b in
                               zip(model.names, model.k1, model.k2)},
                   "solve_s_at_1": round(cache[1.0].solve_s, 4)}
    return Certificate(kind, claim, e_px, [lo(lh), hi(hh)],
                       [None if lf is None else lo(lf), None if hf is None else hi(hf)],
                       reach_px, 1 + lt + ht, time.perf_counter() - t0, "", details)


def largest_e(preset: Preset, lo_px: float = 1e-3, hi_px: float = 1e3,
              ratio: float = 2.0 ** 0.25) -> float | None:
    """The largest E (px, on a geometric grid of ``ratio`` from ``lo_px``) at which the ADRC's
    own gains are certified (None: not even at ``lo_px``); bisection, as :func:`certify`'s."""
    n = max(0, math.floor(math.log(hi_px / lo_px) / math.log(ratio) + 1e-9))

    def e_at(i: int) -> float:
        return _nice(lo_px * ratio ** i)

    def ok(e: float) -> bool:
        model = adrc_model(preset, e)
        if np.max(np.abs(np.linalg.eigvals(linear_map(model, model.k2)))) >= 1.0:
            return False
        return solve(model).feasible

    if not ok(e_at(0)):
        return None
    held, _, _ = _bisect(ok, n, e_at)
    return e_at(held)


__all__ = ["DISCRETISATIONS", "largest_e", "Certificate", "LurieModel", "Solved", "adrc_model", "certify", "check_e",
           "fal_sector", "ladrc_stable", "reach", "solve"]
