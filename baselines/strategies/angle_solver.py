"""Eq. 39-42 as an optimisation: the Gaussian-based angle corrections theta_gi of strategy D, for a
given scale profile (constant d_0i in strategy D, strategy B's scale blended in by ``combined``).

:class:`AngleProblem` is one robot's problem on a sample grid (the smallest feasible a for a width
c, with a compiled FOV test); :func:`solve_angles` runs it for every robot that needs it.
"""

from __future__ import annotations

import math

import numpy as np

from enclose_env.compiled import njit_cached

from .. import constraints as C
from ..constraints import InfeasiblePlanError
from .gaussian import SLACK, Basis, GaussianSum, first_feasible, search_width, stride

__all__ = ["AngleProblem", "open_sides", "ratio", "solve_angles"]


@njit_cached(nogil=True)
def _angle_fov_ok(a, s0, s1, v, w, d, ddot, tan_u, c0, sn0, step, out):
    """Compiled :meth:`AngleProblem.fov_ok` for usable half-angles below pi/2 (eq. 17 rotated by
    -theta_0, in the tan form): out[k] = every sample j (every ``step``-th) keeps |beta| in view with
    theta - theta_0 = a[k] s0[j]; a candidate stops at its first violation."""
    T = v.shape[0]
    for k in range(a.shape[0]):
        ak = a[k]
        ok = True
        for j in range(0, T, step):
            dth = ak * s0[j]
            dw = d[j] * (w[j] + ak * s1[j])
            x = v[j] * math.cos(dth) + ddot[j] * c0 - dw * sn0
            if not x > 0.0:
                ok = False
                break
            y = v[j] * math.sin(dth) - ddot[j] * sn0 - dw * c0
            if abs(y) - tan_u[j] * x * (1 + 1e-12) > 0.0:
                ok = False
                break
        out[k] = ok


