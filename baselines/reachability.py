"""Strategy ``reachable-angles``: exact existence of time-varying formation angles (beyond Section IV-D).

Strategy D searches a two-parameter family (eq. 40-42); this strategy decides whether *any* angle
path theta_i(t) keeps robot i's target in view, and returns one close to theta_0i. d_i = d_0i.

The constraint (Proposition 1, eq. 17 with ddot = 0, thetadot kept as in eq. 25-26). With
x = theta - theta_0 (the deviation), u the usable half-angle (beta - beta_R - margin, < pi/2) and
W = omega_t + thetadot, |beta_ri| <= u says that the point (v cos th, v sin th - d W) lies in the
cone of directions [theta_0 - u, theta_0 + u]; for u < pi/2 that cone is the intersection of two
half-planes, so the FOV holds iff

    (c1)  v sin(x + u) >= d W cos(theta_0 - u)      and      (c2)  v sin(x - u) <= d W cos(theta_0 + u),

both *linear* in thetadot for a fixed theta. For a fixed thetadot each is an interval of x inside
the window |x| <= pi/2 (sin is unimodal there), so the feasible set at one time is, row by row of a
thetadot grid, one interval of x: what the propagation below works on.

The dynamics. |thetadot| <= W_max and |thetaddot| <= A_max; between samples the acceleration is
constant, so theta is C1 and piecewise quadratic and thetadot piecewise linear.

* Inner set (paths that exist): thetadot on a grid of step eps = A_max h / r at the samples,
  transitions j -> j' with |j' - j| <= r (|thetaddot| <= A_max exactly), x' = x + h (thd_j + thd_j')/2
  (exact for constant acceleration); the FOV is checked at the samples with the half-angle reduced
  by a slack sigma, and the final path on a grid 4x finer.
* Outer set (a proof of infeasibility): thetadot cells of width eps instead of points, every
  transition a continuous path can make between them (|dthd| <= A h + eps), the drift widened by
  A h^2 / 4 (the most a bounded acceleration adds to the integral of thetadot over a step), the
  FOV at the samples with no slack and the most favourable thetadot of the cell. Every continuous
  path obeying the bounds lies inside it, so when it empties at time t_k no path exists.

Forward propagation of the outer set gives the proof (and the time the set empties); forward and
backward propagation of the inner set give the viable tube; a path is then drawn through it by a
time-optimal (bang-bang braking) tracking of clip(theta_0, tube), every step chosen among the
successors that stay viable, so it never leaves the tube and sits on theta_0 wherever the tube
allows. When the inner set is empty but the outer one is not, the grid is refined (r doubled, sigma
halved) up to ``MAX_LEVEL`` times.

Why hand-written: the sets are unions of intervals along a thetadot grid, propagated with a shear;
no library propagates these (polytope tools need convex sets, and the FOV set is not convex), and
the loops are compiled with numba.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from enclose_env.util.compiled import njit_cached
from enclose_env.references import FormationState, compute_references
from enclose_env.target import TargetMotion

from baselines import constraints as C
from baselines.constraints import InfeasiblePlanError
from baselines.plan import FormationPlan

#: deviations |theta - theta_0| considered (rad); the FOV set is one interval per thetadot inside it
WINDOW = 0.5 * math.pi
#: refinement levels: r = R0 * 2**level rows per acceleration step, sigma = SIGMA0 / 2**level
R0 = 1
SIGMA0 = 4e-4
MAX_LEVEL = 2
#: most thetadot rows (memory bound: 3 (T, rows) float arrays per pass)
MAX_ROWS = 801


class ReachabilityError(Exception):
    """No path exists (``proven``) or none was found at the finest grid; ``time_index`` is the
    first sample at which the set of reachable angles is empty."""

    def __init__(self, proven: bool, time_index: int, level: int):
        self.proven, self.time_index, self.level = proven, int(time_index), int(level)
        super().__init__(f"reachable set empty at sample {time_index} (proven={proven})")


def fov_rows(v: np.ndarray, w: np.ndarray, d: float, theta0: float, usable: float,
             thd_lo: np.ndarray, thd_hi: np.ndarray, window: float = WINDOW,
             max_speed: np.ndarray | float | None = None, hull: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The x = theta - theta_0 interval of (c1), (c2) and the speed limit for every sample and row.

    v, w (T,); ``thd_lo``/``thd_hi`` (R,) bound the row's thetadot (equal for points); each
    constraint takes its most favourable thetadot in the row (the union over the row, for cells).
    ``max_speed`` (scalar or (T,), None: no limit): the reference's exact speed (eq. 12 with
    ddot = 0), |p'|^2 = v^2 + d^2 W^2 - 2 v d W sin(theta) <= max_speed^2 with W = omega_t + thetadot,
    which for a fixed W is an arc of theta; where it cuts the FOV interval in two, ``hull`` keeps the
    hull of the pieces (outer sets), else the longest piece (inner sets: every point kept is feasible).
    Returns lo, hi (T, R) inside [-window, window]; lo > hi means empty.
    """
    v = np.ascontiguousarray(v, dtype=float)
    w = np.ascontiguousarray(w, dtype=float)
    cl, cu = math.cos(theta0 - usable), math.cos(theta0 + usable)
    # (c1) wants d W cos(th0 - u) small, (c2) wants d W cos(th0 + u) large
    t1 = np.ascontiguousarray(thd_lo if cl >= 0 else thd_hi, dtype=float)
    t2 = np.ascontiguousarray(thd_hi if cu >= 0 else thd_lo, dtype=float)
    lo = np.empty((v.size, t1.size))
    hi = np.empty_like(lo)
    _fov_rows(v, w, float(d), cl, cu, float(usable), t1, t2, float(window), lo, hi)
    if max_speed is not None:
        vmax = np.ascontiguousarray(np.broadcast_to(np.asarray(max_speed, dtype=float), v.shape))
        _speed_rows(v, w, float(d), float(theta0), vmax, np.ascontiguousarray(thd_lo, dtype=float),
                    np.ascontiguousarray(thd_hi, dtype=float), bool(hull), lo, hi)
    return lo, hi


