"""Debiased Sinkhorn divergence over many small point sets, matching geomloss exactly.

Replicates ``geomloss.SamplesLoss("sinkhorn", p=2, blur, scaling, debias=True, backend="tensorized")``
called once per pair of sets: cost |x-y|^2/2, uniform weights, symmetric log-domain updates with
epsilon-scaling from the pair's own bounding-box diameter down to blur^2, and the final extrapolation.

One compiled loop (numba) per pair of sets, without padding; the pairs are shared among threads (the loop
releases the GIL). The softmin's exponentials, nearly all of the work, use a vectorised exp (``_exp_terms``).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from math import factorial

import numba
import numpy as np

# exp(t) for t in [EXP_FLOOR, 0] as 2^k p(r), t = k ln2 + r, |r| <= ln2/2: p is exp's Taylor polynomial of
# degree 11 (relative error < 1e-14), 2^k is built in the exponent bits. Terms below e^-80 cannot change a
# softmin's sum (>= 1) even in float64: they are taken as e^-80.
EXP_FLOOR = -80.0
# Per precision: the integer type of the same width, mantissa bits, exponent bias, ln2 split (hi exact in k ln2).
_FORMATS = {
    np.dtype(np.float32): (np.int32, 23, 127, 0.693359375, -2.12194440e-4),
    np.dtype(np.float64): (np.int64, 52, 1023, 6.93147180369123816490e-01, 1.90821492927058770002e-10),
}
# The kernels' constants in the working precision, by index (a float literal would widen float32 to float64).
_LOG2E, _MAGIC, _LN2_HI, _LN2_LO, _FLOOR, _HALF, _TAYLOR = range(7)
# Loops of element-wise arithmetic vectorise without reassociation, which would undo the rounding trick.
_ELEMENTWISE = {"nnan", "ninf", "nsz", "arcp", "contract"}


def _constants(dtype) -> tuple[np.ndarray, int, int]:
    """The constants array, and the bias and shift that turn the rounding constant's bits into 2^k's."""
    itype, mant, bias, hi, lo = _FORMATS[np.dtype(dtype)]
    magic = 1.5 * 2.0**mant  # adding it rounds to an integer, held in the low mantissa bits
    c = np.array([np.log2(np.e), magic, hi, lo, EXP_FLOOR, 0.5] + [1.0 / factorial(k) for k in range(12)], dtype)
    return c, bias - int(np.array(magic, dtype).view(itype)), mant


@numba.njit(cache=True, nogil=True, fastmath=_ELEMENTWISE)
def _exp_terms(z, kf, ki, c, bias, mant, n):
    """exp(max(z_j, floor)) = z_j * kf_j afterwards: z_j <- p(r), kf_j <- 2^k (kf and ki view one buffer)."""
    log2e, magic, ln2_hi, ln2_lo, floor = c[_LOG2E], c[_MAGIC], c[_LN2_HI], c[_LN2_LO], c[_FLOOR]
    t0, t1, t2, t3, t4, t5, t6, t7, t8, t9, t10, t11 = c[_TAYLOR:]
    for j in range(n):
        t = max(z[j], floor)
        kd = t * log2e + magic
        k = kd - magic
        r = (t - k * ln2_hi) - k * ln2_lo
        r2 = r * r
        r4 = r2 * r2
        q0 = (t0 + t1 * r) + r2 * (t2 + t3 * r)  # Estrin's scheme: short dependency chains
        q1 = (t4 + t5 * r) + r2 * (t6 + t7 * r)
        q2 = (t8 + t9 * r) + r2 * (t10 + t11 * r)
        z[j] = (q0 + r4 * q1) + (r4 * r4) * q2
        kf[j] = kd
    for j in range(n):
        ki[j] = (ki[j] + bias) << mant  # k's bits -> the exponent field of 2^k


@numba.njit(cache=True, nogil=True, fastmath=True)
def _softmin(out, C, h, eps, z, kf, ki, c, bias, mant):
    """out_i = -eps log sum_j exp(h_j - C_ij / eps) for each row i of C (z, kf, ki: room for C's entries)."""
    n, m = C.shape
    inv = c[_TAYLOR] / eps
    rowmax = np.empty(n, C.dtype)
    for i in range(n):  # separate loops vectorise best
        for j in range(m):
            z[i * m + j] = h[j] - C[i, j] * inv
        mx = z[i * m]
        for j in range(m):
            v = z[i * m + j]
            mx = v if v > mx else mx
        rowmax[i] = mx
        for j in range(m):
            z[i * m + j] -= mx
    _exp_terms(z, kf, ki, c, bias, mant, n * m)
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += z[i * m + j] * kf[i * m + j]
        out[i] = -eps * (np.log(s) + rowmax[i])


@numba.njit(cache=True, nogil=True, fastmath=True)
def _cost(a, b):
    """|a_i - b_j|^2 / 2 from coordinate differences (accurate in float32, unlike the expanded form)."""
    C = np.empty((a.shape[0], b.shape[0]), a.dtype)
    for i in range(a.shape[0]):
        for j in range(b.shape[0]):
            d0, d1, d2 = a[i, 0] - b[j, 0], a[i, 1] - b[j, 1], a[i, 2] - b[j, 2]
            C[i, j] = 0.5 * (d0 * d0 + d1 * d1 + d2 * d2)
    return C


@numba.njit(cache=True, nogil=True)
def _divergence(x, y, eps_list, z, kf, ki, c, bias, mant):
    """Debiased Sinkhorn divergence of two non-empty sets (geomloss's symmetric updates and extrapolation)."""
    n, m = x.shape[0], y.shape[0]
    half = c[_HALF]
    C_xy = _cost(x, y)
    C_yx = C_xy.T.copy()
    C_xx, C_yy = _cost(x, x), _cost(y, y)
    a_log, b_log = np.full(n, -np.log(n), x.dtype), np.full(m, -np.log(m), x.dtype)
    f_ba, f_aa, nf_ba, nf_aa, hx = np.empty(n, x.dtype), np.empty(n, x.dtype), np.empty(n, x.dtype), \
        np.empty(n, x.dtype), np.empty(n, x.dtype)  # fmt: skip
    g_ab, g_bb, ng_ab, ng_bb, hy = np.empty(m, x.dtype), np.empty(m, x.dtype), np.empty(m, x.dtype), \
        np.empty(m, x.dtype), np.empty(m, x.dtype)  # fmt: skip
    e = eps_list[0]
    _softmin(f_ba, C_xy, b_log, e, z, kf, ki, c, bias, mant)
    _softmin(g_ab, C_yx, a_log, e, z, kf, ki, c, bias, mant)
    _softmin(f_aa, C_xx, a_log, e, z, kf, ki, c, bias, mant)
    _softmin(g_bb, C_yy, b_log, e, z, kf, ki, c, bias, mant)
    last = len(eps_list) - 1
    for it in range(last + 2):  # the schedule, then the final extrapolation at blur^p
        e = eps_list[min(it, last)]
        hy[:] = b_log + g_ab / e
        _softmin(nf_ba, C_xy, hy, e, z, kf, ki, c, bias, mant)  # f_ba: b -> a
        hx[:] = a_log + f_ba / e
        _softmin(ng_ab, C_yx, hx, e, z, kf, ki, c, bias, mant)  # g_ab: a -> b
        hx[:] = a_log + f_aa / e
        _softmin(nf_aa, C_xx, hx, e, z, kf, ki, c, bias, mant)  # f_aa: a -> a
        hy[:] = b_log + g_bb / e
        _softmin(ng_bb, C_yy, hy, e, z, kf, ki, c, bias, mant)  # g_bb: b -> b
        if it <= last:  # symmetric, averaged updates
            f_ba[:] = half * (f_ba + nf_ba)
            g_ab[:] = half * (g_ab + ng_ab)
            f_aa[:] = half * (f_aa + nf_aa)
            g_bb[:] = half * (g_bb + ng_bb)
        else:
            f_ba[:] = nf_ba
            g_ab[:] = ng_ab
            f_aa[:] = nf_aa
            g_bb[:] = ng_bb
    # S = <a, f_ba - f_aa> + <b, g_ab - g_bb>
    return np.sum((f_ba - f_aa).astype(np.float64)) / n + np.sum((g_ab - g_bb).astype(np.float64)) / m


@numba.njit(cache=True, nogil=True)
def _divergences(x, x_start, x_count, y, y_start, y_count, eps, eps_start, eps_count, pairs, c, bias, mant, kf, ki,
                 out):  # fmt: skip
    """out[k] for each pair k in ``pairs``: sets and schedules given as slices of x, y and eps; kf and ki view
    one buffer with room for the largest cost matrix."""
    z = np.empty(len(kf), x.dtype)
    for k in pairs:
        out[k] = _divergence(x[x_start[k] : x_start[k] + x_count[k]], y[y_start[k] : y_start[k] + y_count[k]],
                             eps[eps_start[k] : eps_start[k] + eps_count[k]], z, kf, ki, c, bias, mant)  # fmt: skip


def epsilon_schedule(diameter: float, blur: float, scaling: float, p: int = 2) -> list[float]:
    """geomloss's temperatures: diameter^p, then every scaling^p step down from there, then blur^p."""
    diameter = max(diameter, 1e-9)  # geomloss fails on a zero diameter (log 0); any tiny value is exact there
    steps = np.arange(p * np.log(diameter), p * np.log(blur), p * np.log(scaling))
    return [diameter**p] + [float(np.exp(e)) for e in steps] + [blur**p]


def _starts(counts: np.ndarray) -> np.ndarray:
    """Where each of the concatenated segments of these lengths starts."""
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)


