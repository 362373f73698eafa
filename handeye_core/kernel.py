"""The closed-loop step, written once and compiled: N members advanced by K camera frames.

Every rule of the loop lives here (or in the law it calls, controllers/, or image mode's camera,
raster.py): the camera projection or, in image mode, the rendered and detected marker, the noise
and delay line, the target, the controller, the divergence and reach rules, the hand
(lag, speed limit, point or arm kinematics by resolved rate) and the online metrics. A single
run (sim.py) is a batch of one; a batch (batch.py) and the dashboard's runner drive the same
function, :func:`advance`.

One frame of one member at time t_k, in this order:
1. the camera sees the hand: p_k = g(W(t_k)); a hand not in front of the camera stops the run
   as diverged (no row). The measurement pm_k = p_k + noise_k goes into the delay line and the
   controller is given pm_{k - delay} (pm of the oldest frame held until the line is full).
   In image mode pm_k is the marker's detected centroid (raster.measure) + noise_k, and a frame
   without a detection is lost (see _member);
2. the target p*_k = p*(t_k); at the first frame (or after a change of law) the law starts at
   rest on the measurement;
3. the law updates (laws/<kind>.py) and gives the command u_k (mm/s on the two driven
   robot axes);
4. the row is recorded and folded into the online metrics; a non-finite or out-of-bound value
   stops the run as diverged, and a step task whose last target is reached (|pm - p*| < reach_px)
   stops as reached;
5. the hand integrates the held command over the frame: ``steps_per_frame`` steps of sim.dt_s
   through the velocity lag (exact zero-order hold) and the speed limit, as a point or through
   the UR5's damped-least-squares resolved rate (joint speed and position limits).

Members are independent (``prange`` over them), so a batch is bit for bit the same as its
members run one at a time. Noise is the block-wise standard-normal sequence of noise.py, handed
in one block at a time by the driver: a call never crosses a noise block boundary.

Arrays (all float64 unless noted; one row per member): PF member constants (the PF_* layout
below), PI int64 member constants, CP the law's packed parameters, WP waypoints (t, x, y),
S state, C the law's state, L the delay line, M the online metrics sums. The Python side of
this layout (packing a preset, reading metrics back) is in members.py.
"""

from __future__ import annotations

import math

import numpy as np

from .arm import UR5_A_M, UR5_COS_ALPHA, UR5_D_M, UR5_SIN_ALPHA
from .camera import IN_FRONT_MM
from .command import frame_limits
from .events import EV_CAM, N_EV, N_EVF, camera_at, hand_at, measurement_at, window_of
from .frame import (DIVERGED, FINISHED, LINE, LOST, REACHED, RUNNING, control,  # noqa: F401
                    delay_push, verdict)
from .jit import njit, overload, prange, typeof, types
from .params import MAX_DISTURBANCES
from .raster import FOUND, MK_H, MK_W, N_FBUF, N_MK, NOT_FOUND, scratch_size
from .raster import measure as marker_measure
from .scenario_kinds import FACTS as SCENARIO_FACTS

# -- layout of the member arrays (members.py fills them) -------------------------------------------
PF_CAM = 0  # 14: R row-major (9), t (3) mm, fx, fy px
PF_SIGMA, PF_CLIP = 14, 15  # noise px; clip px (inf = none)
PF_FDT, PF_H, PF_DT = 16, 17, 18  # frame period, controller substep, hand step; s
PF_LAG, PF_LIMIT = 19, 20  # lag factor per hand step (1 = none); speed limit mm/s (inf = none)
PF_BOUND_PX, PF_BOUND_U = 21, 22  # divergence bounds px, mm/s
PF_REACH, PF_DURATION = 23, 24  # reach px (0 = never); run length s
PF_CATCH, PF_SETTLE = 25, 26  # metrics: catch px, settle s
PF_SCEN = 27  # 10 scenario floats (see scenarios.scenario_floats)
PF_BASE, PF_JS, PF_DAMP2, PF_QDOT = 37, 40, 49, 50  # arm: base mm, 1000 R_base, damping² mm², rad/s
PF_BOX, PF_FEED = 51, 57  # workspace box lo x y z, hi x y z mm (±inf: none); feed the law u applied
PF_BAND, PF_EV = 58, 59  # events: recovery band px; the events (events.N_EV floats, events.py)
PF_MK = PF_EV + N_EV  # image mode: the marker and the camera's size (raster.N_MK floats)
N_PF = PF_MK + N_MK
PI_LAW, PI_KIN, PI_SUB, PI_SPF, PI_DELAY, PI_IX, PI_IY, PI_SCEN, PI_NWP, PI_NEV = range(10)
PI_IMAGE, PI_MAX_LOST = 10, 11  # 1: camera.measure = "image"; camera.max_lost_frames
N_PI = 12
# the kernel's id of every scenario kind, from the one table (scenario_kinds.py)
SCEN_CIRCLE, SCEN_STEPS, SCEN_FIGURE8, SCEN_SQUARE, SCEN_SINE = (
    SCENARIO_FACTS[k].scen_id for k in ("circle", "steps", "figure8", "square", "sine"))