@njit_cached(nogil=True)
def _speed_rows(v, w, d, theta0, vmax, t_lo, t_hi, hull, lo, hi):
    """Intersect lo, hi (T, R) in place with the speed limit (see :func:`fov_rows`). For a cell the
    most favourable W is the one closest to 0: the arc only grows as |W| falls (for v <= max_speed)."""
    for k in range(v.size):
        for j in range(t_lo.size):
            a, b = lo[k, j], hi[k, j]
            if a > b:
                continue
            W = min(max(0.0, w[k] + t_lo[j]), w[k] + t_hi[j])  # closest to 0 in the row
            if W == 0.0:
                if v[k] > vmax[k]:
                    lo[k, j], hi[k, j] = np.inf, -np.inf
                continue
            if v[k] <= 0.0:  # |p'| = d |W|
                if d * abs(W) > vmax[k]:
                    lo[k, j], hi[k, j] = np.inf, -np.inf
                continue
            # sign(W) sin(theta0 + x) >= s
            s = (v[k] * v[k] + d * d * W * W - vmax[k] * vmax[k]) / (2.0 * v[k] * d * abs(W))
            if s <= -1.0:
                continue
            if s > 1.0:
                lo[k, j], hi[k, j] = np.inf, -np.inf
                continue
            ph = theta0 if W > 0.0 else theta0 + math.pi
            a0 = math.asin(s)
            # allowed x: [a0 - ph, pi - a0 - ph] + 2 pi n; [a, b] spans at most pi
            base = a0 - ph
            n = math.floor((a - base) / (2.0 * math.pi)) - 1
            best_lo, best_hi = np.inf, -np.inf
            for q in range(4):
                pl = base + 2.0 * math.pi * (n + q)
                ph_ = pl + math.pi - 2.0 * a0
                ql, qh = max(pl, a), min(ph_, b)
                if ql > qh:
                    continue
                if hull:
                    best_lo, best_hi = min(best_lo, ql), max(best_hi, qh)
                elif qh - ql > best_hi - best_lo:
                    best_lo, best_hi = ql, qh
            lo[k, j], hi[k, j] = best_lo, best_hi


