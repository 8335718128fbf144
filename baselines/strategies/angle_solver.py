"""Eq. 39-42 as an optimisation: the Gaussian-based angle corrections theta_gi of strategy D, for a
given scale profile (constant d_0i in strategy D, strategy B's scale blended in by ``combined``).

:class:`AngleProblem` is one robot's problem on a sample grid (the smallest feasible a for a width
c, with a compiled FOV test); :func:`solve_angles` runs it for every robot that needs it.
"""

from __future__ import annotations

import math

import numpy as np

from enclose_env.util.compiled import njit_cached

from baselines import constraints as C
from baselines.constraints import InfeasiblePlanError
from baselines.strategies.common import SampledTarget
from baselines.strategies.gaussian import SLACK, Basis, GaussianSum, first_feasible, search_width, stride

__all__ = ["AngleProblem", "open_sides", "ratio", "solve_angles"]


@njit_cached(nogil=True)
def _angle_fov_ok(a, s0, s1, dth0, om0, v, w, d, ddot, tan_u, c0, sn0, idx, out):
    """Compiled :meth:`AngleProblem.fov_ok` for usable half-angles below pi/2 (eq. 17 rotated by
    -theta_0, in the tan form): out[k] = every sample j of ``idx`` keeps |beta| in view with
    theta - theta_0 = dth0[j] + a[k] s0[j] and thetadot = om0[j] + a[k] s1[j]; a candidate stops at
    its first violation."""
    for k in range(a.shape[0]):
        ak = a[k]
        ok = True
        for jj in range(idx.shape[0]):
            j = idx[jj]
            dth = dth0[j] + ak * s0[j]
            dw = d[j] * (w[j] + om0[j] + ak * s1[j])
            x = v[j] * math.cos(dth) + ddot[j] * c0 - dw * sn0
            if not x > 0.0:
                ok = False
                break
            y = v[j] * math.sin(dth) - ddot[j] * sn0 - dw * c0
            if abs(y) - tan_u[j] * x * (1 + 1e-12) > 0.0:
                ok = False
                break
        out[k] = ok


#: the gain candidates of _min_gain, as fractions of the bracket (computed once)
_GAIN_STEPS = np.concatenate([[0.0], np.geomspace(1e-3, 1.0, 15)])
_GAIN_STEPS_UP = np.geomspace(1e-4, 1.0, 24)

#: at most this many violation episodes get a gain of their own (closer ones are merged)
MAX_EPISODES = 12


def violation_episodes(corr: np.ndarray, max_episodes: int = MAX_EPISODES) -> list[np.ndarray]:
    """The centres of eq. 40 grouped into violation episodes: maximal runs of centres with a non-zero
    correction (theta_x_up + theta_x_low of eq. 41), runs one centre apart merged, and the closest
    runs merged until at most ``max_episodes`` remain. Returns index arrays into the centres."""
    nz = np.flatnonzero(np.abs(corr) > 0)
    if nz.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(nz) > 2) + 1
    runs = [list(r) for r in np.split(nz, cuts)]
    while len(runs) > max_episodes:
        gaps = [runs[k + 1][0] - runs[k][-1] for k in range(len(runs) - 1)]
        k = int(np.argmin(gaps))
        runs[k:k + 2] = [runs[k] + runs[k + 1]]
    return [np.asarray(r) for r in runs]