KIN_POINT, KIN_ARM = 0, 1
# state
S_T, S_T0, S_K, S_FRAME, S_STATUS, S_EVENT_T, S_REASON, S_FRESH = range(8)
S_W, S_V, S_Q, S_LLEN, S_LHEAD, S_ROW = 8, 11, 14, 20, 21, 22
S_HELD = 40  # the last measurement given (x, y px): what a dropout holds
# image mode: lost frames in a row, lost frames of the run, the last row's lost column, and why
# the last lost frame had no detection (raster.WHY)
S_LOST_RUN, S_LOST_N, S_LOST, S_LOST_WHY = 42, 43, 44, 45
N_S = 46
# divergence reasons (the statuses RUNNING .. DIVERGED are frame.py's)
WHY_BEHIND, WHY_BOUND = 1, 2
# online metrics
M_N, M_T_FIRST, M_T_LAST, M_CATCH, M_NSTEADY = range(5)
M_SQ_E, M_MAX_E, M_SQ_U, M_MAX_U, M_TV_U, M_LAST_U, M_LAST_E = 5, 7, 9, 11, 13, 15, 17
M_PEAK_LAW, M_CLIPPED, M_MAX_P = 19, 20, 21  # peak |law's command| mm/s; frames clipped; max |p| px
M_EV = 23  # per event (window from its start to the next event's): N_EVM sums
EVM_PEAK, EVM_IAE, EVM_NOUT, EVM_LAST_OUT, EVM_OUT_NOW = range(5)  # px, px s, frames, s, 0/1
N_EVM = 5
N_M = M_EV + N_EVM * MAX_DISTURBANCES
N_COLUMNS = 18  # handeye_core.trace.COLUMNS
LOST_COLUMN = N_COLUMNS  # image members' rows carry one more column: 1.0 on a lost frame
N_IMAGE_COLUMNS = N_COLUMNS + 1  # handeye_core.trace.IMAGE_COLUMNS

# UR5 standard DH, arm.py's table (the published values) as tuples of floats: numba compiles
# them as constants
_DH_A = tuple(float(v) for v in UR5_A_M)
_DH_D = tuple(float(v) for v in UR5_D_M)
_DH_CA = tuple(float(v) for v in UR5_COS_ALPHA)  # cos α_i, with cos(π/2) snapped to exact 0
_DH_SA = tuple(float(v) for v in UR5_SIN_ALPHA)
_Q_LIM = 2.0 * math.pi


# -- the pieces of one frame ------------------------------------------------------------------------
@njit(cache=True, inline="always")
def target(pf, pi, wp, t):
    """The target p*(t) px and whether it is in its final state (scenarios.py's trajectories)."""
    kind = pi[PI_SCEN]
    s = PF_SCEN
    if kind == SCEN_CIRCLE:  # centre + radius (sin(w t + phase), cos(w t + phase))
        a = pf[s + 1] * t + pf[s + 4]
        return pf[s + 2] + pf[s] * math.sin(a), pf[s + 3] + pf[s] * math.cos(a), False
    if kind == SCEN_FIGURE8:  # centre + (A sin(w t), B sin(2 w t))
        a = pf[s + 2] * t
        return pf[s + 3] + pf[s] * math.sin(a), pf[s + 4] + pf[s + 1] * math.sin(2.0 * a), False
    if kind == SCEN_SINE:  # centre + A sin(w t + phase) along one axis (pf[s + 5]: 0 x, 1 y)
        d = pf[s] * math.sin(pf[s + 1] * t + pf[s + 4])
        if pf[s + 5] == 0.0:
            return pf[s + 2] + d, pf[s + 3], False
        return pf[s + 2], pf[s + 3] + d, False
    if kind == SCEN_SQUARE:  # constant speed around the corners (-h,-h) (h,-h) (h,h) (-h,h)
        side, speed, hs, cx, cy = pf[s], pf[s + 1], pf[s + 2], pf[s + 3], pf[s + 4]
        u = ((speed * t) % (4.0 * side)) / side  # np.mod of Square.targets
        k = min(int(math.floor(u)), 3)
        frac = u - k
        xs = (-hs, hs, hs, -hs, -hs)
        ys = (-hs, -hs, hs, hs, -hs)
        x0, y0 = xs[k] + cx, ys[k] + cy
        x1, y1 = xs[k + 1] + cx, ys[k + 1] + cy
        return x0 + frac * (x1 - x0), y0 + frac * (y1 - y0), False
    # steps: the last waypoint with t_s <= t (+1e-12), by bisection (the times are in order and
    # the first is 0): a task of 15 000 waypoints costs 14 comparisons a frame, not thousands
    n = pi[PI_NWP]
    lo, hi = 0, n - 1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if wp[mid, 0] <= t + 1e-12:
            lo = mid
        else:
            hi = mid - 1
    return wp[lo, 1], wp[lo, 2], lo == n - 1


@njit(cache=True, inline="always")
def frame_noise(sigma, clip, zx, zy):
    """Image noise px of one frame from its standard normals: clip(sigma z, -clip, clip)."""
    nx, ny = sigma * zx, sigma * zy
    if -clip <= nx <= clip and -clip <= ny <= clip:
        return nx, ny
    return min(max(nx, -clip), clip), min(max(ny, -clip), clip)


