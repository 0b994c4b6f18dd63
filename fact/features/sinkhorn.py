"""Batched debiased Sinkhorn divergence over many small point sets, matching geomloss exactly.

Replicates ``geomloss.SamplesLoss("sinkhorn", p=2, blur, scaling, debias=True, backend="tensorized")``
called once per pair of sets: cost |x-y|^2/2, uniform weights, symmetric log-domain updates with
epsilon-scaling from the pair's own bounding-box diameter down to blur^2, and the final extrapolation.
Sets are padded (weight 0, log-weight -inf) and grouped by schedule length, so every group runs one
plain loop with a per-element temperature.
"""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

import numpy as np
import torch

# Padded entries B (N+M)^2 of one group: bounds its memory (2 MiB in float32) and keeps it in cache.
GROUP_ENTRIES = 1 << 19
_EXP_FLOOR = -80.0


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run a block with n intra-op torch threads (process-wide), then restore the setting.

    Many small ops want n=1: torch's threads spin at every op's barrier and slow down many-fold
    when the cores are shared with other processes.
    """
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def epsilon_schedule(diameter: float, blur: float, scaling: float, p: int = 2) -> list[float]:
    """geomloss's temperatures: diameter^p, then every scaling^p step down from there, then blur^p."""
    diameter = max(diameter, 1e-9)  # geomloss fails on a zero diameter (log 0); any tiny value is exact there
    steps = np.arange(p * np.log(diameter), p * np.log(blur), p * np.log(scaling))
    return [diameter**p] + [float(np.exp(e)) for e in steps] + [blur**p]


