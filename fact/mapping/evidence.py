"""Evidence beyond the pair: kinematic plausibility of odometry edges, cycle residuals through loops, how far
the solved map moves an edge, and whether the edge's registration holds it in place.

A slide along a corridor or open road leaves the clouds overlapping as well as before (a weakly constrained
scan, fact.mapping.degeneracy), so FACT cannot see it; the scan times and the loop closures can.

Kinematics: an odometry edge's forward motion M (earlier scan to later) over its dt gives a twist rate
xi = log(M) / dt (rotation rate, velocity; body frame). The reference is the component-wise median of the
rates of the REFERENCE_EDGES nearest other odometry edges on each side in time; the implied acceleration is
|v - v_ref| / dt, the change from the neighbours' velocity within one edge's time. The median of 2 x 3 ignores
up to two bad neighbours: one bad edge stands out of a run of good ones and its neighbours stay clean, two
consecutive bad edges are both caught. Longer runs can spill on to their neighbours, and so can two bad edges
within three of the sequence's ends, where the reference is one-sided (a real acceleration reads up to 2x).
Neighbours more than REFERENCE_WINDOW_S away (past a run of flagged edges) are no reference.
An edge is implausible when its speed, acceleration, rotation rate or lateral acceleration (speed x rotation
rate) exceeds VehicleLimits; the speed and acceleration limits are widened by what a good registration's
error does (odometry_noise_m / dt, / dt^2).

Measured speed: where the scene has the speeds of a source beside the lidar (Scene.speeds: wheel odometry,
the CAN bus, GNSS/INS), calibrated in scale against the registration (speed_scale: the median ratio over the
edges), the path an edge must span is their trapezoid 0.5 (v_a + v_b) dt long (exact under constant
acceleration). An edge whose path (the arc of its constant twist) differs from it by more than the
registration's noise plus the speed source's (SPEED_NOISE_MPS, SPEED_SCALE_TOL) is nobody's reference, and
implausible ("measured_speed") when it is also off by MEASURED_BAR_M, the bar of FACT's flag: a slide along
a corridor changes the distance driven, which no other check sees edge by edge. Within the noise, the speeds
confirm the edge's distance (``speed_agrees``). The motion model takes the path's length from the speeds too, its direction
and rotation from the neighbours.

Cycles: a loop (i, j, T_i_j) and the odometry path from i to j form a cycle with residual E = T_i_j^-1 T_chain
(the identity when the edges agree), consistent while |t(E)| and angle(E) stay within a base tolerance plus
a drift share of the path length. Localisation: an edge on a consistent cycle is cleared; the suspects are
picked greedily among the rest, the edges on the most not yet explained inconsistent cycles, ties all taken
(``tied``: the edges the loops cannot tell apart). Errors that cancel within a cycle (a misplaced scan's two
edges) clear each other there; a greedy explanation can mask a second error on the same cycles.

The map: the pose graph solved with its loops spreads each cycle's residual over the edges in proportion to
their covariance, so the weakly constrained edges of a corridor take what the loops say of them, where the
cycles' localisation ties. ``map_disagreement`` is how far the solved map places an edge's source from where
the edge's measurement does.

Registration drift: GICP coarse to fine from an edge's own estimate (fact.mapping.registration.reregister)
lands where the pair's geometry puts its optimum. An odometry that ran out of iterations along a weak axis
(a slow start from rest on an open road) stops short of it, and the re-registration moves on;
``registration_drift`` is that move. A registration that converged to a wrong optimum stays there: drift
cannot see it, the map or FACT may.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Collection, Sequence
from dataclasses import dataclass, fields
from itertools import islice
from typing import Literal

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components

from fact.errors import FactError
from fact.geometry import BAD_CLASS, CLASS_BOUNDS_M, invert, relative, rotation_angle, se3_exp, se3_log
from fact.io.scene import Edge, Scene, TimeSource, scan_clock

Limit = Literal["speed", "acceleration", "yaw_rate", "lateral_acceleration", "measured_speed"]
REFERENCE_EDGES = 3  # trusted odometry neighbours per side in the kinematic reference (median of up to 6)
REFERENCE_WINDOW_S = 2.0  # within this of the edge: over longer a car's velocity changes beyond the widening
CYCLE_TOL_M = 0.10  # a consistent short cycle's residual: the I1/I2 class bound, below it an edge is good
CYCLE_DRIFT = 0.005  # plus 0.5 % of the path length, a good lidar odometry's drift (KITTI leaders 0.5-1 %)
CYCLE_TOL_RAD = 0.01
CYCLE_DRIFT_RAD_PER_M = 1e-4  # ~3x the rotation drift of KITTI's leading lidar odometry (0.002 deg/m)
SPEED_NOISE_MPS = 0.1  # a speed source's noise: wheel encoders, CAN speed, GNSS/INS velocity
SPEED_SCALE_TOL = 0.015  # its scale error left after calibration (speed_scale): load, tyre wear, a lever arm
SCALE_MIN_MPS = 1.0  # steps slower than this do not calibrate the speeds' scale
SCALE_MIN_STEPS = 5
MEASURED_BAR_M = CLASS_BOUNDS_M[BAD_CLASS - 1]  # an edge is implausible off its speeds by I3's bound (0.25 m)


@dataclass(frozen=True)
class VehicleLimits:
    """What a road car can do, generous bounds that a real drive stays inside (m/s, m/s^2, rad/s, m)."""

    max_speed: float = 50.0  # 180 km/h: above posted limits off unrestricted motorways; recipes cap at 40
    max_acceleration: float = 8.0  # emergency braking on dry asphalt, ~0.8 g (UNECE R13-H asks >= 6.43)
    max_yaw_rate: float = 1.5  # full lock (radius ~5 m) meets the lateral limit at sqrt(8 x 5) = 6.3 m/s: 1.26
    max_lateral_acceleration: float = 8.0  # a road car's tyre grip, 0.8-0.9 g on a skidpad
    odometry_noise_m: float = 0.05  # translation error of a good registration, tolerated on top

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise FactError(f"vehicle limit {f.name} must be a positive number (got {v!r})")

    @classmethod
    def from_dict(cls, d: dict | None) -> VehicleLimits:
        """Limits from a config mapping (a recipe's or scene meta's ``vehicle:``), defaults for the rest."""
        unknown = sorted(set(d or {}) - {f.name for f in fields(cls)})
        if unknown:
            raise FactError(f"unknown vehicle limits {unknown}; known: {[f.name for f in fields(cls)]}")
        return cls(**(d or {}))


@dataclass(frozen=True)
class KinematicEvidence:
    """What an odometry edge implies about the vehicle's motion, against VehicleLimits."""

    dt: float  # s between the edge's scans
    time_source: TimeSource  # the scene's timestamps, or scan index / sensor.rate_hz
    speed: float  # m/s: translation / dt
    acceleration: float | None  # m/s^2: |v - v_ref| / dt; None without a trusted neighbour
    yaw_rate: float  # rad/s: rotation angle / dt (a ground vehicle's is all yaw)
    lateral_acceleration: float  # m/s^2: speed x yaw_rate
    ratio: float  # the largest quantity over its (widened) limit: <= 1 is plausible
    worst: Limit  # the limit that gave the ratio
    implausible: bool
    measured_speed: float | None = None  # m/s: the scene's speeds at the two scans, averaged; None without
    measured_ratio: float | None = None  # how far its path's speed is off that, over the noise tolerance

    @property
    def speed_agrees(self) -> bool:
        """Whether measured speeds confirm the edge's distance (False without speeds)."""
        return self.measured_ratio is not None and self.measured_ratio <= 1.0