class AngleProblem:
    """Eq. 39-42 for one robot: theta_g = theta_0 + a sum_b (theta_x_up + theta_x_low)(b) G_c(t - b)
    with (a, c) minimising int |theta_0 - theta_g| dt under |beta_ri| <= beta (Proposition 1: eq. 26
    with thetadot, plus ddot when the scale varies, as in the combined strategy)."""

    def __init__(self, t, v, w, d, ddot, theta0, usable, low, up, corr_b, basis: Basis):
        self.t, self.v, self.w = t, v, w
        self.d, self.ddot = d, ddot  # (T,)
        self.th0 = float(theta0)
        self.c0, self.s0 = math.cos(theta0), math.sin(theta0)
        self.usable = usable  # (T,) or scalar
        self.tan_u = np.tan(usable - SLACK)
        self.wide = bool(np.any(np.asarray(usable) - SLACK >= 0.5 * math.pi))  # tan form needs < pi/2
        self.low, self.up = low, up  # (T,)
        self.corr = corr_b[:, None]  # (M, 1)
        self.basis = basis
        self.dt_w = np.gradient(t)
        self.sub = slice(None, None, 4)
        T = np.shape(t)[0]
        self._d_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(d, dtype=float), (T,)))
        self._ddot_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(ddot, dtype=float), (T,)))
        self._tan_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(self.tan_u, dtype=float), (T,)))

    def fov_ok(self, a, s0, s1, sel=slice(None)) -> np.ndarray:
        """a (K,) -> (K,) booleans: |beta| <= usable at every sample of ``sel``."""
        if not self.wide:  # the common case: a compiled loop that stops at a candidate's first violation
            a = np.ascontiguousarray(a, dtype=float).ravel()
            out = np.empty(a.size, dtype=np.bool_)
            _angle_fov_ok(a, s0, s1, self.v, self.w, self._d_arr, self._ddot_arr, self._tan_arr,
                          self.c0, self.s0, sel.step or 1, out)
            return out
        a = np.asarray(a, dtype=float)[:, None]
        dth = a * s0[sel]  # theta - theta_0, (K, T)
        om = self.w[sel] + a * s1[sel]
        dW = self.d[sel] * om
        dd = self.ddot[sel] if np.ndim(self.ddot) else self.ddot
        v = self.v[sel]
        cs, sn = np.cos(dth), np.sin(dth)
        # eq. 17: beta = atan2(Y, X) - theta_0 with X = ddot + v cos th, Y = v sin th - d W; rotated
        # by -theta_0: X' = ddot cos th0 + v cos(th - th0) - d W sin th0,
        #              Y' = -ddot sin th0 + v sin(th - th0) - d W cos th0, and beta = atan2(Y', X')
        x = v * cs + dd * self.c0 - dW * self.s0
        y = v * sn - dd * self.s0 - dW * self.c0
        if self.wide:
            u = self.usable[sel] if np.ndim(self.usable) else self.usable
            return np.all(np.abs(np.arctan2(y, x)) <= u - SLACK, axis=1)
        tu = self.tan_u[sel] if np.ndim(self.tan_u) else self.tan_u
        # float reductions: much faster than np.all over boolean temporaries
        return (np.max(np.abs(y) - tu * x * (1 + 1e-12), axis=1) <= 0) & (np.min(x, axis=1) > 0)

    def best_a(self, c: float, full: bool = True):
        """Smallest feasible a for width c, its cost int |theta_g - theta_0| dt, and the sums;
        ``full=False`` checks every 4th sample only (the width search)."""
        s0, s1, s2 = self.basis.sums(self.corr, c)
        s0, s1, s2 = s0[:, 0], s1[:, 0], s2[:, 0]
        lo_r, up_r = self.low - self.th0, self.up - self.th0
        pos, neg = s0 > 1e-12, s0 < -1e-12
        zero = ~(pos | neg)
        if np.any(zero & ((lo_r > 1e-12) | (up_r < -1e-12))):
            return math.inf, math.inf, None
        with np.errstate(divide="ignore", invalid="ignore"):
            a_lo = max(0.0, float(np.max(np.concatenate([lo_r[pos] / s0[pos], up_r[neg] / s0[neg], [0.0]]))))
            a_hi = float(np.min(np.concatenate([up_r[pos] / s0[pos], lo_r[neg] / s0[neg], [math.inf]])))
        if not (a_lo <= a_hi) or not math.isfinite(a_lo):
            return math.inf, math.inf, None
        if not math.isfinite(a_hi):
            a_hi = max(4.0 * a_lo, 1.0)
        sums = (s0, s1, s2)
        if self.fov_ok([a_lo], s0, s1, slice(None) if full else self.sub)[0]:
            a = a_lo
        else:
            u = np.concatenate([[0.0], np.geomspace(1e-3, 1.0, 15)])
            cand = a_lo + (a_hi - a_lo) * u
            ok = self.fov_ok(cand, s0, s1, self.sub)
            k = np.flatnonzero(ok)
            if k.size == 0:
                return math.inf, math.inf, None
            j = int(k[0])
            lo, hi = float(cand[j - 1]), float(cand[j])  # infeasible, feasible (coarse)
            hi = first_feasible(lambda x: self.fov_ok(x, s0, s1, self.sub), lo, hi)
            # confirm on every sample, moving up towards a_hi if the coarse grid missed a peak
            a = hi
            if full and not self.fov_ok([a], s0, s1)[0]:
                more = a + (a_hi - a) * np.geomspace(1e-4, 1.0, 24)
                okf = self.fov_ok(more, s0, s1)
                kk = np.flatnonzero(okf)
                if kk.size == 0:
                    return math.inf, math.inf, None
                a = float(more[kk[0]])
        cost = a * float(np.sum(np.abs(s0) * self.dt_w))
        return a, cost, sums


def ratio(ddot, v):
    """ddot / v_t per robot, 0 where the target is at rest; (T, N)."""
    v = np.asarray(v, dtype=float)[:, None]
    ddot = np.asarray(ddot, dtype=float)
    return np.where(v > 0, ddot / np.where(v > 0, v, 1.0), 0.0) * np.ones_like(ddot)


def open_sides(rho, angles, usable, low, up, sigma=0.0):
    """Where eq. 27 has no root on one side (|rho cos(theta_0 -+ beta)| > 1, so eq. 32 fails), that
    side does not bound theta: set it to -+inf instead of treating the robot as infeasible. The
    final exact FOV check of every plan guards this reading."""
    g_lo, g_hi = angles - usable, angles + usable
    lo_ok = np.abs(rho * np.cos(g_lo) + sigma * np.sin(g_lo)) <= 1.0
    up_ok = np.abs(rho * np.cos(g_hi) + sigma * np.sin(g_hi)) <= 1.0
    return np.where(lo_ok, low, -np.inf), np.where(up_ok, up, np.inf)