@njit(cache=True)
def _chain_hand(q, fr, hand):
    """Cumulative DH frames base -> i (fr: (7, 3, 4), metres); hand = frame 6's origin."""
    for r in range(3):
        for c in range(4):
            fr[0, r, c] = 1.0 if r == c else 0.0
    for i in range(6):
        ct, st = math.cos(q[i]), math.sin(q[i])
        ca, sa = _DH_CA[i], _DH_SA[i]
        # A_i = Rz(q) Tz(d) Tx(a) Rx(α), 3x4
        a00, a01, a02, a03 = ct, -st * ca, st * sa, _DH_A[i] * ct
        a10, a11, a12, a13 = st, ct * ca, -ct * sa, _DH_A[i] * st
        a20, a21, a22, a23 = 0.0, sa, ca, _DH_D[i]
        for r in range(3):
            f0, f1, f2, f3 = fr[i, r, 0], fr[i, r, 1], fr[i, r, 2], fr[i, r, 3]
            fr[i + 1, r, 0] = f0 * a00 + f1 * a10 + f2 * a20
            fr[i + 1, r, 1] = f0 * a01 + f1 * a11 + f2 * a21
            fr[i + 1, r, 2] = f0 * a02 + f1 * a12 + f2 * a22
            fr[i + 1, r, 3] = f0 * a03 + f1 * a13 + f2 * a23 + f3
    hand[0], hand[1], hand[2] = fr[6, 0, 3], fr[6, 1, 3], fr[6, 2, 3]


@njit(cache=True)
def arm_rate_step(pf, q, vx, vy, vz, dt, fr, jv, hand, W):
    """One resolved-rate step of the UR5 (arm.Arm.rate_step) for hand velocity v mm/s, then W mm.

    qdot = J^T (J J^T + damping_mm² I)^-1 v with J the (3, 6) world position Jacobian mm/rad,
    scaled uniformly so no joint exceeds the joint speed limit, q + qdot dt clipped to ±2π.
    fr and hand must hold the DH frames of q on entry (_chain_hand); on return they hold those
    of the new q, so consecutive steps compute the chain once each.
    """
    js = PF_JS
    for i in range(6):  # linear rows z_{i-1} x (p_e - o_{i-1}) in the base, then world mm
        zx, zy, zz = fr[i, 0, 2], fr[i, 1, 2], fr[i, 2, 2]
        rx, ry, rz = hand[0] - fr[i, 0, 3], hand[1] - fr[i, 1, 3], hand[2] - fr[i, 2, 3]
        bx, by, bz = zy * rz - zz * ry, zz * rx - zx * rz, zx * ry - zy * rx
        for r in range(3):
            jv[r, i] = pf[js + 3 * r] * bx + pf[js + 3 * r + 1] * by + pf[js + 3 * r + 2] * bz
    d2 = pf[PF_DAMP2]
    # M = J J^T + damping² I (symmetric), solved by the adjugate (arm._solve_spd3)
    a = b = c_ = e = f = k = 0.0
    for i in range(6):
        j0, j1, j2 = jv[0, i], jv[1, i], jv[2, i]
        a += j0 * j0
        b += j0 * j1
        c_ += j0 * j2
        e += j1 * j1
        f += j1 * j2
        k += j2 * j2
    a, e, k = a + d2, e + d2, k + d2
    d, g, h = b, c_, f
    c00, c01, c02 = e * k - f * h, f * g - d * k, d * h - e * g
    det = a * c00 + b * c01 + c_ * c02
    x0 = (c00 * vx + (c_ * h - b * k) * vy + (b * f - c_ * e) * vz) / det
    x1 = (c01 * vx + (a * k - c_ * g) * vy + (c_ * d - a * f) * vz) / det
    x2 = (c02 * vx + (b * g - a * h) * vy + (a * e - b * d) * vz) / det
    peak = 0.0
    for i in range(6):
        peak = max(peak, abs(jv[0, i] * x0 + jv[1, i] * x1 + jv[2, i] * x2))
    scale = pf[PF_QDOT] / peak if peak > pf[PF_QDOT] else 1.0
    for i in range(6):
        qd = jv[0, i] * x0 + jv[1, i] * x1 + jv[2, i] * x2
        if scale != 1.0:
            qd *= scale
        q[i] = min(max(q[i] + qd * dt, -_Q_LIM), _Q_LIM)
    hand_world(pf, q, fr, hand, W)


@njit(cache=True)
def hand_world(pf, q, fr, hand, W):
    """The flange origin in the world, mm, for joint angles q."""
    _chain_hand(q, fr, hand)
    js = PF_JS
    for r in range(3):
        W[r] = (pf[js + 3 * r] * hand[0] + pf[js + 3 * r + 1] * hand[1]
                + pf[js + 3 * r + 2] * hand[2]) + pf[PF_BASE + r]


def _arm_begin_any(kin, q, fr, hand):
    """The arm's DH frames of q into fr / hand when kin is the arm (kin tested at run time)."""
    if kin == KIN_ARM:
        _chain_hand(q, fr, hand)