@dataclass(frozen=True)
class Cycle:
    """A loop closure against the odometry path between its scans."""

    loop: int  # edge index of the loop
    path: tuple[int, ...]  # odometry edge indices from the loop's target to its source
    length: float  # m, the path's summed translations
    residual_m: float  # |t| of T_loop^-1 T_chain (the loop source's frame)
    residual_rad: float
    consistent: bool

    @property
    def edges(self) -> tuple[int, ...]:
        return (self.loop, *self.path)


@dataclass(frozen=True)
class CycleEvidence:
    """What the loops' cycles say of one edge (the rule: the module docstring)."""

    cycles: int  # cycles through the edge
    inconsistent: int  # of them inconsistent
    min_residual_m: float  # smallest translation residual of a cycle through it
    suspect: bool  # picked to explain inconsistent cycles
    tied: int  # suspects the loops cannot tell apart from this one, itself included; 0 if not suspect
    residual_m: float | None = None  # a loop's own cycle; None for odometry
    residual_rad: float | None = None

    @property
    def share(self) -> float:
        return self.inconsistent / self.cycles


def scan_times(scene: Scene) -> tuple[np.ndarray, TimeSource] | None:
    """Scan times in seconds: the scene's timestamps, else index / sensor.rate_hz; None when neither is known."""
    return scan_clock(scene.timestamps, scene.sensor, len(scene))