def _segment_extent(points: np.ndarray, starts: np.ndarray, counts: np.ndarray, sel: np.ndarray):
    """Per-coordinate min and max of the segments sel (all non-empty)."""
    nz = np.flatnonzero(counts > 0)  # reduceat needs the starts of every non-empty segment
    lo, hi = np.minimum.reduceat(points, starts[nz]), np.maximum.reduceat(points, starts[nz])
    row = np.searchsorted(nz, sel)
    return lo[row], hi[row]


def _diameters(x, xs, x_counts, y, ys, y_counts, sel) -> np.ndarray:
    """Bounding-box diagonal of x and y together for each pair in sel, as geomloss computes it."""
    (xlo, xhi), (ylo, yhi) = _segment_extent(x, xs, x_counts, sel), _segment_extent(y, ys, y_counts, sel)
    return np.linalg.norm(np.maximum(xhi, yhi) - np.minimum(xlo, ylo), axis=1)


def sinkhorn_divergences(
    x: np.ndarray,
    x_counts: np.ndarray,
    y: np.ndarray,
    y_counts: np.ndarray,
    *,
    blur: float = 0.05,
    scaling: float = 0.5,
    dtype: type | np.dtype = np.float32,
    empty_value: float = float("nan"),
    workers: int = 2,
) -> np.ndarray:
    """Sinkhorn divergence S(x_k, y_k) for K pairs of point sets given as concatenated segments.

    x: (sum x_counts, 3) points, segment k has x_counts[k] rows (likewise y). Pairs where either
    set is empty get ``empty_value``. Coordinates should be centred per pair (e.g. on the query
    point): the divergence is translation invariant and small coordinates keep float32 accurate.
    ``dtype`` (float32 or float64) is the precision of the iterations; float32 differs from float64 by ~1e-6
    relative.
    """
    x_counts, y_counts = np.asarray(x_counts, np.int64), np.asarray(y_counts, np.int64)
    K = len(x_counts)
    out = np.full(K, empty_value, np.float64)
    xs, ys = _starts(x_counts), _starts(y_counts)
    ok = np.flatnonzero((x_counts > 0) & (y_counts > 0))
    if len(ok) == 0:
        return out
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    schedules = [epsilon_schedule(float(d), blur, scaling) for d in _diameters(x, xs, x_counts, y, ys, y_counts, ok)]
    eps_count = np.zeros(K, np.int64)
    eps_count[ok] = [len(s) for s in schedules]
    eps_start = _starts(eps_count)
    c, bias, mant = _constants(dtype)
    args = (np.ascontiguousarray(x, c.dtype), xs, x_counts, np.ascontiguousarray(y, c.dtype), ys, y_counts,
            np.concatenate(schedules).astype(c.dtype), eps_start, eps_count)  # fmt: skip
    # Threads take every n-th pair in order of work, so that each gets a like share.
    work = (x_counts[ok] + y_counts[ok]) ** 2 * eps_count[ok]
    order = ok[np.argsort(-work, kind="stable")]
    n = max(1, min(workers, len(ok)))
    itype = _FORMATS[c.dtype][0]

    def run(part: np.ndarray) -> None:
        kf = np.empty(int(np.maximum(x_counts[part], y_counts[part]).max()) ** 2, c.dtype)
        _divergences(*args, part, c, bias, mant, kf, kf.view(itype), out)

    with ThreadPoolExecutor(n) as ex:
        list(ex.map(run, [order[i::n] for i in range(n)]))
    return out