def _move_any(kin, pf, q, wx, wy, wz, vx, vy, vz, dt, fr, jv, hand, W):
    """The hand after one step of dt at v mm/s: a point, or the arm by resolved rate (kin tested
    at run time)."""
    if kin == KIN_ARM:
        arm_rate_step(pf, q, vx, vy, vz, dt, fr, jv, hand, W)
        return W[0], W[1], W[2]
    return wx + vx * dt, wy + vy * dt, wz + vz * dt


def _arm_begin(kin, q, fr, hand):
    """:func:`_arm_begin_any`; in compiled code a literal kin keeps only its own branch."""
    _arm_begin_any(kin, q, fr, hand)


def _move(kin, pf, q, wx, wy, wz, vx, vy, vz, dt, fr, jv, hand, W):
    """:func:`_move_any`; in compiled code a literal kin keeps only its own branch."""
    return _move_any(kin, pf, q, wx, wy, wz, vx, vy, vz, dt, fr, jv, hand, W)


# A literal kin (advance_one, compiled for one kinematics) keeps only its own motion, so a point
# run never types nor compiles the arm's code; a plain int64 kin is the run-time test above.
@overload(_arm_begin, inline="always", prefer_literal=True)
def _ol_arm_begin(kin, q, fr, hand):
    if isinstance(kin, types.IntegerLiteral) and kin.literal_value != KIN_ARM:
        return lambda kin, q, fr, hand: None
    if isinstance(kin, types.IntegerLiteral):
        def arm_only(kin, q, fr, hand):
            _chain_hand(q, fr, hand)
        return arm_only

    return _arm_begin_any


@overload(_move, inline="always", prefer_literal=True)
def _ol_move(kin, pf, q, wx, wy, wz, vx, vy, vz, dt, fr, jv, hand, W):
    def point(kin, pf, q, wx, wy, wz, vx, vy, vz, dt, fr, jv, hand, W):
        return wx + vx * dt, wy + vy * dt, wz + vz * dt

    def arm(kin, pf, q, wx, wy, wz, vx, vy, vz, dt, fr, jv, hand, W):
        arm_rate_step(pf, q, vx, vy, vz, dt, fr, jv, hand, W)
        return W[0], W[1], W[2]

    if isinstance(kin, types.IntegerLiteral):
        return arm if kin.literal_value == KIN_ARM else point
    return _move_any


@njit(cache=True, inline="always")
def hand_advance(pf, pi, kin, q, wx, wy, wz, vx, vy, vz, ux, uy, n, fr, jv, hand, W, t):
    """Hold the command (ux, uy) mm/s on the driven axes for n steps of dt: lag, limit, motion.

    The hand at W = (wx, wy, wz) mm moving at v = (vx, vy, vz) mm/s (joint angles q for the arm);
    returns the new (wx, wy, wz, vx, vy, vz). dv = lag (u - v) per step (lag = 1 - exp(-dt / tau),
    the exact zero-order hold of tau dv/dt = u - v), then |v| is cut to the speed limit; a point
    integrates W += v dt, the arm takes one resolved-rate step (arm_rate_step) and W is its
    flange. With controller.feed_applied the frame has cut the command to the same limit already
    (command.py), so the lag, which keeps v between its old value and the command, leaves this cut
    nothing to do; without it this cut is the hand's own, unknown to the law (the paper's loop).
    kin is the member's kinematics (KIN_POINT / KIN_ARM); fr, jv, hand and W are scratch arrays
    of the arm. t is the time at the frame's start, s: the disturbance events in force at each
    step (events.hand_at: a plant gain scales the hand's velocity, an input adds to it) move the
    hand, not its velocity state.
    """
    ix, iy = pi[PI_IX], pi[PI_IY]
    lag, limit, dt = pf[PF_LAG], pf[PF_LIMIT], pf[PF_DT]
    nev = pi[PI_NEV]
    ev = pf[PF_EV:PF_EV + N_EV]
    c0 = ux if ix == 0 else (uy if iy == 0 else 0.0)  # the command on the robot's x, y, z
    c1 = ux if ix == 1 else (uy if iy == 1 else 0.0)
    c2 = ux if ix == 2 else (uy if iy == 2 else 0.0)
    _arm_begin(kin, q, fr, hand)
    for j in range(n):
        vx += lag * (c0 - vx)
        vy += lag * (c1 - vy)
        vz += lag * (c2 - vz)
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed > limit:
            k = limit / speed
            vx, vy, vz = vx * k, vy * k, vz * k
        mx, my, mz = vx, vy, vz  # the hand's motion: its velocity, and the events in force
        if nev:
            g, dx, dy, dz = hand_at(ev, nev, t + j * dt)
            mx, my, mz = g * vx + dx, g * vy + dy, g * vz + dz
        wx, wy, wz = _move(kin, pf, q, wx, wy, wz, mx, my, mz, dt, fr, jv, hand, W)
    return wx, wy, wz, vx, vy, vz