class AngleProblem:
    """Eq. 39-42 for one robot, with a gain per violation episode (our reading of eq. 40-42):

    theta_g = theta_0 + sum_e a_e sum_{b in e} (theta_x_up + theta_x_low)(b) G_c(t - b),

    one width c for the robot, and one gain a_e >= 0 for each episode e of centres where theta_0
    leaves the Case 4 bounds, (a_e, c) minimising int |theta_0 - theta_g| dt under |beta_ri| <= beta
    (Proposition 1: eq. 26 with thetadot, plus ddot when the scale varies, as in the combined
    strategy). With one episode this is the paper's single a. A shared a would let the number of
    centres an episode spans set its size: a short violation would force a large a and every long one
    would overshoot its bound by that factor, the extra thetadot pushing beta_ri out of view again.
    """

    def __init__(self, t, v, w, d, ddot, theta0, usable, low, up, corr_b, basis: Basis):
        self.t, self.v, self.w = t, v, w
        self.d, self.ddot = d, ddot  # (T,)
        self.th0 = float(theta0)
        self.c0, self.s0 = math.cos(theta0), math.sin(theta0)
        self.usable = usable  # (T,) or scalar
        self.tan_u = np.tan(usable - SLACK)
        self.wide = bool(np.any(np.asarray(usable) - SLACK >= 0.5 * math.pi))  # tan form needs < pi/2
        self.low, self.up = low, up  # (T,)
        self.corr_b = np.asarray(corr_b, dtype=float)
        self.episodes = violation_episodes(self.corr_b)
        W = np.zeros((self.corr_b.size, max(1, len(self.episodes))))
        for e, idx in enumerate(self.episodes):
            W[idx, e] = self.corr_b[idx]
        self.W = W  # (M, E)
        self.corr = self.corr_b[:, None]  # (M, 1)
        self.basis = basis
        self.dt_w = np.gradient(t)
        self.sub = slice(None, None, 4)
        T = np.shape(t)[0]
        self.T = T
        self._v = np.ascontiguousarray(v, dtype=float)
        self._w = np.ascontiguousarray(w, dtype=float)
        self._d_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(d, dtype=float), (T,)))
        self._ddot_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(ddot, dtype=float), (T,)))
        self._tan_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(self.tan_u, dtype=float), (T,)))
        self._u_arr = np.broadcast_to(np.asarray(usable, dtype=float), (T,))
        self._zeros = np.zeros(T)
        self._all = np.arange(T)

    def _idx(self, sel) -> np.ndarray:
        if isinstance(sel, slice):
            return self._all[sel]
        return np.asarray(sel, dtype=np.int64)

    def fov_ok(self, a, s0, s1, sel=slice(None), dth0=None, om0=None) -> np.ndarray:
        """a (K,) -> (K,) booleans: |beta| <= usable at every sample of ``sel`` (a slice or indices)
        with theta - theta_0 = dth0 + a s0 and thetadot = om0 + a s1."""
        idx = self._idx(sel)
        dth0 = self._zeros if dth0 is None else dth0
        om0 = self._zeros if om0 is None else om0
        a = np.ascontiguousarray(a, dtype=float).ravel()
        if not self.wide:  # the common case: a compiled loop that stops at a candidate's first violation
            out = np.empty(a.size, dtype=np.bool_)
            _angle_fov_ok(a, np.ascontiguousarray(s0), np.ascontiguousarray(s1), np.ascontiguousarray(dth0),
                          np.ascontiguousarray(om0), self._v, self._w, self._d_arr, self._ddot_arr, self._tan_arr,
                          self.c0, self.s0, idx, out)
            return out
        a = a[:, None]
        dth = dth0[idx] + a * s0[idx]  # theta - theta_0, (K, T)
        dW = self._d_arr[idx] * (self._w[idx] + om0[idx] + a * s1[idx])
        dd = self._ddot_arr[idx]
        v = self._v[idx]
        # eq. 17: beta = atan2(Y, X) - theta_0 with X = ddot + v cos th, Y = v sin th - d W; rotated
        # by -theta_0: X' = ddot cos th0 + v cos(th - th0) - d W sin th0,
        #              Y' = -ddot sin th0 + v sin(th - th0) - d W cos th0, and beta = atan2(Y', X')
        x = v * np.cos(dth) + dd * self.c0 - dW * self.s0
        y = v * np.sin(dth) - dd * self.s0 - dW * self.c0
        return np.all(np.abs(np.arctan2(y, x)) <= self._u_arr[idx] - SLACK, axis=1)

    def _min_gain(self, s0, s1, dth0, om0, window, full: bool) -> float:
        """Smallest a >= 0 keeping theta inside the Case 4 bounds and beta in view on the samples
        ``window`` (indices) with theta - theta_0 = dth0 + a s0; inf if there is none. ``full=False``
        checks every 4th sample of the window only (the width search)."""
        lo_r = self.low[window] - self.th0 - dth0[window]
        up_r = self.up[window] - self.th0 - dth0[window]
        sw = s0[window]
        pos, neg = sw > 1e-12, sw < -1e-12
        zero = ~(pos | neg)
        if np.any(zero & ((lo_r > 1e-12) | (up_r < -1e-12))):
            return math.inf
        with np.errstate(divide="ignore", invalid="ignore"):
            a_lo = max(0.0, float(np.max(np.concatenate([lo_r[pos] / sw[pos], up_r[neg] / sw[neg], [0.0]]))))
            a_hi = float(np.min(np.concatenate([up_r[pos] / sw[pos], lo_r[neg] / sw[neg], [math.inf]])))
        if not (a_lo <= a_hi) or not math.isfinite(a_lo):
            return math.inf
        if not math.isfinite(a_hi):
            a_hi = max(4.0 * a_lo, 1.0)
        coarse = window[::4] if full else window
        ok = lambda x, sel=coarse: self.fov_ok(x, s0, s1, sel, dth0, om0)
        if ok([a_lo], window if full else coarse)[0]:
            return a_lo
        cand = a_lo + (a_hi - a_lo) * _GAIN_STEPS
        k = np.flatnonzero(ok(cand))
        if k.size == 0:
            return math.inf
        j = int(k[0])
        lo, hi = float(cand[j - 1]), float(cand[j])  # infeasible, feasible (coarse)
        a = first_feasible(ok, lo, hi, rtol=1e-4 if full else 2e-3)  # a width search ranks widths only
        # confirm on every sample, moving up towards a_hi if the coarse grid missed a peak
        if full and not ok([a], window)[0]:
            more = a + (a_hi - a) * _GAIN_STEPS_UP
            kk = np.flatnonzero(ok(more, window))
            if kk.size == 0:
                return math.inf
            a = float(more[kk[0]])
        return a

    def best_a(self, c: float, full: bool = True):
        """Smallest feasible gains for width c: (gains (E,), cost int |theta_g - theta_0| dt, the sums
        (theta - theta_0, thetadot, thetaddot) on the samples, the plan's weights at the centres (M,));
        gains = inf when there are none. ``full=False`` checks every 4th sample only (the width search)."""
        fail = (np.full(self.W.shape[1], math.inf), math.inf, None, None)
        S0, S1, S2 = self.basis.sums(self.W, c, second=full)  # (T, E); S2 only for a full solve
        E = S0.shape[1]
        sel = self._all if full else self._all[self.sub]
        if E == 1:
            a = self._min_gain(S0[:, 0], S1[:, 0], self._zeros, self._zeros, sel, full)
            if not math.isfinite(a):
                return fail
            gains = np.array([a])
        else:
            # each sample belongs to the episode whose term dominates it there; an episode's gain is
            # solved on its samples with the others' terms held, in two sweeps
            owner = np.argmax(np.abs(S0), axis=1)
            gains = np.zeros(E)
            for _sweep in range(2):
                for e in range(E):
                    win = sel[owner[sel] == e]
                    if win.size == 0:
                        continue
                    rest0 = S0 @ gains - gains[e] * S0[:, e]
                    rest1 = S1 @ gains - gains[e] * S1[:, e]
                    a = self._min_gain(S0[:, e], S1[:, e], rest0, rest1, win, full)
                    if not math.isfinite(a):
                        return fail
                    gains[e] = a
                s0, s1 = S0 @ gains, S1 @ gains
                if self.fov_ok([1.0], s0, s1, sel)[0] and self._inside(s0, sel):
                    break
            else:
                return fail
        s0, s1, s2 = S0 @ gains, S1 @ gains, (None if S2 is None else S2 @ gains)
        cost = float(np.sum(np.abs(s0) * self.dt_w))
        return gains, cost, (s0, s1, s2), self.W @ gains

    def _inside(self, s0, sel) -> bool:
        th = self.th0 + s0[sel]
        return bool(np.all(th >= self.low[sel] - 1e-12) and np.all(th <= self.up[sel] + 1e-12))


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


