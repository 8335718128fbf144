"""The Gaussian-based plans of eq. 34 and 40 and the machinery that optimises them: analytic sums of
Gaussians (:class:`GaussianSum`), the plan they make (:class:`GaussianFormationPlan`), FFT sums on a
sample grid for many widths (:class:`Basis`) and the one-dimensional searches over a and c."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from enclose_env.references import FormationState

from baselines.plan import FormationPlan

__all__ = ["N_DELTA", "SLACK", "Basis", "GaussianFormationPlan", "GaussianSum", "first_feasible", "largest_feasible",
           "largest_feasible_2level", "search_width", "stride"]

@dataclass(frozen=True, eq=False)
class GaussianSum:
    """g(t) = sum_b w_b exp(-((t - b) / (c sqrt 2))^2) and its first two derivatives (eq. 34, 40).

    ``centers`` b = t_delta of eq. 35 and ``weights`` w_b (already holding a times the sampled
    bound term) are (M,); ``width`` is c > 0.
    """

    centers: np.ndarray
    weights: np.ndarray
    width: float

    def __call__(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        shape = t.shape
        t = t.ravel()
        b, w, c = self.centers, self.weights, float(self.width)
        inv = 1.0 / (c * c)
        m = b.size
        step = (b[-1] - b[0]) / (m - 1) if m > 1 else 0.0
        uniform = m > 2 and np.allclose(np.diff(b), step, rtol=1e-9, atol=1e-12)
        span = 10.0 * c  # exp(-50) ~ 2e-22: terms beyond are below rounding
        if uniform and t.size >= 256:
            on_grid = self._on_grid(t, step, span, inv)
            if on_grid is not None:
                return tuple(x.reshape(shape) for x in on_grid)
        if uniform and 2 * span / step + 2 < m:
            # only the centres within 10 c of each time contribute: gather a band of them
            width = int(math.ceil(2 * span / step)) + 2
            j0 = np.floor((t - span - b[0]) / step).astype(np.int64)
            idx = j0[:, None] + np.arange(width)  # (T, W)
            valid = (idx >= 0) & (idx < m)
            idx = np.clip(idx, 0, m - 1)
            dt = t[:, None] - b[idx]
            e = np.where(valid, np.exp(-0.5 * inv * dt * dt), 0.0) * w[idx]
        else:
            dt = t[:, None] - b[None, :]
            e = np.exp(-0.5 * inv * dt * dt) * w
        f0 = e.sum(axis=1)
        m1 = np.einsum("ij,ij->i", e, dt)  # sum (t - b) G w
        m2 = np.einsum("ij,ij,ij->i", e, dt, dt)  # sum (t - b)^2 G w
        return f0.reshape(shape), (-inv * m1).reshape(shape), (inv * inv * m2 - inv * f0).reshape(shape)

    def _on_grid(self, t, step, span, inv):
        """The sums on a uniform grid that holds every centre (the planning grid and its refinements
        by whole factors: the plan's own samples, the final checks): one FFT convolution of the
        weights placed on the grid with the kernel and its derivatives, O(T log T) instead of the
        band's T x 20 c / spacing terms. None when the grid is not uniform or misses the centres."""
        T = t.size
        h = (t[-1] - t[0]) / (T - 1)
        if not (h > 0) or not np.allclose(np.diff(t), h, rtol=1e-9, atol=1e-12 * max(1.0, abs(float(t[-1])))):
            return None
        r, o = step / h, (self.centers[0] - t[0]) / h
        ri, oi = int(round(r)), int(round(o))
        if ri < 1 or abs(r - ri) > 1e-6 or abs(o - oi) > 1e-6:
            return None
        L = int(math.ceil(span / h))
        pos = oi + ri * np.arange(self.centers.size)
        keep = (pos > -L - 1) & (pos < T + L)
        if not np.any(keep):
            z = np.zeros(T)
            return z, z.copy(), z.copy()
        pos, wk = pos[keep], self.weights[keep]
        p0 = int(pos[0])
        u = np.zeros(int(pos[-1]) - p0 + 1)
        u[pos - p0] = wk
        tau = h * np.arange(-L, L + 1)
        g = np.exp(-0.5 * inv * tau * tau)
        kern = np.stack([g, -inv * tau * g, (inv * inv * tau * tau - inv) * g])  # (3, 2L+1)
        n = u.size + kern.shape[1] - 1
        nfft = 1 << (n - 1).bit_length()
        full = np.fft.irfft(np.fft.rfft(u, nfft)[None, :] * np.fft.rfft(kern, nfft, axis=1), nfft, axis=1)
        # grid sample k sits at index k - p0 + L of the full convolution
        k = np.arange(T) - p0 + L
        inside = (k >= 0) & (k < n)
        out = np.zeros((3, T))
        out[:, inside] = full[:, k[inside]]
        return out[0], out[1], out[2]


@dataclass(frozen=True, eq=False)
class GaussianFormationPlan(FormationPlan):
    """d_i(t) = shape_i / kappa(t) with kappa = kappa_base + g_kappa(t) (eq. 34), and
    theta_i(t) = theta_0i + offset_i + g_i(t) (eq. 40); a ``None`` part stays constant (the offset is
    non-zero only for robots that keep strategy C's constant angle). Strategies B, D, combined."""

    shape: np.ndarray = None  # (N,) d_i = shape_i / kappa
    kappa_base: float = 1.0
    kappa_gauss: GaussianSum | None = None
    angle_gauss: tuple = ()  # N entries, GaussianSum or None
    angle_offset: tuple = ()  # N constants added to theta_0i (robots that keep a constant angle), or ()

    def kappa(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.kappa_gauss is None:
            z = np.zeros_like(t)
            return z + self.kappa_base, z, z.copy()
        k0, k1, k2 = self.kappa_gauss(t)
        return self.kappa_base + k0, k1, k2

    def formation(self, t: ArrayLike) -> FormationState:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k, k1, k2 = self.kappa(t)
        k, k1, k2 = k[:, None], k1[:, None], k2[:, None]
        s = np.asarray(self.shape, dtype=float)[None, :]
        d = s / k  # (T, N)
        ddot = -s * k1 / k**2
        dddot = s * (2.0 * k1 * k1 / k**3 - k2 / k**2)
        th0 = np.asarray(self.formation_angles, dtype=float)
        th = np.broadcast_to(th0, d.shape).copy()  # (T, N)
        thd = np.zeros_like(th)
        thdd = np.zeros_like(th)
        if len(self.angle_offset):
            th += np.asarray(self.angle_offset, dtype=float)[None, :]
        for i, g in enumerate(self.angle_gauss):
            if g is not None:
                g0, g1, g2 = g(t)
                th[:, i] += g0
                thd[:, i] = g1
                thdd[:, i] = g2
        return FormationState(d, ddot, dddot, th, thd, thdd)


#: number of Gaussian centres N_delta of eq. 35 (at most; fewer on short grids)
N_DELTA = 200
#: rad kept free by the optimised plans (B, D, combined) beyond the samples and midpoints they are
#: checked on, so that the continuous-time plan stays inside the FOV between them as well
SLACK = 5e-5
_GOLDEN = 0.5 * (math.sqrt(5.0) - 1.0)


class Basis:
    """Sums of Gaussians at the centres t_delta (eq. 35) on a fixed sample grid, for many widths c.

    ``sums(W, c)`` gives S0, S1, S2 (value and first two time derivatives) of
    sum_b W[b] exp(-((t - b) / (c sqrt 2))^2) at the samples, for every column of W at once; the
    plan's parameter a only scales these, so one width costs one evaluation and any number of a
    values are then free.

    Centres: eq. 35 spaces N_delta + 1 of them over [t_i, t_f]. A sum of Gaussians over that
    interval alone is halved near its ends, which would make the plan move towards the nominal
    formation at the start and the end for no reason (and add a spurious ddot there). So the
    centres continue at the same spacing for half the horizon beyond each end, where the bound
    terms take the target's end values (the target's motion held); widths are limited to a quarter
    of the horizon, so the padding covers at least 2 c. On a uniform grid the centres are every
    m-th sample and the sums are convolutions done by FFT (kernel cut at 8 c, below 1e-13 of its
    peak); otherwise a dense matrix is used.
    """

    def __init__(self, t: np.ndarray, n_delta: int = N_DELTA):
        self.t = t
        T = t.size
        h = np.diff(t)
        dur = float(t[-1] - t[0])
        self.uniform = bool(np.allclose(h, h[0], rtol=1e-9, atol=1e-12))
        if self.uniform:
            self.h = dur / (T - 1)
            m = max(1, int(round((T - 1) / max(1, min(n_delta, T - 1)))))
            J = int(math.ceil(0.5 * (T - 1) / m))
            self.pad = J * m  # samples of padding on each side
            j = np.arange(-J, (T - 1) // m + J + 1)
            self.idx = self.pad + j * m  # positions in the padded grid
            self.centers = t[0] + self.h * (j * m)
            self.spacing = m * self.h
            self.n_delta = (T - 1) // m
        else:
            n = int(max(2, min(n_delta, T - 1)))
            self.spacing = dur / n
            self.n_delta = n
            J = int(math.ceil(0.5 * n))
            self.centers = t[0] + self.spacing * np.arange(-J, n + J + 1)
            self.mid = 0.5 * (t[0] + t[-1])
            self.D2 = (t[:, None] - self.centers[None, :]) ** 2  # (T, M)
            self.tm = t - self.mid
            self.bm = self.centers - self.mid

    def sums(self, W: np.ndarray, c: float, second: bool = True):
        """W (M, K) -> S0, S1, S2 each (T, K); S2 is None when ``second`` is False (a width search
        needs only the value and the rate)."""
        inv = 1.0 / (c * c)
        if self.uniform:
            T = self.t.size
            Tp = T + 2 * self.pad
            L = int(min(Tp - 1, math.ceil(8.0 * c / self.h)))
            tau = self.h * np.arange(-L, L + 1)
            g = np.exp(-0.5 * inv * tau * tau)
            rows = [g, -inv * tau * g] + ([(inv * inv * tau * tau - inv) * g] if second else [])
            kern = np.stack(rows)  # (2 or 3, 2L+1)
            # only the padded samples within L of the horizon can reach it
            lo, hi = max(0, self.pad - L), min(Tp, self.pad + T + L)
            n = (hi - lo) + 2 * L + 1
            nfft = 1 << (n - 1).bit_length()
            # the weights' transform does not depend on c: one per (W, window) is kept (a width
            # search calls this with the same W a dozen times)
            key = (nfft, lo, hi)
            cached = getattr(self, "_u_cache", None)
            if cached is not None and cached[0] is W and cached[1] == key:
                U = cached[2]
            else:
                u = np.zeros((hi - lo, W.shape[1]))
                keep = (self.idx >= lo) & (self.idx < hi)
                u[self.idx[keep] - lo] = W[keep]
                U = np.fft.rfft(u, nfft, axis=0)  # (F, K)
                self._u_cache = (W, key, U)
            Kf = np.fft.rfft(kern, nfft, axis=1)  # (2 or 3, F)
            full = np.fft.irfft(U[None, :, :] * Kf[:, :, None], nfft, axis=1)  # (2 or 3, nfft, K)
            start = L + self.pad - lo
            out = full[:, start:start + T, :]
            return out[0], out[1], (out[2] if second else None)
        g = np.exp(self.D2 * (-0.5 * inv))
        b = self.bm
        t = self.tm[:, None]
        cols = [np.stack([g @ w, g @ (b * w), g @ (b * b * w)], axis=1) for w in W.T]  # matvecs: fast
        p0, p1, p2 = (np.stack([c_[:, q] for c_ in cols], axis=1) for q in range(3))
        m1 = t * p0 - p1  # sum (t - b) G w
        m2 = t * t * p0 - 2.0 * t * p1 + p2  # sum (t - b)^2 G w
        return p0, -inv * m1, inv * inv * m2 - inv * p0

    def width_range(self) -> tuple[float, float]:
        return self.spacing, 0.25 * (self.t[-1] - self.t[0])


def search_width(objective, lo: float, hi: float, n_grid: int = 9, n_refine: int = 5):
    """Maximise objective(c) over c in [lo, hi]: log grid, then golden section around the best."""
    cs = np.geomspace(lo, hi, n_grid)
    vals = [objective(float(c)) for c in cs]
    k = int(np.argmax(vals))
    if not np.isfinite(vals[k]):
        return float(cs[k]), -math.inf
    a, b = math.log(cs[max(k - 1, 0)]), math.log(cs[min(k + 1, n_grid - 1)])
    best_c, best_v = float(cs[k]), vals[k]
    x1, x2 = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    f1, f2 = objective(math.exp(x1)), objective(math.exp(x2))
    for _ in range(n_refine):
        if f1 >= f2:
            b, x2, f2 = x2, x1, f1
            x1 = b - _GOLDEN * (b - a)
            f1 = objective(math.exp(x1))
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + _GOLDEN * (b - a)
            f2 = objective(math.exp(x2))
    for x, f in ((x1, f1), (x2, f2)):
        if f > best_v:
            best_c, best_v = math.exp(x), f
    return best_c, best_v


def largest_feasible(ok, lo: float, hi: float, rtol: float = 1e-5) -> float:
    """Largest a in [lo, hi] with ok(a), given ok(lo); bisection (feasible set taken as an interval)."""
    if ok(hi):
        return hi
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def first_feasible(ok_many, lo: float, hi: float, k: int = 16, rtol: float = 1e-4) -> float:
    """Smallest feasible a in (lo, hi], given ok(hi) and not ok(lo), by k-section: ok_many takes an
    array of candidates and answers all of them in one vectorised call."""
    while hi - lo > rtol * hi:
        cand = lo + (hi - lo) * np.arange(1, k + 1) / k
        ok = ok_many(cand)
        j = int(np.argmax(ok))  # ok[-1] is hi's answer: True
        hi = float(cand[j])
        lo = float(cand[j - 1]) if j > 0 else lo
    return hi


def largest_feasible_2level(ok_coarse, ok_full, lo: float, hi: float) -> float:
    """:func:`largest_feasible` on a coarse sub-grid first, then confirmed on every sample: the
    answer is always checked on the full grid, the coarse pass only saves evaluations."""
    a = largest_feasible(ok_coarse, lo, hi)
    if ok_full(a):
        return a
    b = a * (1 - 1e-3)
    if ok_full(b):
        return largest_feasible(ok_full, b, a)
    return largest_feasible(ok_full, lo, b)


def stride(t, n: int = 250) -> int:
    """The step q of the ~n-sample sub-grid the width searches use (the answer is always re-solved
    and checked on every sample)."""
    return max(1, (t.size - 1) // n)