@njit(cache=True, _nrt=True)
def hand_step(pf, pi, s, ux, uy, n):
    """hand_advance on the state row s from its time s[S_T] (plant.Plant, the frame loop)."""
    W, v = s[S_W:S_W + 3], s[S_V:S_V + 3]
    W[0], W[1], W[2], v[0], v[1], v[2] = hand_advance(
        pf, pi, pi[PI_KIN], s[S_Q:S_Q + 6], W[0], W[1], W[2], v[0], v[1], v[2], ux, uy, n,
        np.empty((7, 3, 4)), np.empty((3, 6)), np.empty(3), np.empty(3), s[S_T])


@njit(cache=True, inline="always")
def _metrics_add(m, pf, t, ex, ey, ux, uy):
    """Fold one row into the online metrics (metrics.py's definitions, O(1) memory)."""
    if m[M_N] == 0.0:
        m[M_T_FIRST] = t
    else:
        m[M_TV_U] += abs(ux - m[M_LAST_U])
        m[M_TV_U + 1] += abs(uy - m[M_LAST_U + 1])
    m[M_N] += 1.0
    m[M_T_LAST] = t
    m[M_LAST_E], m[M_LAST_E + 1] = ex, ey
    c = pf[PF_CATCH]
    if math.isnan(m[M_CATCH]) and abs(ex) < c and abs(ey) < c:
        m[M_CATCH] = t
    if t >= pf[PF_SETTLE]:
        m[M_NSTEADY] += 1.0
        m[M_SQ_E] += ex * ex
        m[M_SQ_E + 1] += ey * ey
        m[M_MAX_E] = max(m[M_MAX_E], abs(ex))
        m[M_MAX_E + 1] = max(m[M_MAX_E + 1], abs(ey))
    m[M_SQ_U] += ux * ux
    m[M_SQ_U + 1] += uy * uy
    m[M_MAX_U] = max(m[M_MAX_U], abs(ux))
    m[M_MAX_U + 1] = max(m[M_MAX_U + 1], abs(uy))
    m[M_LAST_U], m[M_LAST_U + 1] = ux, uy


@njit(cache=True, inline="always")
def member_limits(pf, ix, iy, wx, wy, wz, fdt):
    """The command limits of a member's frame (command.frame_limits), hand at (wx, wy, wz) mm.

    With controller.feed_applied the speed limit cuts the command, which the law is fed; without
    it the command goes out as the law made it and hand_advance cuts the hand's speed, unknown to
    the law: the paper's loop, as it ran before the anti-windup, bit for bit."""
    feed = pf[PF_FEED]
    return frame_limits(pf[PF_LIMIT] if feed != 0.0 else math.inf, pf[PF_BOX:PF_BOX + 6], ix, iy,
                        wx, wy, wz, fdt, feed)


@njit(cache=True, inline="always")
def _limits_add(m, px, py, ux, uy, dx, dy):
    """Fold one frame into the limits' metrics: the peak speed of the law's own command (dx, dy),
    the frames whose applied command (ux, uy) differs from it, the largest |p| per axis (px)."""
    m[M_PEAK_LAW] = max(m[M_PEAK_LAW], math.sqrt(dx * dx + dy * dy))
    if ux != dx or uy != dy:
        m[M_CLIPPED] += 1.0
    m[M_MAX_P] = max(m[M_MAX_P], abs(px))
    m[M_MAX_P + 1] = max(m[M_MAX_P + 1], abs(py))


def _measure_any(image, mk, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz, fx, fy,
                 wx, wy, wz, frame, fbuf, ibuf, kc):
    """raster.measure (image tested at run time: the caller only calls it in image mode)."""
    return marker_measure(mk, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz, fx, fy,
                          wx, wy, wz, frame, fbuf, ibuf, kc)


def _measure(image, mk, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz, fx, fy,
             wx, wy, wz, frame, fbuf, ibuf, kc):
    """:func:`_measure_any`; in compiled code a literal image of 0 types none of raster.py."""
    return _measure_any(image, mk, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz, fx,
                        fy, wx, wy, wz, frame, fbuf, ibuf, kc)


# A literal image = 0 (advance_one compiled for a projection run) never types nor compiles the
# render and detector, so a projection run's first compile is what it was before image mode
# moved into the kernel; a plain int image (advance, advance_serial) compiles both.
@overload(_measure, inline="always", prefer_literal=True)
def _ol_measure(image, mk, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz, fx, fy, wx,
                wy, wz, frame, fbuf, ibuf, kc):
    if isinstance(image, types.IntegerLiteral) and image.literal_value == 0:
        def never(image, mk, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz, fx, fy,
                  wx, wy, wz, frame, fbuf, ibuf, kc):
            return NOT_FOUND, math.nan, math.nan, 0.0, kc
        return never
    return _measure_any


@njit(cache=True, inline="always")
def _pose(cam, ev, bump):
    """The true camera's R (row-major) and t, mm: the member's own, or camera bump ``bump``'s."""
    if bump < 0:
        return (cam[0], cam[1], cam[2], cam[3], cam[4], cam[5], cam[6], cam[7], cam[8], cam[9],
                cam[10], cam[11])
    b = bump * N_EVF + EV_CAM
    return (ev[b], ev[b + 1], ev[b + 2], ev[b + 3], ev[b + 4], ev[b + 5], ev[b + 6], ev[b + 7],
            ev[b + 8], ev[b + 9], ev[b + 10], ev[b + 11])