def solve_angles(strategy, t, st, k, d, ddot, d_at, target: SampledTarget, angles, beta, target_radius, fov_margin,
                 basis, coarse_basis, names_angles, search=(9, 5), widths=None, estimate=False, fallback=None):
    """Run eq. 39-42 for every robot whose theta_0i leaves the FOV; d, ddot (T, N) and the scale at
    the centres d_b (M, N). ``search`` = (grid, golden steps) of the width search. ``fallback`` (N,):
    a constant angle per robot (NaN where there is none) used where the Gaussian family has no
    solution. Returns (angle_gauss tuple, info dict, (theta, thetadot) on the samples, each (T, N));
    info["angle_offset"] (N,) holds the constant offsets of the robots that fell back."""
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
    has_fallback = np.zeros(n, bool) if fallback is None else np.isfinite(fallback)
    bad = [int(i) for i in moved if np.any(empty[:, i]) and not has_fallback[i]]
    if bad:
        fail_t = t[np.any(empty[:, bad], axis=1)]
        raise InfeasiblePlanError(
            strategy, "the Case 4 interval of angles (eq. 28) is empty at some times for these robots",
            robots=bad, times=fail_t, formation_angles=names_angles,
        )
    gauss: list = [None] * n
    offset = [0.0] * n
    info = {"moved_robots": [int(i) for i in moved], "a_i": [0.0] * n, "gains_i": [[] for _ in range(n)],
            "c_i": [None] * n, "deviation_area": [0.0] * n, "constant_fallback": [], "angle_offset": offset,
            "theta_c_min": [float(x) if e else None for x, e in zip(tmin, exists.all(axis=0))],
            "theta_c_max": [float(x) if e else None for x, e in zip(tmax, exists.all(axis=0))]}
    th = np.broadcast_to(angles, d.shape).copy()  # (T, N)
    thd = np.zeros_like(th)
    if moved.size == 0:
        return tuple(gauss), info, (th, thd)
    # robots whose bounds are empty somewhere have no Gaussian solution; they take their constant
    for i in moved:
        if np.any(empty[:, i]):
            th[:, i] = fallback[i]
            offset[i] = float(fallback[i] - angles[i])
            info["constant_fallback"].append(int(i))
            info["deviation_area"][i] = abs(offset[i]) * float(t[-1] - t[0])
    moved_g = [i for i in moved if not np.any(empty[:, i])]
    if not moved_g:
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
    for i in moved_g:
        prob = None if corr_b is None else AngleProblem(
            t, st.v, st.omega, d[:, i], ddot[:, i], angles[i], usable[:, i], low[:, i], up[:, i], corr_b[:, i], basis)
        if q > 1:  # the width is searched on every q-th sample, the gains then solved on all of them
            sl = slice(None, None, q)
            coarse = AngleProblem(t[sl], st.v[sl], st.omega[sl], d[sl, i], ddot[sl, i], angles[i],
                                  usable[sl, i], low[sl, i], up[sl, i], corr_c[:, i], coarse_basis)
            coarse.sub = slice(None)
        else:
            coarse = prob
        res = _solve_robot(prob, coarse, basis, search, None if widths is None else widths[i], estimate)
        if res is None:
            if fallback is not None and np.isfinite(fallback[i]):
                # the wide-width limit of eq. 40: the constant angle of strategy C for this robot
                th[:, i] = fallback[i]
                offset[i] = float(fallback[i] - angles[i])
                info["constant_fallback"].append(int(i))
                info["deviation_area"][i] = abs(offset[i]) * float(t[-1] - t[0])
                continue
            failed.append(int(i))
            continue
        gains, c, cost, sums, weights = res
        info["a_i"][i] = float(np.max(gains))
        info["gains_i"][i] = [float(x) for x in gains]
        info["c_i"][i], info["deviation_area"][i] = float(c), float(cost)
        if estimate:
            continue
        gauss[i] = GaussianSum(basis.centers, weights, c)
        th[:, i] += sums[0]
        thd[:, i] = sums[1]
    if failed:
        raise InfeasiblePlanError(
            strategy, "no Gaussian-based theta_g (eq. 40) keeps these robots in view (eq. 42 has no feasible "
            "gains and width), and no constant angle does either",
            robots=failed, formation_angles=names_angles,
        )
    info["angle_offset"] = offset
    return tuple(gauss), info, (th, thd)