@njit_cached(nogil=True)
def _fov_rows(v, w, d, cl, cu, u, t1, t2, window, lo, hi):
    for k in range(v.size):
        for j in range(t1.size):
            q1 = d * (w[k] + t1[j]) * cl
            q2 = d * (w[k] + t2[j]) * cu
            if v[k] > 0.0:
                s1, s2 = q1 / v[k], q2 / v[k]
            else:  # at rest the constraints do not depend on x: all or nothing
                s1 = -np.inf if q1 <= 0.0 else np.inf
                s2 = np.inf if q2 >= 0.0 else -np.inf
            if s1 > 1.0 or s2 < -1.0:
                lo[k, j], hi[k, j] = np.inf, -np.inf
                continue
            a, b = -window, window
            # (c1): sin(x + u) >= s1, x + u in [u - pi/2, u + pi/2]: x in [asin s1 - u, pi - asin s1 - u]
            if s1 > -1.0:
                a1 = math.asin(s1)
                a = max(a, a1 - u)
                b = min(b, math.pi - a1 - u)
            # (c2): sin(x - u) <= s2, x - u in [-pi/2 - u, pi/2 - u]: x in [-pi - asin s2 + u, asin s2 + u]
            if s2 < 1.0:
                a2 = math.asin(s2)
                a = max(a, -math.pi - a2 + u)
                b = min(b, a2 + u)
            lo[k, j], hi[k, j] = a, b


@njit_cached(nogil=True)
def _merge(los, his, n, flo, fhi, hull):
    """Intersect the union of n intervals with [flo, fhi]: the hull (outer) or the longest
    connected piece (inner, so every point kept belongs to the union). Returns (lo, hi)."""
    # insertion sort by lo (n is small)
    for a in range(1, n):
        kl, kh = los[a], his[a]
        b = a - 1
        while b >= 0 and los[b] > kl:
            los[b + 1], his[b + 1] = los[b], his[b]
            b -= 1
        los[b + 1], his[b + 1] = kl, kh
    best_lo, best_hi = np.inf, -np.inf
    cur_lo, cur_hi = np.inf, -np.inf
    for a in range(n + 1):
        if a < n and los[a] > his[a]:
            continue
        if a < n and cur_lo <= cur_hi and los[a] <= cur_hi:
            cur_hi = max(cur_hi, his[a])
            continue
        if cur_lo <= cur_hi:  # close the current piece
            lo, hi = max(cur_lo, flo), min(cur_hi, fhi)
            if hull:
                if lo <= hi:
                    best_lo, best_hi = min(best_lo, lo), max(best_hi, hi)
            elif hi - lo > best_hi - best_lo:
                best_lo, best_hi = lo, hi
        if a < n:
            cur_lo, cur_hi = los[a], his[a]
    return best_lo, best_hi


@njit_cached(nogil=True)
def propagate(flo, fhi, thd, h, reach, widen, backward, hull, band=np.inf):
    """Forward (or backward) propagation of the per-row x intervals through the FOV rows.

    flo, fhi (T, R): the FOV rows; thd (R,) row thetadots; h (T-1,) steps; ``reach``: rows reachable
    in one step; ``widen`` (T-1,): drift widening; ``band``: |x| <= band as well. Returns lo, hi (T, R) and the first sample whose
    set is empty (-1 if none; for backward passes the last such sample).
    """
    T, R = flo.shape
    lo = np.full((T, R), np.inf)
    hi = np.full((T, R), -np.inf)
    los = np.empty(2 * reach + 1)
    his = np.empty(2 * reach + 1)
    k0 = T - 1 if backward else 0
    any_ok = False
    for j in range(R):
        lo[k0, j], hi[k0, j] = max(flo[k0, j], -band), min(fhi[k0, j], band)
        if lo[k0, j] <= hi[k0, j]:
            any_ok = True
    if not any_ok:
        return lo, hi, k0
    for s in range(1, T):
        k = T - 1 - s if backward else s
        kp = k + 1 if backward else k - 1
        step = h[k] if backward else h[kp]
        wd = widen[k] if backward else widen[kp]
        any_ok = False
        for j in range(R):
            fl, fh = max(flo[k, j], -band), min(fhi[k, j], band)
            if fl > fh:
                continue
            n = 0
            for jp in range(max(0, j - reach), min(R, j + reach + 1)):
                if lo[kp, jp] > hi[kp, jp]:
                    continue
                off = 0.5 * step * (thd[j] + thd[jp])
                if backward:  # x_k = x_{k+1} - off
                    a, b = lo[kp, jp] - off - wd, hi[kp, jp] - off + wd
                else:
                    a, b = lo[kp, jp] + off - wd, hi[kp, jp] + off + wd
                # clipped to the FOV row first: most candidates then coincide or vanish
                a, b = max(a, fl), min(b, fh)
                if a <= b:
                    los[n], his[n] = a, b
                    n += 1
            if n == 0:
                continue
            # usually the candidates share a point: their union is then their hull
            a, b, amax, bmin = los[0], his[0], los[0], his[0]
            for q in range(1, n):
                a, b = min(a, los[q]), max(b, his[q])
                amax, bmin = max(amax, los[q]), min(bmin, his[q])
            if amax > bmin and not hull:
                a, b = _merge(los, his, n, fl, fh, hull)
            lo[k, j], hi[k, j] = a, b
            if a <= b:
                any_ok = True
        if not any_ok:
            return lo, hi, k
    return lo, hi, -1