def _cost(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """|x-y|^2 / 2 from coordinate differences (accurate in float32, unlike the expanded form)."""
    C = (x[:, :, None, 0] - y[:, None, :, 0]).square_()
    for k in range(1, x.shape[-1]):
        C.add_((x[:, :, None, k] - y[:, None, :, k]).square_())
    return C.mul_(0.5)


def _softmin(eps: torch.Tensor, neg_inv_eps: torch.Tensor, C: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """-eps log sum_j exp(h_j - C_ij / eps) per batch element (eps: (B,1,1), C: (B,N,M), h: (B,M))."""
    z = torch.addcmul(h.unsqueeze(1), C, neg_inv_eps)
    m = z.amax(2, keepdim=True)
    # Terms below e^-80 cannot change a sum >= 1 even in float64, and torch's exp is ~100x slower
    # on arguments that underflow: clamping is exact and fast.
    return -eps[:, :, 0] * (z.sub_(m).clamp_(min=_EXP_FLOOR).exp_().sum(2).log_() + m[:, :, 0])


def sinkhorn_padded(
    x: torch.Tensor,
    y: torch.Tensor,
    x_mask: torch.Tensor,
    y_mask: torch.Tensor,
    eps_list: torch.Tensor,
) -> torch.Tensor:
    """Debiased Sinkhorn divergences of a padded batch with one schedule length.

    x: (B,N,3), y: (B,M,3) with boolean masks of real points (each row at least one), eps_list:
    (B,L) per-element temperatures, the last one blur^p. Returns (B,) in the points' dtype.
    """
    a = x_mask.to(x.dtype) / x_mask.sum(1, keepdim=True)
    b = y_mask.to(y.dtype) / y_mask.sum(1, keepdim=True)
    a_log = torch.where(x_mask, a.log(), -torch.inf)
    b_log = torch.where(y_mask, b.log(), -torch.inf)
    C_xy, C_xx, C_yy = _cost(x, y), _cost(x, x), _cost(y, y)
    C_yx = C_xy.transpose(1, 2).contiguous()
    eps_all = eps_list.to(x.dtype)[:, :, None, None]  # (B,L,1,1)

    def softmins(k: int, h_a: torch.Tensor, h_b: torch.Tensor, h_aa: torch.Tensor, h_bb: torch.Tensor):
        eps = eps_all[:, k]
        nie = -1.0 / eps
        return (
            _softmin(eps, nie, C_xy, h_b),  # f_ba: b -> a
            _softmin(eps, nie, C_yx, h_a),  # g_ab: a -> b
            _softmin(eps, nie, C_xx, h_aa),  # f_aa: a -> a
            _softmin(eps, nie, C_yy, h_bb),  # g_bb: b -> b
        )

    f_ba, g_ab, f_aa, g_bb = softmins(0, a_log, b_log, a_log, b_log)
    last = eps_all.shape[1] - 1
    for i in range(last + 2):  # the schedule, then geomloss's final extrapolation at blur^p
        k = min(i, last)
        e = eps_all[:, k, :, 0]
        new = softmins(k, a_log + f_ba / e, b_log + g_ab / e, a_log + f_aa / e, b_log + g_bb / e)
        if i <= last:  # symmetric, averaged updates
            f_ba, g_ab, f_aa, g_bb = (0.5 * (old + upd) for old, upd in zip((f_ba, g_ab, f_aa, g_bb), new))
        else:
            f_ba, g_ab, f_aa, g_bb = new
    # S = <a, f_ba - f_aa> + <b, g_ab - g_bb>; padded entries have weight 0 (and finite potentials).
    fa = torch.where(x_mask, a * (f_ba - f_aa), 0.0).sum(1)
    gb = torch.where(y_mask, b * (g_ab - g_bb), 0.0).sum(1)
    return fa + gb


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


def _pad(points: np.ndarray, starts: np.ndarray, counts: np.ndarray, sel: np.ndarray, width: int):
    """Padded (B,width,3) points and mask for the segments sel (padding at the origin)."""
    j = np.arange(width)
    mask = j[None, :] < counts[sel, None]
    idx = np.where(mask, starts[sel, None] + j[None, :], 0)
    return np.where(mask[..., None], points[idx], 0.0), mask


def sinkhorn_divergences(
    x: np.ndarray,
    x_counts: np.ndarray,
    y: np.ndarray,
    y_counts: np.ndarray,
    *,
    blur: float = 0.05,
    scaling: float = 0.5,
    dtype: torch.dtype = torch.float32,
    empty_value: float = float("nan"),
    workers: int = 2,
) -> np.ndarray:
    """Sinkhorn divergence S(x_k, y_k) for K pairs of point sets given as concatenated segments.

    x: (sum x_counts, 3) points, segment k has x_counts[k] rows (likewise y). Pairs where either
    set is empty get ``empty_value``. Coordinates should be centred per pair (e.g. on the query
    point): the divergence is translation invariant and small coordinates keep float32 accurate.
    """
    x_counts, y_counts = np.asarray(x_counts, np.int64), np.asarray(y_counts, np.int64)
    K = len(x_counts)
    out = np.full(K, empty_value, np.float64)
    xs = np.concatenate([[0], np.cumsum(x_counts)[:-1]]).astype(np.int64)
    ys = np.concatenate([[0], np.cumsum(y_counts)[:-1]]).astype(np.int64)
    ok = np.flatnonzero((x_counts > 0) & (y_counts > 0))
    if len(ok) == 0:
        return out
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    diam = _diameters(x, xs, x_counts, y, ys, y_counts, ok)
    schedules = [epsilon_schedule(float(d), blur, scaling) for d in diam]
    lengths = np.array([len(s) for s in schedules])
    jobs = []
    for L in np.unique(lengths):
        members = ok[lengths == L]
        eps_rows = np.array([schedules[i] for i in np.flatnonzero(lengths == L)])
        # Sort by |x| in 30 % bins, then |y|: neighbours in the order pad little on both sides.
        order = np.lexsort((y_counts[members], np.floor(np.log(x_counts[members]) / np.log(1.3))))
        for chunk in _chunks(x_counts[members[order]], y_counts[members[order]]):
            jobs.append((members[order[chunk]], eps_rows[order[chunk]]))

    def run(job) -> None:
        sel, eps_rows = job
        xp, xm = _pad(x, xs, x_counts, sel, int(x_counts[sel].max()))
        yp, ym = _pad(y, ys, y_counts, sel, int(y_counts[sel].max()))
        t = [torch.from_numpy(a) for a in (xp, yp, xm, ym, eps_rows)]
        out[sel] = sinkhorn_padded(t[0].to(dtype), t[1].to(dtype), t[2], t[3], t[4]).double().numpy()

    # Parallel over chunks with single-threaded torch ops (see torch_threads).
    with torch_threads(1), ThreadPoolExecutor(max(1, workers)) as ex:
        list(ex.map(run, jobs[::-1]))  # largest first for balance
    return out


def _chunks(nx: np.ndarray, ny: np.ndarray) -> list[np.ndarray]:
    """Split sorted sets into consecutive runs whose padded matrices stay under GROUP_ENTRIES."""
    chunks, start, N, M = [], 0, 0, 0
    for i in range(len(nx)):
        N, M = max(N, int(nx[i])), max(M, int(ny[i]))
        if i > start and (i + 1 - start) * (N + M) ** 2 > GROUP_ENTRIES:
            chunks.append(np.arange(start, i))
            start, N, M = i, int(nx[i]), int(ny[i])
    chunks.append(np.arange(start, len(nx)))
    return chunks