@dataclass
class _Step:
    """An odometry edge with a usable time: index, earlier scan, midpoint time, dt, motion earlier -> later."""

    k: int
    first: int
    mid: float
    dt: float
    M: np.ndarray
    measured_speed: float | None = None  # the scene's speeds at the two scans, averaged
    rate: np.ndarray | None = None  # se3_log(M) / dt, the twist (set for all steps at once by _timeline)

    def oriented(self, M: np.ndarray, e: Edge) -> np.ndarray:
        """A forward motion as the edge's T_target_source (and back: the map is its own inverse)."""
        return M if e.target == self.first else invert(M)


def _timeline(scene: Scene, edges: Sequence[Edge]) -> tuple[list[_Step], TimeSource] | None:
    """The odometry edges with a finite, positive dt, by midpoint time."""
    if (found := scan_times(scene)) is None:
        return None
    t, v, steps = found[0], scene.speeds, []
    for k, e in enumerate(edges):
        a, b = sorted((e.target, e.source))
        if e.kind == "odometry" and np.isfinite(dt := t[b] - t[a]) and dt > 0:
            speed = None if v is None else 0.5 * float(v[a] + v[b])
            steps.append(_Step(k, a, 0.5 * (t[a] + t[b]), float(dt), e.T if e.target == a else invert(e.T), speed))
    if steps:
        rates = se3_log(np.stack([s.M for s in steps])) / np.array([s.dt for s in steps])[:, None]
        for s, r in zip(steps, rates):
            s.rate = r
    if (scale := speed_scale(steps)) != 1.0:
        for s in steps:
            s.measured_speed *= scale
    return sorted(steps, key=lambda s: s.mid), found[1]


def speed_scale(steps: Sequence[_Step]) -> float:
    """The factor that calibrates the measured speeds against the registration: the median over the steps
    moving at SCALE_MIN_MPS or more of path speed over measured speed (a wheel's radius is off by a few %;
    the median ignores a minority of bad edges); 1 with fewer than SCALE_MIN_STEPS such steps."""
    ratios = [float(np.linalg.norm(s.rate[3:])) / s.measured_speed for s in steps
              if s.measured_speed is not None and s.measured_speed >= SCALE_MIN_MPS]  # fmt: skip
    return float(np.median(ratios)) if len(ratios) >= SCALE_MIN_STEPS else 1.0


def _sides(steps: list[_Step], i: int, skip: Collection[int], count: int) -> list[_Step]:
    """Up to ``count`` trusted steps on each side of position i, nearest first (before, then after)."""
    sides = (range(i - 1, -1, -1), range(i + 1, len(steps)))
    return [s for side in sides for s in islice((steps[j] for j in side if steps[j].k not in skip), count)]