def _solve_robot(prob, coarse, basis, search, width, estimate):
    """One robot's (gains, c): the given width first, else the width search on the sub-grid; then
    every width the search found feasible there is solved on the full grid, cheapest first, until one
    holds (a width can pass on the sub-grid and fail between its samples). None if none does."""
    lo, hi = basis.width_range()
    tried: dict[float, float] = {}

    def coarse_cost(c):
        r = coarse.best_a(c, full=False)
        tried[float(c)] = r[1]
        return -r[1]

    def solve(c):
        r = coarse.best_a(c, full=False) if estimate else prob.best_a(c)
        return None if not math.isfinite(r[1]) else (r[0], float(c), r[1], r[2], r[3])

    if width is not None:
        got = solve(float(width))
        if got is not None:
            return got
    c_best, _ = search_width(coarse_cost, lo, hi, *search)
    got = solve(c_best)
    if got is not None or estimate:
        return got
    done = {c_best}
    for extra in (None, np.geomspace(lo, hi, 25)):
        if extra is not None:  # a denser sweep of widths on the sub-grid
            for c in extra:
                if float(c) not in tried:
                    coarse_cost(float(c))
        for c in sorted((c for c, v in tried.items() if math.isfinite(v) and c not in done), key=lambda c: tried[c]):
            done.add(c)
            got = solve(c)
            if got is not None:
                return got
    return None