@njit(cache=True, inline="always")
def _events_add(m, ev, nev, t, fdt, band, ex, ey):
    """Fold one row into the metrics of the event whose window holds t: the peak |e| px, the
    integral of |e| (px s), the frames with |e| over the band and the last of them (s)."""
    i = window_of(ev, nev, t)
    if i < 0:
        return
    b = M_EV + N_EVM * i
    e = math.sqrt(ex * ex + ey * ey)
    m[b + EVM_PEAK] = max(m[b + EVM_PEAK], e)
    m[b + EVM_IAE] += e * fdt
    if not e < band:  # NaN counts as outside
        m[b + EVM_NOUT] += 1.0
        m[b + EVM_LAST_OUT] = t
        m[b + EVM_OUT_NOW] = 1.0
    else:
        m[b + EVM_OUT_NOW] = 0.0


@njit(cache=True)
def _member(pf, pi, cp, wp, s, c, line, m, z, base, frames, rec, has_rec, fr, jv, hand, wbuf,
            zs, fbuf, ibuf, law, kin, image):
    """Advance one member by up to ``frames`` frames; return the rows it produced.

    law, kin and image are the member's law id, kinematics and image mode (pi[PI_LAW],
    pi[PI_KIN], pi[PI_IMAGE]): plain ints in advance / advance_serial, numba literals in
    advance_one (compiled for that law, that motion and that measurement only).

    fr, jv, hand, wbuf (the arm's), zs (the law's trace columns) and fbuf, ibuf (image mode's:
    raster.measure) are scratch arrays: this code runs without numba's reference counting
    (jit.py), so it allocates nothing.

    Image mode (pi[PI_IMAGE]): step 1 measures what raster.measure detects in the rendered frame
    (+ the same noise and events) instead of the exact projection. A lost frame (no detection:
    behind the camera, outside or cut by the border, too small, not found) gives the law the
    last measurement again and its row a lost column of 1; more than camera.max_lost_frames in a
    row, or a lost first frame, stop the run as LOST before that frame's row. The hand behind
    the camera is a lost frame here (p recorded NaN, left out of the metrics), not a divergence.

    The member's running state (clock, hand, delay line, status, last row) is held in local
    variables over the frames and written back to s once at the end: the arrays may alias as far
    as the compiler knows, so state kept in s would be stored and reloaded at every frame.
    """
    status = s[S_STATUS]
    if status != RUNNING or frames <= 0:
        return 0
    cam = pf[PF_CAM:PF_CAM + 14]  # the law's camera model: the nominal one
    ev, nev, band = pf[PF_EV:PF_EV + N_EV], pi[PI_NEV], pf[PF_BAND]
    bump = camera_at(ev, nev, s[S_T])  # the true camera: the nominal one or the latest bump's
    r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz = _pose(cam, ev, bump)
    fx, fy = cam[12], cam[13]
    q = s[S_Q:S_Q + 6]
    nsub, spf, delay = pi[PI_SUB], pi[PI_SPF], pi[PI_DELAY]
    ix, iy = pi[PI_IX], pi[PI_IY]
    sigma, clip = pf[PF_SIGMA], pf[PF_CLIP]
    fdt, h = pf[PF_FDT], pf[PF_H]
    b, bu = pf[PF_BOUND_PX], pf[PF_BOUND_U]
    reach, end = pf[PF_REACH], pf[PF_DURATION] - 1e-9
    t, t0, kf, nrows = s[S_T], s[S_T0], s[S_K], s[S_FRAME]
    event_t, reason, fresh = s[S_EVENT_T], s[S_REASON], s[S_FRESH]
    wx, wy, wz = s[S_W], s[S_W + 1], s[S_W + 2]
    vx, vy, vz = s[S_V], s[S_V + 1], s[S_V + 2]
    llen, lhead = int(s[S_LLEN]), int(s[S_LHEAD])
    hx, hy = s[S_HELD], s[S_HELD + 1]
    mk = pf[PF_MK:PF_MK + N_MK]
    max_lost = pi[PI_MAX_LOST]
    lost_run, lost_n, lost_last, lost_why = s[S_LOST_RUN], s[S_LOST_N], s[S_LOST], s[S_LOST_WHY]
    lost = 0.0
    kc = 0  # the rim's vertex count whose unit circle fbuf holds (none yet)
    trow = px = py = mx = my = rx = ry = ux = uy = rwx = rwy = rwz = 0.0  # the last row
    rows = 0
    for j in range(frames):
        if status != RUNNING:
            break
        # 1. the camera (a bump moves it from its event on)
        if nev:
            now = camera_at(ev, nev, t)
            if now != bump:
                bump = now
                r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz = _pose(cam, ev, bump)
        zc = r20 * wx + r21 * wy + r22 * wz + tz
        seen = zc > IN_FRONT_MM
        if not image:
            if not seen:
                status, event_t, reason = DIVERGED, t, WHY_BEHIND
                break
            px = fx * (r00 * wx + r01 * wy + r02 * wz + tx) / zc
            py = fy * (r10 * wx + r11 * wy + r12 * wz + ty) / zc
            nx, ny = frame_noise(sigma, clip, z[base + j, 0], z[base + j, 1])
            qx, qy = px + nx, py + ny
            if nev:  # a dropout holds the last measurement; an image offset shifts it
                drop, ox, oy = measurement_at(ev, nev, t)
                if drop and nrows > 0.0:
                    qx, qy = hx, hy
                elif not drop:
                    qx, qy = qx + ox, qy + oy
        else:  # image mode: the true projection (NaN behind the camera) and the detection
            if seen:
                px = fx * (r00 * wx + r01 * wy + r02 * wz + tx) / zc
                py = fy * (r10 * wx + r11 * wy + r12 * wz + ty) / zc
            else:
                px = py = math.nan
            nx, ny = frame_noise(sigma, clip, z[base + j, 0], z[base + j, 1])
            drop, ox, oy = False, 0.0, 0.0
            if nev:
                drop, ox, oy = measurement_at(ev, nev, t)
            lost = 0.0
            if drop and nrows > 0.0:  # a dropout: no new measurement, the last one again
                qx, qy = hx, hy
            else:
                got, gx, gy, _, kc = _measure(image, mk, r00, r01, r02, r10, r11, r12, r20, r21,
                                              r22, tx, ty, tz, fx, fy, wx, wy, wz, nrows, fbuf,
                                              ibuf, kc)
                if got == FOUND:
                    lost_run = 0.0
                    qx, qy = gx + nx + ox, gy + ny + oy
                else:
                    lost_run += 1.0
                    lost_why = float(got)
                    if nrows == 0.0 or lost_run > max_lost:
                        status, event_t = LOST, t
                        break
                    qx, qy = hx, hy
                    lost = 1.0
            lost_n += lost
        hx, hy = qx, qy
        mx, my, llen, lhead = delay_push(line, llen, lhead, delay, qx, qy)
        # 2. the target; 3. the law and the command limits (frame.py)
        rx, ry, final = target(pf, pi, wp, t)
        lim = member_limits(pf, ix, iy, wx, wy, wz, fdt)
        ux, uy, dx, dy = control(law, c, cp, cam, lim, fresh != 0.0, mx, my, rx, ry, wx, wy, wz,
                                 ix, iy, fdt, h, nsub, zs)
        fresh = 0.0
        # 4. the row, the metrics, the stop rules
        trow, rwx, rwy, rwz = t, wx, wy, wz
        if has_rec:
            rec[j, 0], rec[j, 1], rec[j, 2], rec[j, 3] = t, px, py, mx
            rec[j, 4], rec[j, 5], rec[j, 6], rec[j, 7] = my, rx, ry, ux
            rec[j, 8], rec[j, 9], rec[j, 10], rec[j, 11] = uy, wx, wy, wz
            for i in range(6):
                rec[j, 12 + i] = zs[i]
            if image:
                rec[j, LOST_COLUMN] = lost
        lost_last = lost
        rows += 1
        nrows += 1.0
        if seen:  # the metrics are of the true image error
            _metrics_add(m, pf, t, px - rx, py - ry, ux, uy)
            _limits_add(m, px, py, ux, uy, dx, dy)
            if nev:
                _events_add(m, ev, nev, t, fdt, band, px - rx, py - ry)
        stop = verdict(b, bu, reach, seen, px, py, mx, my, rx, ry, ux, uy, final)
        if stop != RUNNING:
            status, event_t = stop, t
            if stop == DIVERGED:
                reason = WHY_BOUND
            break
        # 5. the hand over the frame
        wx, wy, wz, vx, vy, vz = hand_advance(pf, pi, kin, q, wx, wy, wz, vx, vy, vz, ux, uy, spf, fr,
                                              jv, hand, wbuf, t)
        kf += 1.0
        t = t0 + kf * fdt
        if t >= end:
            status = FINISHED
    s[S_T], s[S_K], s[S_FRAME], s[S_STATUS] = t, kf, nrows, status
    s[S_EVENT_T], s[S_REASON], s[S_FRESH] = event_t, reason, fresh
    s[S_W], s[S_W + 1], s[S_W + 2] = wx, wy, wz
    s[S_V], s[S_V + 1], s[S_V + 2] = vx, vy, vz
    s[S_LLEN], s[S_LHEAD] = llen, lhead
    s[S_HELD], s[S_HELD + 1] = hx, hy
    s[S_LOST_RUN], s[S_LOST_N], s[S_LOST], s[S_LOST_WHY] = lost_run, lost_n, lost_last, lost_why
    if rows:
        row = s[S_ROW:S_ROW + N_COLUMNS]
        row[0], row[1], row[2], row[3], row[4], row[5] = trow, px, py, mx, my, rx
        row[6], row[7], row[8], row[9], row[10], row[11] = ry, ux, uy, rwx, rwy, rwz
        for i in range(6):
            row[12 + i] = zs[i]
    return rows