@njit_cached(nogil=True)
def extract(blo, bhi, tube_lo, tube_hi, thd, h, reach, accel, start_row, x0):
    """A path through the viable sets (blo, bhi) (T, R), tracking clip(0, tube) with a
    time-optimal braking law (desired thd = sign(e) sqrt(accel |e|)), each step chosen among the
    successors that stay viable. Returns x (T,) and rows (T,)."""
    T, R = blo.shape
    x = np.empty(T)
    rows = np.empty(T, dtype=np.int64)
    x[0], rows[0] = x0, start_row
    eps = thd[1] - thd[0] if R > 1 else 1.0
    dead = eps * eps / max(accel, 1e-300)
    for k in range(T - 1):
        j = rows[k]
        r = max(tube_lo[k + 1], min(tube_hi[k + 1], 0.0))
        e = r - x[k]
        want = 0.0 if abs(e) < dead else math.copysign(math.sqrt(accel * abs(e)), e)
        best, best_cost, best_x = -1, np.inf, 0.0
        for jp in range(max(0, j - reach), min(R, j + reach + 1)):
            if blo[k + 1, jp] > bhi[k + 1, jp]:
                continue
            xn = x[k] + 0.5 * h[k] * (thd[j] + thd[jp])
            tol = 1e-12 + 1e-12 * abs(xn)
            if xn < blo[k + 1, jp] - tol or xn > bhi[k + 1, jp] + tol:
                continue
            cost = abs(thd[jp] - want)
            if cost < best_cost:
                best, best_cost, best_x = jp, cost, min(max(xn, blo[k + 1, jp]), bhi[k + 1, jp])
        if best < 0:  # cannot happen for exact viable sets; reported as a failure to the caller
            rows[k + 1:] = -1
            return x, rows
        rows[k + 1], x[k + 1] = best, best_x
    return x, rows