def motion_model_guess(
    scene: Scene, k: int, exclude: Collection[int] = frozenset(), *, edges: Sequence[Edge] | None = None
) -> np.ndarray | None:
    """Edge k's T_i_j as constant velocity predicts it from the nearest trusted odometry edges.

    Skips edge k and those in ``exclude``; interpolates the twist rates of the nearest trusted edge before
    and after linearly in time (one side alone: extrapolates), times edge k's dt; with the scene's speeds the
    translation is scaled to the distance they imply. None for a loop, an edge without a time, or when no
    trusted neighbour is left. ``edges`` default to the scene's.
    """
    edges = scene.edges if edges is None else edges
    if not 0 <= k < len(edges):
        raise FactError(f"no edge {k} in a graph of {len(edges)}")
    steps = (_timeline(scene, edges) or ([], None))[0]
    i = next((i for i, s in enumerate(steps) if s.k == k), None)
    if i is None or not (near := _sides(steps, i, {k, *exclude}, 1)):
        return None
    a, b, s = near[0], near[-1], steps[i]
    rate = a.rate if a.mid == b.mid else a.rate + (b.rate - a.rate) * (s.mid - a.mid) / (b.mid - a.mid)
    if s.measured_speed is not None and (v := float(np.linalg.norm(rate[3:]))) > 0:
        rate = np.concatenate([rate[:3], rate[3:] * s.measured_speed / v])  # the path's length from the speeds
    return s.oriented(se3_exp(rate * s.dt), edges[k])


def kinematic_evidence(
    scene: Scene,
    limits: VehicleLimits | None = None,
    *,
    exclude: Collection[int] = frozenset(),
    edges: Sequence[Edge] | None = None,
) -> list[KinematicEvidence | None]:
    """Per edge, the motion its T implies against the limits; None for loops and edges without a time.

    Edges in ``exclude`` (e.g. flagged ones) still get evidence but are no other edge's reference.
    """
    lim, edges = limits or VehicleLimits(), scene.edges if edges is None else edges
    out: list[KinematicEvidence | None] = [None] * len(edges)
    steps, source = _timeline(scene, edges) or ([], "rate")
    off = {s.k: r for s in steps if (r := _off_measured_speed(s, lim)) is not None}
    skip = {*exclude, *(k for k, r in off.items() if r > 1.0)}  # off the measured speed: no one's reference
    for i, s in enumerate(steps):
        sides = _sides(steps, i, {s.k, *skip}, REFERENCE_EDGES)
        ref = [m.rate for m in sides if abs(m.mid - s.mid) <= REFERENCE_WINDOW_S]
        acc = float(np.linalg.norm(s.rate[3:] - _median_rows(ref)[3:])) / s.dt if ref else None
        speed, yaw = float(np.linalg.norm(s.M[:3, 3])) / s.dt, float(np.linalg.norm(s.rate[:3]))
        ratios: dict[Limit, float] = {
            "speed": speed / (lim.max_speed + lim.odometry_noise_m / s.dt),
            "acceleration": 0.0 if acc is None else acc / (lim.max_acceleration + lim.odometry_noise_m / s.dt**2),
            "yaw_rate": yaw / lim.max_yaw_rate,
            "lateral_acceleration": speed * yaw / lim.max_lateral_acceleration,
        }
        if s.k in off:  # the distance off the speeds, against the noise or the flag bar, the larger
            ratios["measured_speed"] = off[s.k] / max(1.0, MEASURED_BAR_M / (_speed_tolerance(s, lim) * s.dt))
        w = max(ratios, key=ratios.__getitem__)
        out[s.k] = KinematicEvidence(s.dt, source, speed, acc, yaw, speed * yaw, ratios[w], w, ratios[w] > 1.0,
                                     s.measured_speed, off.get(s.k))  # fmt: skip
    return out