def solve_angles(strategy, t, st, k, d, ddot, d_at, target, angles, beta, target_radius, fov_margin, basis,
                 coarse_basis, names_angles, search=(9, 5), widths=None, estimate=False):
    """Run eq. 39-42 for every robot whose theta_0i leaves the FOV; d, ddot (T, N) and the scale at
    the centres d_b (M, N). ``search`` = (grid, golden steps) of the width search. Returns
    (angle_gauss tuple, info dict, (theta, thetadot) on the samples, each (T, N))."""
    n = angles.size
    usable = C.effective_fov(beta, target_radius, d, fov_margin)  # (T, N)
    # with a varying scale (combined) the bounds of eq. 27 carry ddot / v_t as well
    sigma = ratio(ddot, st.v)
    low, up, exists = C.theta_bounds(k[:, None] * d, angles, usable, sigma)
    tmin, tmax = C.constant_angle_range(low, up)
    # eq. 39: adapt only robots whose prescribed angle leaves the FOV at some sample (checked
    # exactly with this scale profile; equivalent to theta_0i outside [theta_c^min, theta_c^max]
    # where the Case 4 bounds exist)
    b0 = C.projection_angles(st.v, st.omega, d, ddot, np.broadcast_to(angles, d.shape), 0.0, angles)
    moved = np.flatnonzero(np.any(np.abs(b0) > usable, axis=0))
    low, up = open_sides(k[:, None] * d, angles, usable, low, up, sigma)
    empty = low > up
    bad = [int(i) for i in moved if np.any(empty[:, i])]
    if bad:
        fail_t = t[np.any(empty[:, bad], axis=1)]
        raise InfeasiblePlanError(
            strategy, "the Case 4 interval of angles (eq. 28) is empty at some times for these robots",
            robots=bad, times=fail_t, formation_angles=names_angles,
        )
    gauss: list = [None] * n
    info = {"moved_robots": [int(i) for i in moved], "a_i": [0.0] * n, "c_i": [None] * n,
            "deviation_area": [0.0] * n,
            "theta_c_min": [float(x) if e else None for x, e in zip(tmin, exists.all(axis=0))],
            "theta_c_max": [float(x) if e else None for x, e in zip(tmax, exists.all(axis=0))]}
    th = np.broadcast_to(angles, d.shape).copy()  # (T, N)
    thd = np.zeros_like(th)
    if moved.size == 0:
        return tuple(gauss), info, (th, thd)
    def corr_at(centres):
        """theta_x_up + theta_x_low of eq. 41 at the centres: the correction eq. 40 smooths; (M, N)."""
        d_b, ddot_b = d_at(centres)
        st_b = target.at(centres)
        kb = C.signed_curvature(st_b.v, st_b.omega)
        sig_b = ratio(ddot_b, st_b.v)
        usable_b = C.effective_fov(beta, target_radius, d_b, fov_margin)
        low_b, up_b, _ = C.theta_bounds(kb[:, None] * d_b, angles, usable_b, sig_b)
        low_b, up_b = open_sides(kb[:, None] * d_b, angles, usable_b, low_b, up_b, sig_b)
        return np.maximum(low_b - angles, 0.0) + np.minimum(up_b - angles, 0.0)

    q = stride(t)
    corr_b = None if (estimate and q > 1) else corr_at(basis.centers)
    corr_c = corr_at(coarse_basis.centers) if q > 1 else corr_b
    failed = []
    for i in moved:
        prob = None if corr_b is None else AngleProblem(
            t, st.v, st.omega, d[:, i], ddot[:, i], angles[i], usable[:, i], low[:, i], up[:, i], corr_b[:, i], basis)
        if q > 1:  # the width is searched on every q-th sample, a then solved on all of them
            sl = slice(None, None, q)
            coarse = AngleProblem(t[sl], st.v[sl], st.omega[sl], d[sl, i], ddot[sl, i], angles[i],
                                   usable[sl, i], low[sl, i], up[sl, i], corr_c[:, i], coarse_basis)
            coarse.sub = slice(None)
        else:
            coarse = prob
        lo, hi = basis.width_range()
        solve = (lambda c, pr=coarse: pr.best_a(c, full=False)) if estimate else prob.best_a
        a = cost = math.inf
        if widths is not None and widths[i] is not None:
            c = float(widths[i])
            a, cost, sums = solve(c)
        if not math.isfinite(cost):  # no width given, or the given one admits no a: search
            c, _ = search_width(lambda c, pr=coarse: -pr.best_a(c, full=False)[1], lo, hi, *search)
            a, cost, sums = solve(c)
        if not math.isfinite(cost):
            failed.append(int(i))
            continue
        if estimate:
            info["a_i"][i], info["c_i"][i], info["deviation_area"][i] = float(a), float(c), float(cost)
            continue
        gauss[i] = GaussianSum(basis.centers, a * corr_b[:, i], c)
        th[:, i] += a * sums[0]
        thd[:, i] = a * sums[1]
        info["a_i"][i], info["c_i"][i], info["deviation_area"][i] = float(a), float(c), float(cost)
    if failed:
        raise InfeasiblePlanError(
            strategy, "no Gaussian-based theta_g (eq. 40) keeps these robots in view (eq. 42 has no feasible a, c)",
            robots=failed, formation_angles=names_angles,
        )
    return tuple(gauss), info, (th, thd)