@dataclass(frozen=True)
class RobotPath:
    """theta(t) of one robot: theta, thetadot at every knot and a constant thetaddot in every
    interval (C1, piecewise quadratic), held with constant thetadot beyond the ends; with
    ``smooth`` = s > 0 s, its moving average over [t - s/2, t + s/2] (C2: thetaddot is then
    continuous and piecewise linear; averaging keeps |thetadot| <= W and |thetaddot| <= A)."""

    t: np.ndarray  # (T,)
    theta: np.ndarray  # (T,)
    thetadot: np.ndarray  # (T,)
    thetaddot: np.ndarray  # (T-1,)
    level: int = 0
    slack: float = 0.0
    smooth: float = 0.0

    def _raw(self, tq: np.ndarray, integral: bool = False):
        tq = np.asarray(tq, dtype=float)
        k = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, self.t.size - 2)
        a = self.thetaddot[k]
        after, before = tq > self.t[-1], tq < self.t[0]
        a = np.where(after | before, 0.0, a)
        k = np.where(after, self.t.size - 1, np.where(before, 0, k))
        tau = tq - self.t[k]
        th0, thd0 = self.theta[k], self.thetadot[k]
        if integral:  # int_{t_0}^{tq} theta, exact for the piecewise quadratic
            h = np.diff(self.t)
            seg = h * (self.theta[:-1] + h * (0.5 * self.thetadot[:-1] + h * self.thetaddot / 6.0))
            cum = np.concatenate([[0.0], np.cumsum(seg)])
            return cum[k] + tau * (th0 + tau * (0.5 * thd0 + tau * a / 6.0))
        return th0 + thd0 * tau + 0.5 * a * tau * tau, thd0 + a * tau, a

    def __call__(self, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta, thetadot, thetaddot at times ``tq``."""
        if self.smooth <= 0:
            return self._raw(tq)
        tq = np.asarray(tq, dtype=float)
        s = self.smooth
        lo, hi = tq - 0.5 * s, tq + 0.5 * s
        th = (self._raw(hi, True) - self._raw(lo, True)) / s
        th_hi, thd_hi, _ = self._raw(hi)
        th_lo, thd_lo, _ = self._raw(lo)
        return th, (th_hi - th_lo) / s, (thd_hi - thd_lo) / s


def solve_robot(t: np.ndarray, v: np.ndarray, w: np.ndarray, d: float, theta0: float, usable: float,
                thetadot_max: float, thetaddot_max: float, level: int = 0, slack_scale: float = 1.0,
                extra_slack: float = 0.0, speed_inner: np.ndarray | float | None = None,
                speed_outer: np.ndarray | float | None = None) -> RobotPath:
    """The reachable-angles path of one robot on the samples ``t`` (see the module docstring).

    ``speed_inner`` / ``speed_outer`` (scalar or (T,), None: none): the exact limit on the
    reference's speed (:func:`fov_rows`) in the inner set (kept a little inside the real limit, so
    the path also keeps it between samples) and in the outer one (the real limit or looser, so the
    proof covers every path). Raises :class:`ReachabilityError` (``proven=True`` when the outer set
    empties) otherwise.
    """
    t = np.asarray(t, dtype=float)
    h = np.diff(t)
    if not (0 < usable < 0.5 * math.pi):
        raise ValueError(f"usable half-angle = {usable!r} rad must be in (0, pi/2) for reachable-angles")
    W_t = np.broadcast_to(np.asarray(thetadot_max, dtype=float), t.shape)  # (T,) per-sample bound
    W, A = float(W_t.max()), float(thetaddot_max)
    hmin, hmax = float(h.min()), float(h.max())
    if W > 0 and A > 0:
        eps = A * hmin / (R0 * 2**level)
        J = int(W / eps)
        if J < 1 or J > (MAX_ROWS - 1) // 2:  # the rows must reach +-W (the outer cells assume it)
            J = min(max(J, 1), (MAX_ROWS - 1) // 2)
            eps = W / J
        # inner: |thd_j' - thd_j| <= A h on every step exactly
        reach = int(math.floor(A * hmin / eps * (1 + 1e-12)))
        # outer: any continuous path's thd moves by <= A h, plus a cell width either end
        oreach = int(math.ceil(A * hmax / eps)) + 2
    else:
        eps, J, reach, oreach = max(W, 0.0), 0, 0, 0
    thd = eps * np.arange(-J, J + 1, dtype=float)  # (R,)
    zero = np.zeros_like(h)
    sigma = slack_scale * SIGMA0 / 2**level + extra_slack
    flo, fhi = fov_rows(v, w, d, theta0, usable - sigma, thd, thd, max_speed=speed_inner)
    # rows faster than the sample's bound are empty (for cells: when all of the cell is)
    flo[np.abs(thd)[None, :] > W_t[:, None] * (1 + 1e-12)] = np.inf
    blo, bhi, bempty = propagate(flo, fhi, thd, h, reach, zero, True, False)
    if bempty >= 0:
        # outer: cells around the rows covering [-W, W] (the end cells reach +-W), drift widened
        # by a cell width (|thd - row| <= eps) and A h^2 / 4
        c_lo, c_hi = thd - 0.5 * eps, thd + 0.5 * eps
        c_lo[0], c_hi[-1] = -W, W
        olo, ohi = fov_rows(v, w, d, theta0, usable, c_lo, c_hi, max_speed=speed_outer, hull=True)
        slowest = np.where((c_lo <= 0) & (c_hi >= 0), 0.0, np.minimum(np.abs(c_lo), np.abs(c_hi)))
        olo[slowest[None, :] > W_t[:, None] * (1 + 1e-12)] = np.inf
        owiden = eps * h + 0.25 * A * h * h + 1e-12
        _, _, oempty = propagate(olo, ohi, thd, h, oreach, owiden, False, True)
        if oempty >= 0:
            raise ReachabilityError(True, oempty, level)
        if level < MAX_LEVEL:
            return solve_robot(t, v, w, d, theta0, usable, W_t, A, level + 1, slack_scale, extra_slack,
                               speed_inner, speed_outer)
        _, _, fempty = propagate(flo, fhi, thd, h, reach, zero, False, False)
        raise ReachabilityError(False, max(fempty, 0), level)
    # every path crosses every B_k, so max_k dist(0, B_k) bounds max |x| from below; the band of
    # that half-width is tried first (then it is the least max deviation), widened by bisection
    # (with the forward set too: states both reachable and viable)
    rlo, rhi, _ = propagate(flo, fhi, thd, h, reach, zero, False, False)
    tlo, thi = np.maximum(rlo, blo), np.minimum(rhi, bhi)
    ok = tlo <= thi
    r = np.clip(0.0, np.where(ok, tlo, np.inf).min(axis=1), np.where(ok, thi, -np.inf).max(axis=1))
    band_lo = float(np.max(np.abs(r)))
    band = band_lo * (1 + 1e-9) + 1e-12
    sets = propagate(flo, fhi, thd, h, reach, zero, True, False, band)
    if sets[2] >= 0:  # widen by 2, 4, 8, ... deg until viable, then one bisection step
        lo_b, hi_b, step = band, band, math.radians(2.0)
        while True:
            hi_b = min(band + step, WINDOW)
            trial = propagate(flo, fhi, thd, h, reach, zero, True, False, hi_b)
            if trial[2] < 0 or hi_b >= WINDOW:
                break
            lo_b, step = hi_b, 2.0 * step
        sets = trial if trial[2] < 0 else (blo, bhi, -1)
        mid = 0.5 * (lo_b + hi_b)
        trial = propagate(flo, fhi, thd, h, reach, zero, True, False, mid)
        if trial[2] < 0:
            sets, hi_b = trial, mid
        band = hi_b
    blo, bhi = sets[0], sets[1]
    ok = blo <= bhi
    tube_lo = np.where(ok, blo, np.inf).min(axis=1)
    tube_hi = np.where(ok, bhi, -np.inf).max(axis=1)
    # start: the viable state closest to theta_0, preferring small |thetadot|
    x0s = np.clip(0.0, blo[0], bhi[0])
    score = np.where(ok[0], np.abs(x0s) + 1e-9 * np.abs(thd), np.inf)
    j0 = int(np.argmin(score))
    x, rows = extract(blo, bhi, tube_lo, tube_hi, thd, h, reach, A if A > 0 else 1.0, j0, float(x0s[j0]))
    if rows[-1] < 0:  # pragma: no cover - viable sets are closed under the chosen successors
        raise ReachabilityError(False, int(np.argmax(rows < 0)), level)
    thetadot = thd[rows]
    return RobotPath(t=t, theta=theta0 + x, thetadot=thetadot, thetaddot=np.diff(thetadot) / h,
                     level=level, slack=sigma)


# ---------------------------------------------------------------------- the strategy
#: caps on the derived bounds (rad/s, rad/s^2): the bounds are min(cap, unicycle rule)
THETADOT_CAP = 0.1
THETADDOT_CAP = 0.1
#: 1 / (the share of the turn-rate headroom left to thetaddot); see derived_bounds
TURN_SHARE_INV = 4.0
#: width of the moving average that makes theta C2, in samples
SMOOTH_SAMPLES = 2
#: share of max_speed the inner set keeps free, so the path keeps the limit between samples too
SPEED_SLACK = 5e-3


def derived_bounds(v: np.ndarray, w: np.ndarray, d: float, max_speed: float, max_turn_rate: float,
                   thetadot_cap: float = THETADOT_CAP, thetaddot_cap: float = THETADDOT_CAP) -> tuple[np.ndarray, float]:
    """The bounds |thetadot| <= W and |thetaddot| <= A of the propagation.

    W (T,), per sample, is only the cap, or less where the speed limit rules out faster rows for
    every angle: |p'| >= d |omega_t + thetadot| - v_t (eq. 12), so |thetadot| > (max_speed + v_t) / d
    + |omega_t| breaks it anyway. The speed limit itself is not a bound on thetadot alone: it
    depends on theta too (|p'|^2 = v_t^2 + d^2 W^2 - 2 v_t d W sin theta), and the propagation
    applies it exactly, row by row (:func:`fov_rows`). A: thetaddot enters omega_ri (eq. 13) as
    d thetaddot v_t cos(theta) / |p'|^2 ~ d thetaddot / v_t, so A = (max_turn_rate - max |omega_t|)
    min(v_t) / (4 d) leaves a quarter of the turn-rate headroom to it (more makes omega_ri swing by
    tenths of rad/s for a target turning at hundredths); the plan's v_ri and omega_ri are then
    checked on the fine grid and A halved until they hold. Both capped, >= 0.
    """
    v, w = np.abs(np.asarray(v, float)), np.abs(np.asarray(w, float))
    W = (max_speed + v) / d + w
    A = (max_turn_rate - float(np.max(w))) * float(np.min(v)) / (TURN_SHARE_INV * d)
    return np.clip(W, 0.0, thetadot_cap), float(np.clip(A, 0.0, thetaddot_cap))


def fine_grid(t: np.ndarray, factor: int = 4) -> np.ndarray:
    """``t`` with factor - 1 points inserted evenly in every interval; ((T-1) factor + 1,)."""
    f = np.arange(factor) / factor
    return np.concatenate([(t[:-1, None] + f * np.diff(t)[:, None]).ravel(), t[-1:]])


@dataclass(frozen=True, eq=False)
class ReachableAnglesPlan(FormationPlan):
    """d_i = d_0i; theta_i(t) = theta_0i, or the robot's :class:`RobotPath` (C1, piecewise quadratic)."""

    radii: np.ndarray = None  # (N,)
    paths: tuple = ()  # N entries: RobotPath or None (theta_0i held)

    def formation(self, t) -> FormationState:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        f = FormationState.constant(self.radii, self.formation_angles, t.size)
        for i, p in enumerate(self.paths):
            if p is not None:
                f.theta[:, i], f.thetadot[:, i], f.thetaddot[:, i] = p(t)
        return f


def _check_path(path: RobotPath, i: int, sf, tf, radii, angles, usable: float, max_speed: float,
                max_turn_rate: float) -> tuple[float, bool]:
    """Robot i's FOV excess max(|beta_ri| - usable) on the fine grid (eq. 15, from the references)
    and whether its v_ri, omega_ri keep the unicycle limits wherever the same angles held still
    (thetadot = thetaddot = 0) keep them: the target's own motion may already exceed them, which no
    angle path can mend."""
    one = angles[i:i + 1]
    f = FormationState.constant(radii[i:i + 1], one, tf.size)
    f.theta[:, 0], f.thetadot[:, 0], f.thetaddot[:, 0] = path(tf)
    ref = compute_references(sf, f, one)
    excess = float(np.max(np.abs(ref.bearing[:, 0]) - usable))
    f.thetadot[:, 0] = f.thetaddot[:, 0] = 0.0
    held = compute_references(sf, f, one)
    v_ok = ref.v[:, 0] <= np.maximum(max_speed, held.v[:, 0]) * (1 + 1e-9)
    w_ok = np.abs(ref.omega[:, 0]) <= np.maximum(max_turn_rate, np.abs(held.omega[:, 0])) * (1 + 1e-9)
    return excess, bool(np.all(v_ok) and np.all(w_ok))


def plan_reachable(motion: TargetMotion, t: np.ndarray, radii: np.ndarray, angles: np.ndarray, beta, *,
                   target_radius: float = 0.0, fov_margin: float = 0.0, max_speed=1.5,
                   max_turn_rate=1.0, thetadot_max: float | None = None,
                   thetaddot_max: float | None = None, strategy: str = "reachable-angles", evaluate=None):
    """Plan every robot on the samples ``t`` and check the plan on the grid 4x finer.

    Returns (plan, info); raises :class:`InfeasiblePlanError` naming the robots and the time at
    which their set of reachable angles empties (proven), or at which no path was found at the
    finest grid (``proven`` False in the message), or where the unicycle limits fail. ``evaluate``
    (default ``motion.evaluate``) gives the target's state at given times (a memoising one saves
    the caller evaluating the fine grid again).
    """
    evaluate = motion.evaluate if evaluate is None else evaluate
    t = np.ascontiguousarray(t, dtype=float)
    st = evaluate(t)
    tf = fine_grid(t)
    sf = evaluate(tf)
    n = angles.size
    usable = C.effective_fov(beta, target_radius, radii, fov_margin)  # (N,)
    vmax = np.broadcast_to(np.asarray(max_speed, dtype=float), (n,))  # one limit or one per robot
    wmax = np.broadcast_to(np.asarray(max_turn_rate, dtype=float), (n,))
    if np.any(usable >= 0.5 * math.pi) or np.any(usable <= 0):
        raise ValueError(f"reachable-angles needs a usable half-angle in (0, 90) deg, got "
                         f"{np.degrees(usable).round(3).tolist()} deg (fov_half_angle - target size - fov_margin)")
    # robots whose prescribed angle keeps the target in view on the fine grid keep it (eq. 39)
    rigid = compute_references(sf, FormationState.constant(radii, angles, tf.size), angles)
    moved = np.flatnonzero(np.any(np.abs(rigid.bearing) > usable, axis=0))
    paths: list = [None] * n
    info = {"moved_robots": [int(i) for i in moved], "thetadot_max": [0.0] * n, "thetaddot_max": [0.0] * n,
            "grid_level": [None] * n, "slack": [None] * n, "smoothing_s": [None] * n, "deviation_area": [0.0] * n,
            "max_abs_deviation": [0.0] * n}
    proven: dict[int, float] = {}
    unsure: dict[int, float] = {}
    hs = SMOOTH_SAMPLES * float(np.min(np.diff(t)))  # the moving average that makes theta C2
    # the speed limit, exact in theta and thetadot; the outer set allows what the final check allows
    # where the target alone already goes faster (v_t + d |omega_t| bounds the held angles' speed)
    speed_in = vmax * (1.0 - SPEED_SLACK)  # (N,): each robot's own limit
    speed_out = [np.maximum(vmax[i], np.abs(st.v) + float(r) * np.abs(st.omega)) for i, r in enumerate(radii)]

    def solve_one(i: int):
        """(path or None, W, A, None or (proven, time))."""
        W, A = derived_bounds(st.v, st.omega, float(radii[i]), float(vmax[i]), float(wmax[i]))
        W = W if thetadot_max is None else float(thetadot_max)
        A = A if thetaddot_max is None else float(thetaddot_max)
        best_raw, extra = None, 0.0
        for _ in range(5):
            try:
                raw = solve_robot(t, st.v, st.omega, float(radii[i]), float(angles[i]), float(usable[i]), W, A,
                                  extra_slack=extra, speed_inner=float(speed_in[i]), speed_outer=speed_out[i])
            except ReachabilityError as e:
                return best_raw, W, A, (None if best_raw is not None else (e.proven, float(t[e.time_index])))
            smooth = replace(raw, smooth=hs)
            ex_s, uni_s = _check_path(smooth, i, sf, tf, radii, angles, usable[i], float(vmax[i]), float(wmax[i]))
            if ex_s <= 0 and uni_s:
                return smooth, W, A, None
            ex_r, uni_r = _check_path(raw, i, sf, tf, radii, angles, usable[i], float(vmax[i]), float(wmax[i]))
            if ex_r <= 0 and uni_r and best_raw is None:
                best_raw = raw
            if not (uni_s or uni_r):  # the turn-rate rule was optimistic: halve A (see derived_bounds)
                A, extra = 0.5 * A, 0.0
            else:  # the average leaves the FOV by ex_s: plan again that much further inside
                extra += 2.0 * max(ex_s, 0.0) + 1e-5
        return best_raw, W, A, (None if best_raw is not None else (False, float(t[0])))

    # robots are independent and the kernels release the GIL: one thread per robot
    if moved.size > 1 and (os.cpu_count() or 1) > 1:
        with ThreadPoolExecutor(max_workers=min(moved.size, os.cpu_count() or 1)) as pool:
            results = list(pool.map(solve_one, [int(i) for i in moved]))
    else:
        results = [solve_one(int(i)) for i in moved]
    for i, (path, W, A, fail) in zip(moved, results):
        if fail is not None:
            (proven if fail[0] else unsure)[int(i)] = fail[1]
        if path is None:
            continue
        paths[i] = path
        dev = np.abs(path(t)[0] - angles[i])
        info["thetadot_max"][i], info["thetaddot_max"][i] = float(np.max(W)), A
        info["grid_level"][i], info["slack"][i] = path.level, path.slack
        info["smoothing_s"][i] = path.smooth
        info["deviation_area"][i] = float(np.sum(0.5 * (dev[1:] + dev[:-1]) * np.diff(t)))
        info["max_abs_deviation"][i] = float(dev.max())
    if proven:
        raise InfeasiblePlanError(
            strategy, "the set of reachable angles (Proposition 1 with thetadot, |thetadot| and |thetaddot| "
            "bounded for unicycle-feasible references) empties, so no angle path exists; it empties first at "
            + ", ".join(f"t = {proven[r]:.2f} s for robot {r + 1}" for r in sorted(proven)),
            robots=sorted(proven), times=sorted(proven.values()), formation_angles=angles)
    if unsure:
        raise InfeasiblePlanError(
            strategy, "no angle path found on the finest grid (not proven impossible: the outer bound of the "
            "reachable set stays non-empty); the inner set empties first at "
            + ", ".join(f"t = {unsure[r]:.2f} s for robot {r + 1}" for r in sorted(unsure)),
            robots=sorted(unsure), times=sorted(unsure.values()), formation_angles=angles)
    plan = ReachableAnglesPlan(strategy=strategy, formation_angles=angles, fov_half_angle=C.per_robot_value(beta),
                               feasible=True, meta={}, radii=radii.copy(), paths=tuple(paths))
    return plan, info