def _median_rows(rows: list[np.ndarray]) -> np.ndarray:
    """np.median(rows, axis=0) for a few rows, without its overhead (a sequence has thousands of steps)."""
    a = np.sort(np.asarray(rows), axis=0)
    return 0.5 * (a[(len(a) - 1) // 2] + a[len(a) // 2])


def _speed_tolerance(s: _Step, lim: VehicleLimits) -> float:
    """m/s: the registration's noise and the speed source's."""
    return lim.odometry_noise_m / s.dt + SPEED_NOISE_MPS + SPEED_SCALE_TOL * (s.measured_speed or 0.0)


def _off_measured_speed(s: _Step, lim: VehicleLimits) -> float | None:
    """How far the step's speed along its path (the arc of its constant twist) is off the measured speed, over
    the tolerance; None without speeds."""
    if s.measured_speed is None:
        return None
    return abs(float(np.linalg.norm(s.rate[3:])) - s.measured_speed) / _speed_tolerance(s, lim)


class _OdometryPaths:
    """Paths between scans along the odometry edges: ``paths(i, j)`` is (the edge indices from i to j, the chained
    T_i_j, the path's summed translations), or None where the odometry does not join them. Breadth first from j
    (fewest edges); where the odometry is a forest (a chain, as it usually is) its one path, read from each scan's
    transform to the root of its tree, so that a sequence's thousand loops of thousands of edges cost little."""

    def __init__(self, n: int, edges: Sequence[Edge]):
        self.edges, self.index = edges, {}
        for k, e in enumerate(edges):
            if e.kind == "odometry" and e.target != e.source:
                self.index.setdefault((e.target, e.source), k)
                self.index.setdefault((e.source, e.target), k)
        rows, cols = zip(*self.index) if self.index else ((), ())
        self.graph = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
        self.length = np.array([float(np.linalg.norm(e.T[:3, 3])) for e in edges])
        n_trees, self.tree = connected_components(self.graph, directed=False)
        self.forest = len(self.index) // 2 == n - n_trees
        if self.forest:
            self.parent, self.step = np.full(n, -1), np.full(n, -1)
            self.depth, self.dist = np.zeros(n, np.int64), np.zeros(n)
            self.T_root = np.tile(np.eye(4), (n, 1, 1))
            for root in np.unique(self.tree, return_index=True)[1]:
                order, pred = breadth_first_order(self.graph, root, directed=False, return_predecessors=True)
                for b in order[1:]:
                    a = int(pred[b])
                    m = self.index[(a, int(b))]
                    self.parent[b], self.step[b], self.depth[b] = a, m, self.depth[a] + 1
                    self.dist[b] = self.dist[a] + self.length[m]
                    self.T_root[b] = self.T_root[a] @ self._oriented(m, a, int(b))
            linked = self.parent >= 0
            self.chain = bool(np.all(self.parent[linked] == np.flatnonzero(linked) - 1))  # scan k-1 -> k throughout

    def _oriented(self, m: int, a: int, b: int) -> np.ndarray:
        """Edge m as T_a_b."""
        return self.edges[m].T if self.edges[m].key == (a, b) else invert(self.edges[m].T)

    def __call__(self, i: int, j: int) -> tuple[list[int], np.ndarray, float] | None:
        if self.forest:
            if self.tree[i] != self.tree[j]:
                return None
            T_ij, d = invert(self.T_root[i]) @ self.T_root[j], self.dist
            if self.chain:  # the path is the steps between them
                lo, hi = min(i, j), max(i, j)
                steps = self.step[lo + 1 : hi + 1].tolist()
                return (steps if i < j else steps[::-1]), T_ij, float(d[hi] - d[lo])
            up, down, a, b = [], [], i, j
            while a != b:
                if self.depth[a] >= self.depth[b]:
                    up.append(int(self.step[a]))
                    a = self.parent[a]
                else:
                    down.append(int(self.step[b]))
                    b = self.parent[b]
            return up + down[::-1], T_ij, float(d[i] + d[j] - 2 * d[a])
        pred = breadth_first_order(self.graph, j, directed=False, return_predecessors=True)[1]
        path, chain, a = [], np.eye(4), i
        while a != j and pred[a] >= 0:
            b = int(pred[a])
            m = self.index[(a, b)]
            path.append(m)
            chain = chain @ self._oriented(m, a, b)
            a = b
        return (path, chain, float(self.length[path].sum())) if a == j else None


def loop_cycles(scene: Scene, poses: np.ndarray | None = None, *, edges: Sequence[Edge] | None = None) -> list[Cycle]:
    """The cycle of every loop whose scans the odometry joins: the loop against the path between them.

    The chain is the path's edges composed, or relative(poses[i], poses[j]) when poses are given (e.g. the
    map after fixes). Consistent: residual within CYCLE_TOL_M / _RAD + CYCLE_DRIFT / _RAD_PER_M x length.
    """
    edges, n = scene.edges if edges is None else edges, len(scene)
    if poses is not None and np.shape(poses) != (n, 4, 4):
        raise FactError(f"{len(poses)} poses for {n} scans")
    paths, out = _OdometryPaths(n, edges), []
    for k, e in enumerate(edges):
        if e.kind != "loop" or (found := paths(e.target, e.source)) is None:
            continue
        path, chain, length = found
        E = invert(e.T) @ (chain if poses is None else relative(poses[e.target], poses[e.source]))
        res_m, res_rad = float(np.linalg.norm(E[:3, 3])), rotation_angle(E)
        ok = res_m <= CYCLE_TOL_M + CYCLE_DRIFT * length and res_rad <= CYCLE_TOL_RAD + CYCLE_DRIFT_RAD_PER_M * length
        out.append(Cycle(k, tuple(path), length, res_m, res_rad, ok))
    return out


def _suspects(cycles: Sequence[Cycle]) -> dict[int, int]:
    """Edge -> tied count of the edges picked, greedily, to explain the inconsistent cycles."""
    cleared = {k for c in cycles if c.consistent for k in c.edges}
    through: dict[int, set[int]] = defaultdict(set)
    for n, c in enumerate(cycles):
        for k in () if c.consistent else set(c.edges) - cleared:
            through[k].add(n)
    unexplained, out = set().union(*through.values()), {}
    while unexplained:
        counts = {k: len(s & unexplained) for k, s in through.items() if k not in out}
        if (best := max(counts.values(), default=0)) == 0:
            break  # the rest lies on cleared edges only
        picked = {k: frozenset(through[k] & unexplained) for k, c in counts.items() if c == best}
        out |= {k: sum(x == explained for x in picked.values()) for k, explained in picked.items()}
        unexplained -= set().union(*picked.values())
    return out


def cycle_evidence(
    scene: Scene, poses: np.ndarray | None = None, *, edges: Sequence[Edge] | None = None
) -> list[CycleEvidence | None]:
    """Per edge, what the loops' cycles through it say (see loop_cycles); None for an edge on no cycle."""
    cycles = loop_cycles(scene, poses, edges=edges)
    out: list[CycleEvidence | None] = [None] * len(scene.edges if edges is None else edges)
    if not cycles:
        return out
    suspects, n = _suspects(cycles), len(out)
    # every (edge, cycle through it) at once: a sequence's thousand loops have millions
    on = np.concatenate([np.asarray(c.edges, np.int64) for c in cycles])
    of = np.repeat(np.arange(len(cycles)), [len(c.path) + 1 for c in cycles])
    through = np.bincount(on, minlength=n)
    bad = np.bincount(on, weights=np.array([not c.consistent for c in cycles], float)[of], minlength=n)
    least = np.full(n, np.inf)
    np.minimum.at(least, on, np.array([c.residual_m for c in cycles])[of])
    own = {c.loop: c for c in cycles}
    for k in np.flatnonzero(through).tolist():
        o = own.get(k)
        out[k] = CycleEvidence(
            int(through[k]), int(bad[k]), float(least[k]), k in suspects, suspects.get(k, 0),
            None if o is None else o.residual_m, None if o is None else o.residual_rad,
        )  # fmt: skip
    return out


def map_disagreement(poses: np.ndarray, edges: Sequence[Edge]) -> list[float]:
    """Per edge, how far (m) the map ``poses`` places the source scan from where the measurement does: the
    translation of T_i_j^-1 P_i^-1 P_j, in the source frame."""
    if not edges:
        return []
    ends, T = np.array([e.key for e in edges]), np.array([e.T for e in edges])
    D = invert(T) @ relative(poses[ends[:, 0]], poses[ends[:, 1]])
    return np.linalg.norm(D[:, :3, 3], axis=1).tolist()


def registration_drift(source: np.ndarray, target: np.ndarray, T: np.ndarray, num_threads: int = 2) -> float:
    """How far (m) GICP re-registration from T moves the source scan: the translation of T^-1 T_reregistered.
    Clouds as the registration takes them (range-cropped, sensor frames)."""
    from fact.mapping.registration import reregister

    T_reg = reregister(source, target, T, information="small_gicp", num_threads=num_threads).T  # only T is read
    return float(np.linalg.norm((invert(T) @ T_reg)[:3, 3]))