@njit(cache=True, _nrt=True)
def _image_scratch(pf, pi):
    """raster.measure's int64 scratch for one member: the size of its camera's image in image
    mode (untouched beyond the marker's window), one element otherwise."""
    if pi[PI_IMAGE] == 0:
        return np.empty(1, dtype=np.int64)
    return np.empty(scratch_size(int(pf[PF_MK + MK_W]), int(pf[PF_MK + MK_H])), dtype=np.int64)


@njit(cache=True, _nrt=True)
def advance_serial(pf, pi, cp, wp, s, c, line, m, noise, seed_idx, base, frames, rec, rec_idx,
                   rows):
    """advance() on the calling thread: for one member or a few (no thread hand-off per call)."""
    for i in range(pf.shape[0]):
        r = rec_idx[i]
        rows[i] = _member(pf[i], pi[i], cp[i], wp[i], s[i], c[i], line[i], m[i],
                          noise[seed_idx[i]], base, frames, rec[max(r, 0)], r >= 0,
                          np.empty((7, 3, 4)), np.empty((3, 6)), np.empty(3), np.empty(3),
                          np.empty(6), np.empty(N_FBUF), _image_scratch(pf[i], pi[i]),
                          pi[i, PI_LAW], pi[i, PI_KIN], pi[i, PI_IMAGE])


