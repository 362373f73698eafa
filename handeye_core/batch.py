"""Many runs at once: the closed loop of sim.py vectorised over a batch of parameter sets.

``run_batch(presets)`` returns the metrics of each preset, the same (to rounding) as
``Simulation(preset).run().metrics``: the same step order (sim.py's docstring), the same noise
sequence per seed (noise.py's blocks of standard normals), the same ADRC update order (adrc.py), the
same divergence and reach rules, and metrics with metrics.py's definitions. A member that stops
(diverged or reached) is frozen: it leaves the batch, its metrics are final, the others go on.

The metrics are accumulated as the batch steps; no per-step trace is kept (except for the members
named in ``record``, a debug hook used by the tests to compare trajectories with single runs).

What is vectorised: ADRC runs (controller.kind = "adrc") with point kinematics. Within such a
group, every member may have its own ADRC gains, noise (sigma, clip, seed), camera pose and
intrinsics, robot lag, speed limit and start, and divergence bounds; members that differ in anything
else (scenario, dt, frame period, substeps, delay, axis map, metrics settings) run in separate
groups. Everything else (the baselines and arm kinematics) falls back to single runs with
``Simulation``, so any list of presets is accepted.

Cost: about 0.1-0.2 us per run-step for 1024 ADRC members on one core (benchmarks/bench_batch.py);
memory: the state is a few (2, N) arrays plus one block of noise (4096 x 2 x N floats).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .camera import Camera
from .metrics import Metrics
from .noise import BLOCK
from .params import CameraParams, Preset
from .plant import AXIS_INDEX
from .scenarios import make_scenario
from .sim import DIVERGED, FINISHED, REACHED, RUNNING, RunResult, Simulation
from .trace import Trace

#: Fields a member of a vectorised group may set on its own; all else must match within a group.
MEMBER_FIELDS: dict[str, tuple[str, ...]] = {
    "controller": ("x", "y"),
    "noise": ("sigma_px", "clip_px", "seed"),
    # the camera's geometry; its timing (frame period, delay) sets the group's step structure
    "camera": tuple(n for n in CameraParams.model_fields if n not in ("frame_period_s",
                                                                        "delay_frames")),
    "robot": ("lag_tau_s", "speed_limit_mm_s", "start_px", "start_depth_mm"),
    "sim": ("diverge_px", "diverge_mm_s"),
    "meta": None,  # type: ignore[dict-item]  # not used by the simulation
    "expect": None,  # type: ignore[dict-item]
}
PROGRESS_FRAMES = 1000  # frames between two progress reports


@dataclass
class BatchResult:
    """Metrics of every member (input order), and the traces of the recorded members."""

    metrics: list[Metrics]
    traces: dict[int, Trace] = field(default_factory=dict)
    vectorised: int = 0  # members run by the vectorised engine
    single: int = 0  # members that fell back to single runs


def vectorisable(p: Preset) -> bool:
    """True when the vectorised engine can run this preset (ADRC, point kinematics)."""
    return p.controller.kind == "adrc" and p.robot.kinematics == "point"


def group_key(p: Preset) -> str:
    """Everything that must be equal across a vectorised group, as a JSON string."""
    data = p.model_dump(mode="json")
    for section, names in MEMBER_FIELDS.items():
        if names is None:
            data.pop(section, None)
        else:
            for name in names:
                data[section].pop(name, None)
    # Unused sub-tables of other controller kinds do not split groups.
    for name in ("ibvs", "broyden", "ladrc"):
        data["controller"].pop(name, None)
    data["robot"].pop("kinematics", None)
    return json.dumps(data, sort_keys=True)


Progress = Callable[[float], object]


def run_batch(presets: Sequence[Preset], record: Sequence[int] = (),
              progress: Progress | None = None) -> BatchResult:
    """Run every preset to its end; return their metrics (and traces of the ``record`` members).

    ``progress(fraction)`` is called every PROGRESS_FRAMES frames with the fraction of the
    batch's run-steps done; when it returns True the batch stops: the members still running get
    the metrics of what they ran so far, with status "running".
    """
    metrics: list[Metrics | None] = [None] * len(presets)
    traces: dict[int, Trace] = {}
    groups: dict[str, list[int]] = {}
    single: list[int] = []
    for i, p in enumerate(presets):
        if vectorisable(p):
            groups.setdefault(group_key(p), []).append(i)
        else:
            single.append(i)
    total = max(1, len(presets))
    done = 0
    stopped = False
    for ids in groups.values():
        want = [k for k, i in enumerate(ids) if i in set(record)]
        engine = AdrcBatch([presets[i] for i in ids], record=want)
        share = len(ids) / total
        base = done

        def report(frac: float, base: float = base, share: float = share) -> object:
            return progress(base + share * frac) if progress is not None else None

        stopped = engine.run(report if progress is not None else None, stop_now=stopped)
        done += share
        for k, i in enumerate(ids):
            metrics[i] = engine.metrics[k]
        for k, tr in engine.traces.items():
            traces[ids[k]] = tr
    for i in single:
        sim = Simulation(presets[i], record=True)
        if not stopped:
            sim.run()
        res = RunResult(sim.trace(), sim.metrics())
        metrics[i] = res.metrics
        if i in record:
            traces[i] = res.trace
        done += 1 / total
        if progress is not None and not stopped:
            stopped = bool(progress(done))
    n_vec = len(presets) - len(single)
    return BatchResult([m for m in metrics if m is not None], traces, n_vec, len(single))


def _member(values: list[float]) -> float | np.ndarray:
    """A per-member constant: one float when all members agree (cheaper), else an (N,) array."""
    first = values[0]
    if all(v == first for v in values):
        return float(first)
    return np.array(values, dtype=float)


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


class AdrcBatch:
    """N ADRC runs of one group (see group_key) stepped together; metrics accumulated online."""

    def __init__(self, presets: Sequence[Preset], record: Sequence[int] = ()):
        p0 = presets[0]
        n = len(presets)
        self.presets = presets
        self.n = n
        self.frame_dt = p0.frame_dt_s
        self.steps_per_frame = p0.steps_per_frame
        self.substeps = p0.controller.substeps
        self.h = self.frame_dt / self.substeps
        self.dt = p0.sim.dt_s
        self.delay = p0.camera.delay_frames
        self.duration = p0.scenario.duration_s
        self.scenario = make_scenario(p0.scenario)
        self.reach = p0.scenario.steps.reach_px if p0.scenario.kind == "steps" else 0.0
        self.catch_px, self.settle_s = p0.metrics.catch_px, p0.metrics.settle_s
        self.ix, self.iy = (AXIS_INDEX[a] for a in p0.robot.axis_map)
        self.record = list(record)

        cams = [Camera.from_params(p.camera) for p in presets]
        self.cam = [_member([float(c.R[i // 3, i % 3]) for c in cams]) for i in range(9)]
        self.cam += [_member([float(c.t[i]) for c in cams]) for i in range(3)]
        self.cam += [_member([c.fx for c in cams]), _member([c.fy for c in cams])]
        start = np.array([c.back_project(p.robot.start_px, p.robot.start_depth_mm)
                          for c, p in zip(cams, presets)]).T  # (3, N)

        def gain_pair(fn) -> np.ndarray:  # (2, N) from a function of (AxisGains) -> float
            return np.array([[fn(p.controller.x) for p in presets],
                             [fn(p.controller.y) for p in presets]], dtype=float)

        h = self.h
        # The same floats AdrcAxis.set_gains and update compute (h * r, δ^(α-1) in Python).
        g = {
            "hr": gain_pair(lambda a: h * a.r),
            "a0": gain_pair(lambda a: a.alpha0), "s0": gain_pair(lambda a: a.delta0 ** (a.alpha0 - 1.0)),
            "b1": gain_pair(lambda a: a.b1),
            "a1": gain_pair(lambda a: a.alpha1), "s1": gain_pair(lambda a: a.delta1 ** (a.alpha1 - 1.0)),
            "hb2": gain_pair(lambda a: h * a.b2),
            "a2": gain_pair(lambda a: a.alpha2), "s2": gain_pair(lambda a: a.delta2 ** (a.alpha2 - 1.0)),
            "k0": gain_pair(lambda a: a.k0),
            "a": gain_pair(lambda a: a.alpha), "s": gain_pair(lambda a: a.delta ** (a.alpha - 1.0)),
            "jh": gain_pair(lambda a: a.j_hat),
        }
        lag = []
        for p in presets:
            tau = p.robot.lag_tau_s
            lag.append(1.0 if tau == 0.0 else -math.expm1(-self.dt / tau))
        self.lag = _member(lag)
        self.limit = _member([p.robot.speed_limit_mm_s for p in presets])
        self.sigma = _member([p.noise.sigma_px for p in presets])
        self.clip = _member([p.noise.clip_px if p.noise.clip_px > 0.0 else math.inf for p in presets])
        self.bound_px = _member([p.sim.diverge_px for p in presets])
        self.bound_u = _member([p.sim.diverge_mm_s for p in presets])
        self.bound_text = [f"(|p| < {p.sim.diverge_px:g} px, |u| < {p.sim.diverge_mm_s:g} mm/s)"
                           for p in presets]

        seeds = sorted({p.noise.seed for p in presets})
        self._rngs = [np.random.default_rng(s) for s in seeds]
        self.seed_idx = np.array([seeds.index(p.noise.seed) for p in presets])
        self._raw: np.ndarray | None = None  # (U, BLOCK, 2) standard normals of every seed

        zeros2 = np.zeros((2, n))
        # Per-member state and accumulators; every array here has the member axis last.
        self.s: dict[str, np.ndarray] = {
            "ids": np.arange(n), **g,
            "z1": zeros2.copy(), "z2": zeros2.copy(), "z3": zeros2.copy(), "u": zeros2.copy(),
            "W": start.astype(float), "v": np.zeros((3, n)),
            "seed_idx": self.seed_idx,
            "catch": np.full(n, np.nan),
            "se2": zeros2.copy(), "smax": zeros2.copy(), "u2": zeros2.copy(),
            "umax": zeros2.copy(), "chat": zeros2.copy(),
            "line": np.zeros((self.delay + 1, 2, n)),
        }
        for name in ("lag", "limit", "sigma", "clip", "bound_px", "bound_u"):
            if isinstance(getattr(self, name), np.ndarray):
                self.s[name] = getattr(self, name)
        for i, c in enumerate(self.cam):
            if isinstance(c, np.ndarray):
                self.s[f"cam{i}"] = c
        self.metrics: list[Metrics | None] = [None] * n
        self.traces: dict[int, Trace] = {}
        self._rows: dict[int, list[tuple[float, ...]]] = {k: [] for k in self.record}
        self._noise: np.ndarray | None = None  # (BLOCK, 2, N_active) for the active members
        self._block_no = -1  # index of the noise block drawn last
        self._last_e = np.zeros((2, n))  # image error of the last row, px
        self.k = 0
        self.n_rows = 0  # rows recorded by every active member so far
        self.n_steady = 0

    # -- batch bookkeeping ------------------------------------------------------------------------
    def _get(self, name: str):
        return self.s[name] if name in self.s else getattr(self, name)

    def _camera(self) -> list:
        return [self.s.get(f"cam{i}", c) for i, c in enumerate(self.cam)]

    def _drop(self, keep: np.ndarray) -> None:
        """Remove the members where keep is False (they have been finalised)."""
        for name, arr in self.s.items():
            self.s[name] = arr[..., keep]
        if self._noise is not None:
            self._noise = self._noise[..., keep]
        if self._last_e.shape[-1] == keep.size:
            self._last_e = self._last_e[:, keep]

    def _next_noise_block(self) -> None:
        self._raw = np.stack([rng.standard_normal((BLOCK, 2)) for rng in self._rngs])
        self._gather_noise()

    def _gather_noise(self) -> None:
        idx = self.s["seed_idx"]
        if len(self._rngs) == 1 or self._raw is None:
            self._noise = None  # one seed: broadcast its block
        else:
            self._noise = np.ascontiguousarray(self._raw[idx].transpose(1, 2, 0))

    # -- results ----------------------------------------------------------------------------------
    def _finalise(self, which: np.ndarray, status: str, t: float, steps: int, t_last: float,
                  e: np.ndarray | None, reason: list[str] | None = None,
                  clock: float | None = None) -> None:
        """Write the metrics of the active members ``which`` (bool mask), stopped with status.

        t_last is the time of the last row (the chatter's span); clock the simulation clock when
        they stopped (their duration_s, as in compute_metrics), t_last when not given.
        """
        s = self.s
        duration = t_last if clock is None else clock
        pos = np.flatnonzero(which)
        for j in pos:
            i = int(s["ids"][j])
            if status == DIVERGED:
                self.metrics[i] = Metrics(status=status, duration_s=duration, steps=steps,
                                          diverged=True, diverged_at_s=t,
                                          diverge_reason=reason[j] if reason else "")
                continue
            if steps == 0:
                self.metrics[i] = Metrics(status=status, duration_s=0.0, steps=0)
                continue
            ns = self.n_steady
            if ns:
                rms = tuple(_num(math.sqrt(s["se2"][a, j] / ns)) for a in (0, 1))
                mx = tuple(_num(float(s["smax"][a, j])) for a in (0, 1))
            else:
                rms = mx = (None, None)
            span = t_last if t_last > 0 else math.nan
            catch = float(s["catch"][j])
            self.metrics[i] = Metrics(
                status=status, duration_s=duration, steps=steps,
                catch_up_s=catch if math.isfinite(catch) else None,
                steady_rms_px=rms, steady_max_px=mx,
                reach_s=t if status == REACHED else None,
                final_error_px=_num(math.hypot(e[0, j], e[1, j])),
                effort_rms_mm_s=tuple(_num(math.sqrt(s["u2"][a, j] / steps)) for a in (0, 1)),
                effort_max_mm_s=tuple(_num(float(s["umax"][a, j])) for a in (0, 1)),
                chatter_mm_s2=tuple(_num(float(s["chat"][a, j]) / span) for a in (0, 1)),
            )
        for j in pos:
            i = int(s["ids"][j])
            if i in self._rows:
                self.traces[i] = Trace.from_rows(self._rows.pop(i))

    # -- stepping ---------------------------------------------------------------------------------
    def run(self, progress: Progress | None = None, stop_now: bool = False) -> bool:
        """Step every member to its end; return True when progress() asked to stop."""
        frames = max(1, round(self.duration / self.frame_dt))
        stopped = stop_now
        with np.errstate(all="ignore"):  # diverging members may overflow before they are dropped
            while self.s["ids"].size and not stopped and not self._step():
                if progress is not None and self.k % PROGRESS_FRAMES == 0:
                    stopped = bool(progress(min(1.0, self.k / frames)))
        if self.s["ids"].size:  # stopped early: metrics of what ran so far
            t_last = 0.0 + (self.k - 1) * self.frame_dt if self.k else 0.0
            self._finalise(np.ones(self.s["ids"].size, bool), RUNNING, t_last, self.n_rows,
                           t_last, self._last_e, clock=self.k * self.frame_dt)
        for i, rows in self._rows.items():
            self.traces[i] = Trace.from_rows(rows)
        self._rows = {}
        return stopped

    def _step(self) -> bool:
        """One camera frame of every active member; True once the batch has ended."""
        s = self.s
        k = self.k
        t = 0.0 + k * self.frame_dt  # as Simulation: t = t0 + k frame_dt with t0 = 0
        t_prev = 0.0 + (k - 1) * self.frame_dt if k else 0.0
        if k // BLOCK != self._block_no:
            self._next_noise_block()
            self._block_no = k // BLOCK
        W = s["W"]
        wx, wy, wz = W[0], W[1], W[2]
        r00, r01, r02, r10, r11, r12, r20, r21, r22, t0, t1, t2, fx, fy = self._camera()
        zc = r20 * wx + r21 * wy + r22 * wz + t2
        bad = ~(zc > 1e-6)
        if bad.any():
            self._finalise(bad, DIVERGED, t, self.n_rows, t_prev if self.n_rows else 0.0, None,
                           ["the hand is not in front of the camera"] * bad.size, clock=t)
            self._drop(~bad)
            return self._step() if self.s["ids"].size else True  # this frame, for the rest
        n = wx.size
        P = np.empty((2, n))
        np.divide(fx * (r00 * wx + r01 * wy + r02 * wz + t0), zc, out=P[0])
        np.divide(fy * (r10 * wx + r11 * wy + r12 * wz + t1), zc, out=P[1])

        # 1. measurement: noise of frame k, then the delay line
        i = k % BLOCK
        z = self._raw[0, i][:, None] if self._noise is None else self._noise[i]
        noise = self._get("sigma") * z
        clip = self._get("clip")
        if not (isinstance(clip, float) and clip == math.inf):
            np.clip(noise, -clip, clip, out=noise)
        m = P + noise
        if self.delay:
            line = s["line"]
            line[k % (self.delay + 1)] = m
            m = line[max(0, k - self.delay) % (self.delay + 1)]

        # 2. target; at k = 0 the ADRCs start at rest on the first measurement
        rx, ry = self.scenario.target(t)
        ref = np.array([[rx], [ry]])
        if k == 0:
            s["z1"][:] = m
            s["z2"][:] = m
        # 3. ADRC update (adrc.py's order), (2, N) arrays: axis x in row 0, y in row 1
        z1, z2, z3, u = s["z1"], s["z2"], s["z3"], s["u"]
        hr, a0, s0, b1, a1, s1 = s["hr"], s["a0"], s["s0"], s["b1"], s["a1"], s["s1"]
        hb2, a2, s2, k0, a, sl, jh = s["hb2"], s["a2"], s["s2"], s["k0"], s["a"], s["s"], s["jh"]
        h = self.h
        for _ in range(self.substeps):
            f0 = _fal(z1 - ref, a0, s0)
            e = z2 - m
            ae = np.abs(e)
            f1 = _fal_abs(e, ae, a1, s1)
            f2 = _fal_abs(e, ae, a2, s2)
            z1 = z1 - hr * f0
            z2 = z2 + h * (z3 - b1 * f1 + jh * u)
            z3 = z3 - hb2 * f2
            u = k0 * _fal(z1 - z2, a, sl) - z3 / jh
        s["z1"], s["z2"], s["z3"] = z1, z2, z3
        u_prev, s["u"] = s["u"], u

        # 4. the row: metrics, the debug rows, divergence and reach
        if self._rows:
            self._record_rows(t, P, m, rx, ry, u, W, z1, z2, z3)
        e = P - ref
        self.n_rows += 1
        steps = self.n_rows
        ae = np.abs(e)
        if np.isnan(s["catch"]).any():
            inside = (ae[0] < self.catch_px) & (ae[1] < self.catch_px)
            s["catch"][inside & np.isnan(s["catch"])] = t
        if t >= self.settle_s:
            self.n_steady += 1
            s["se2"] += e * e
            np.maximum(s["smax"], ae, out=s["smax"])
        s["u2"] += u * u
        au = np.abs(u)
        np.maximum(s["umax"], au, out=s["umax"])
        if k:
            s["chat"] += np.abs(u - u_prev)
        b, bu = self._get("bound_px"), self._get("bound_u")
        ap = np.abs(P)
        if not (np.max(ap) < np.min(b) and np.max(ae) < np.min(b) and np.max(au) < np.min(bu)):
            ok = (ap < b).all(0) & (ae < b).all(0) & (au < bu).all(0)
            if not ok.all():
                reason = ["the image position, its error or the command left the sane bound "
                          + self.bound_text[int(i)] for i in s["ids"]]
                self._finalise(~ok, DIVERGED, t, steps, t, None, reason)
                self._drop(ok)
                e, m = e[:, ok], m[:, ok]
        if self.reach > 0.0 and self.scenario.is_final(t):
            done = np.hypot(m[0] - rx, m[1] - ry) < self.reach
            if done.any():
                self._finalise(done, REACHED, t, steps, t, e)
                self._drop(~done)
                e = e[:, ~done]
        if not s["ids"].size:
            return True

        # 5. the hand integrates the held command over the frame
        self._last_e = e
        self._advance(s["u"])
        self.k += 1
        t_next = 0.0 + self.k * self.frame_dt
        if t_next >= self.duration - 1e-9:
            self._finalise(np.ones(s["ids"].size, bool), FINISHED, t, steps, t, e, clock=t_next)
            self._drop(np.zeros(s["ids"].size, bool))
            return True
        return False

    def _advance(self, u: np.ndarray) -> None:
        s = self.s
        n = u.shape[1]
        cmd = np.zeros((3, n))
        cmd[self.ix] = u[0]
        cmd[self.iy] = u[1]
        v, W = s["v"], s["W"]
        lag, limit, dt = self._get("lag"), self._get("limit"), self.dt
        limited = not (isinstance(limit, float) and limit == 0.0)
        for _ in range(self.steps_per_frame):
            v += lag * (cmd - v)
            if limited:
                speed = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                over = (limit > 0.0) & (speed > limit)
                if over.any():
                    scale = np.where(over, limit / np.where(over, speed, 1.0), 1.0)
                    v *= scale
            W += v * dt

    def _record_rows(self, t, P, m, rx, ry, u, W, z1, z2, z3) -> None:
        ids = self.s["ids"]
        for i in self._rows:
            pos = np.flatnonzero(ids == i)
            if pos.size:
                j = int(pos[0])
                self._rows[i].append((t, P[0, j], P[1, j], m[0, j], m[1, j], rx, ry, u[0, j],
                                      u[1, j], W[0, j], W[1, j], W[2, j], z1[0, j], z2[0, j],
                                      z3[0, j], z1[1, j], z2[1, j], z3[1, j]))


def _fal_abs(e: np.ndarray, ae: np.ndarray, alpha: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """fal(e, α, δ) given |e| and the slope δ^(α-1) of the linear zone.

    For 0 < α <= 1, |e|^α < |e| δ^(α-1) exactly when |e| > δ, so the magnitude is the smaller of
    the two (no branch, no mask); the sign is e's.
    """
    out = np.power(ae, alpha)
    np.minimum(out, ae * slope, out=out)
    return np.copysign(out, e, out=out)


def _fal(e: np.ndarray, alpha: np.ndarray, slope: np.ndarray) -> np.ndarray:
    return _fal_abs(e, np.abs(e), alpha, slope)