@njit(cache=True, parallel=True, _nrt=True)
def advance(pf, pi, cp, wp, s, c, line, m, noise, seed_idx, base, frames, rec, rec_idx, rows):
    """Advance every running member by up to ``frames`` frames (members in parallel).

    noise (U, BLOCK, 2): the current block of standard normals of each seed, seed_idx (N,) int64
    the member's seed row; the frames used are base .. base + frames - 1 of the block. rec
    (R, frames, 19): rows of the members with rec_idx >= 0 (18 columns, an image member's 19 with
    the lost column); rows (N,) int64 out: rows produced.
    """
    n = pf.shape[0]
    for i in prange(n):
        r = rec_idx[i]
        rows[i] = _member(pf[i], pi[i], cp[i], wp[i], s[i], c[i], line[i], m[i],
                          noise[seed_idx[i]], base, frames, rec[max(r, 0)], r >= 0,
                          np.empty((7, 3, 4)), np.empty((3, 6)), np.empty(3), np.empty(3),
                          np.empty(6), np.empty(N_FBUF), _image_scratch(pf[i], pi[i]),
                          pi[i, PI_LAW], pi[i, PI_KIN], pi[i, PI_IMAGE])


@njit(cache=True, _nrt=True)
def advance_one(pf, pi, cp, wp, s, c, line, m, noise, seed_idx, base, frames, rec, rec_idx, rows,
                law, kin, image):
    """advance_serial compiled for one law id, one kinematics and one measurement (projection 0,
    image 1; every member has them).

    Compiled only through :func:`entry_one`, with law, kin and image as numba literals, so only
    that law, that motion and that measurement are typed and compiled: the first run of a fresh
    install compiles a fraction of the kernel (each other law on its first use, the render and
    detector on the first image-mode run).
    """
    for i in range(pf.shape[0]):
        r = rec_idx[i]
        rows[i] = _member(pf[i], pi[i], cp[i], wp[i], s[i], c[i], line[i], m[i],
                          noise[seed_idx[i]], base, frames, rec[max(r, 0)], r >= 0,
                          np.empty((7, 3, 4)), np.empty((3, 6)), np.empty(3), np.empty(3),
                          np.empty(6), np.empty(N_FBUF), _image_scratch(pf[i], pi[i]), law, kin,
                          image)


def entry_one(law: int, kin: int, image: int, args: tuple):
    """advance_one compiled for (law, kin, image) and for the array types of ``args`` (advance's
    first 15 arguments), as a function to call with them and (law, kin, image). Compiles it, or
    loads it from numba's cache, on first use; the compiled entry point is called directly,
    without the dispatcher's type checks."""
    sig = _sig_one(law, kin, image, args)
    if sig not in advance_one.overloads:
        advance_one.compile(sig)
    return advance_one.overloads[sig].entry_point


def _sig_one(law: int, kin: int, image: int, args: tuple) -> tuple:
    return tuple(typeof(a) for a in args) + (types.literal(law), types.literal(kin),
                                             types.literal(image))


def loaded_one(law: int, kin: int, image: int, args: tuple):
    """advance_one for (law, kin, image) and the array types of ``args`` if this process has it
    compiled or loaded from the cache already (as entry_one gives it), else None; never
    compiles."""
    cres = advance_one.overloads.get(_sig_one(law, kin, image, args))
    return None if cres is None else cres.entry_point


def cached_one(law: int, kin: int, image: int = 0) -> bool:
    """Whether numba's cache on disk holds advance_one for (law, kin, image), so a first use
    loads it instead of compiling. Best effort (it reads numba's cache index, not a public API):
    False when it cannot tell."""
    try:
        index = advance_one._cache._cache_file._load_index()
        sigs = [key[0] for key in index]
    except Exception:  # another numba's private layout: say "not known to be cached"
        return False
    return any(getattr(sig[-3], "literal_value", None) == law
               and getattr(sig[-2], "literal_value", None) == kin
               and getattr(sig[-1], "literal_value", None) == image for sig in sigs)
