"""Kinematic plausibility and cycle residuals on constructed scenes with known answers."""

from dataclasses import replace

import numpy as np
import pytest
from test_registration import make_scan, make_world

from fact.errors import FactError
from fact.geometry import from_xyz_rpy, invert, make_T, relative, se3_exp, se3_log
from fact.io.scene import Edge, Scan, Scene, odometry_edges
from fact.mapping.evidence import (
    VehicleLimits,
    cycle_evidence,
    kinematic_evidence,
    loop_cycles,
    map_disagreement,
    motion_model_guess,
    registration_drift,
)
from fact.mapping.posegraph import rechain
from fact.sensors import HDL64E

RNG = np.random.default_rng(0)
SENSOR = replace(HDL64E, rate_hz=10.0)


def scene_of(poses, times=None, loops=(), sensor=SENSOR):
    """A scene with tiny dummy scans, exact odometry edges and loop edges (i, j) from the poses."""
    scans = [Scan(RNG.uniform(-5, 5, (10, 3)).astype(np.float32)) for _ in poses]
    edges = odometry_edges(poses) + [Edge(i, j, relative(poses[i], poses[j]), "loop") for i, j in loops]
    return Scene(scans, poses, edges, sensor, timestamps=None if times is None else np.asarray(times, float))


def drive(n=30, speed=10.0, yaw_rate=0.0, times=None):
    """Poses of a constant body twist (a straight line or a circle arc) at the given times (10 Hz default)."""
    t = np.arange(n) * 0.1 if times is None else np.asarray(times, float)
    xi = np.array([0, 0, yaw_rate, speed, 0, 0])
    return np.stack([se3_exp(xi * tk) for tk in t]), t


def slide(scene, k, d=(8.0, 0.0, 0.0)):
    """Edge k's T with an extra translation d in the source frame (a slide along the road)."""
    scene.edges[k].T = scene.edges[k].T @ make_T(t=np.asarray(d))


def implausible(ev):
    return [k for k, e in enumerate(ev) if e is not None and e.implausible]


def test_se3_log_inverts_exp():
    for _ in range(20):
        T = from_xyz_rpy(*RNG.uniform(-5, 5, 3), *RNG.uniform(-1, 1, 3))
        assert np.allclose(se3_exp(se3_log(T)), T, atol=1e-12)
    assert np.allclose(se3_log(np.eye(4)), 0)
    Ts = np.stack([from_xyz_rpy(*RNG.uniform(-5, 5, 3), *RNG.uniform(-1, 1, 3)) for _ in range(6)] + [np.eye(4)])
    logs = se3_log(Ts.reshape(7, 1, 4, 4))  # a batch: each as it is alone
    assert logs.shape == (7, 1, 6) and np.allclose(logs[:, 0], [se3_log(T) for T in Ts], rtol=0, atol=1e-15)
    xi = np.r_[0.0, 0.0, np.pi / 2, 1.0, 0.0, 0.0]  # a quarter turn about z moving forward 1: an arc of radius 2/pi
    assert np.allclose(se3_exp(xi)[:3, 3], [2 / np.pi, 2 / np.pi, 0], atol=1e-12)


def test_straight_drive_is_plausible():
    poses, t = drive()
    ev = kinematic_evidence(scene_of(poses, t))
    assert implausible(ev) == [] and all(e.time_source == "timestamps" for e in ev)
    assert all(e.speed == pytest.approx(10.0) and e.acceleration == pytest.approx(0, abs=1e-9) for e in ev)
    assert all(e.yaw_rate == pytest.approx(0, abs=1e-12) and e.ratio == pytest.approx(10 / 50.5) for e in ev)


def test_noisy_drive_with_real_acceleration_is_plausible():
    t = np.arange(40) * 0.1
    x = 5 * t + 0.5 * 4.0 * t**2  # 4 m/s^2 from 5 m/s
    poses = np.stack([make_T(t=[xk, 0, 0]) for xk in x])
    scene = scene_of(poses, t)
    for e in scene.edges:  # ~1 cm registration noise per axis
        e.T = e.T @ from_xyz_rpy(*RNG.normal(0, 0.01, 3), *RNG.normal(0, 0.001, 3))
    ev = kinematic_evidence(scene)
    assert implausible(ev) == [] and max(e.ratio for e in ev) < 0.8


def test_one_slide_is_implausible_and_its_neighbours_are_not():
    poses, t = drive()
    scene = scene_of(poses, t)
    slide(scene, 12)
    ev = kinematic_evidence(scene)
    assert implausible(ev) == [12]
    assert ev[12].speed == pytest.approx(90.0) and ev[12].acceleration == pytest.approx(800.0)
    assert ev[11].acceleration == pytest.approx(0, abs=1e-9) and ev[13].acceleration == pytest.approx(0, abs=1e-9)


def test_a_weak_slide_is_caught_at_10_hz_but_not_between_keyframes_half_a_second_apart():
    poses, t = drive()
    scene = scene_of(poses, t)
    slide(scene, 12, (0.3, 0, 0))  # a bad class-3 edge: 3 m/s change in 0.1 s
    assert implausible(kinematic_evidence(scene)) == [12]
    scene.timestamps = t * 5  # 2 m/s, 0.3 m in 0.5 s is a car's 1.2 m/s^2
    assert implausible(kinematic_evidence(scene)) == []


@pytest.mark.parametrize("second", [(8.0, 0, 0), (-8.0, 0, 0), (0, 3.0, 0)])
def test_two_consecutive_bad_edges_are_both_caught(second):
    poses, t = drive()
    scene = scene_of(poses, t)
    slide(scene, 12)
    slide(scene, 13, second)
    assert implausible(kinematic_evidence(scene)) == [12, 13]


def test_rate_fallback_when_there_are_no_timestamps():
    poses, t = drive()
    with_times = kinematic_evidence(scene_of(poses, t * 2))  # timestamps win over the 10 Hz rate
    fallback = kinematic_evidence(scene_of(poses, None))
    assert all(e.time_source == "rate" and e.dt == pytest.approx(0.1) for e in fallback)
    assert all(a.speed == pytest.approx(2 * b.speed) for a, b in zip(fallback, with_times))
    with pytest.raises(FactError, match="rate_hz must be positive"):  # a sensor always has a rate to fall back on
        replace(SENSOR, rate_hz=0.0)


def test_loops_and_edges_without_time_get_none():
    poses, t = drive(n=10)
    t[5] = t[4]  # a repeated timestamp: edge (4, 5) has no usable dt
    scene = scene_of(poses, t, loops=[(0, 9)])
    ev = kinematic_evidence(scene)
    assert ev[4] is None and ev[-1] is None and ev[3] is not None
    assert motion_model_guess(scene, len(scene.edges) - 1) is None


def test_motion_model_guess_across_a_run_of_three_excluded_edges():
    poses, t = drive()
    scene = scene_of(poses, t)
    for k in (11, 12, 13):
        slide(scene, k, RNG.normal(0, 3, 3))
    for k in (11, 12, 13):
        guess = motion_model_guess(scene, k, exclude={11, 12, 13})
        assert np.allclose(guess, relative(poses[k], poses[k + 1]), atol=1e-6)
    assert np.allclose(motion_model_guess(scene, 28), relative(poses[28], poses[29]), atol=1e-6)  # one side
    assert motion_model_guess(scene, 0, exclude=set(range(29))) is None
    with pytest.raises(FactError):
        motion_model_guess(scene, 99)


def test_motion_model_guess_scales_with_the_time_gaps_and_follows_a_reversed_edge():
    poses, t = drive(speed=8.0, times=np.cumsum(RNG.uniform(0.05, 0.2, 30)))
    scene = scene_of(poses, t)
    scene.edges[7] = Edge(8, 7, relative(poses[8], poses[7]))  # target after source
    for k in (6, 7, 8):
        e = scene.edges[k]
        guess = motion_model_guess(scene, k, exclude={6, 7, 8})
        assert np.allclose(guess, relative(poses[e.target], poses[e.source]), atol=1e-6)
    assert implausible(kinematic_evidence(scene)) == []


def test_curved_drive_at_constant_yaw_rate_is_plausible_and_guessed():
    times = np.arange(40) * 0.1 + RNG.uniform(-0.02, 0.02, 40)  # jittered 10 Hz
    poses, t = drive(n=40, speed=12.0, yaw_rate=0.4, times=times)  # 4.8 m/s^2 lateral
    scene = scene_of(poses, t)
    ev = kinematic_evidence(scene)
    assert implausible(ev) == []
    assert all(e.yaw_rate == pytest.approx(0.4) and e.lateral_acceleration == pytest.approx(4.8, rel=1e-3) for e in ev)
    for k in (0, 17, 38):
        assert np.allclose(motion_model_guess(scene, k, {k - 1, k + 1}), relative(poses[k], poses[k + 1]), atol=1e-6)
    scene.edges[20].T = scene.edges[20].T @ from_xyz_rpy(0, 0, 0, 0, 0, 0.5)  # a 0.5 rad jerk of heading
    ev = kinematic_evidence(scene)
    assert implausible(ev) == [20] and ev[20].yaw_rate > VehicleLimits().max_yaw_rate


def accelerating(n=30, dt=0.1, s=lambda t: 10 * t + 0.5 * t**2, v=lambda t: 10 + t):
    """A straight drive along x with distance s(t) and speed v(t) = s'(t): poses, times and true speeds."""
    t = np.arange(n) * dt
    return np.stack([make_T(t=np.array([s(tk), 0.0, 0.0])) for tk in t]), t, v(t)


def test_measured_speeds_catch_a_slide_between_keyframes_that_the_neighbours_cannot():
    poses, t, v = accelerating(dt=0.5)  # keyframes half a second apart, 1 m/s^2
    scene = scene_of(poses, t)
    slide(scene, 12, (0.5, 0, 0))  # 1 m/s off over 0.5 s: 2 m/s^2 against the neighbours, within the limits
    slide(scene, 3, (0.22, 0, 0))  # beyond the noise at 12 m/s, under the bar: not flagged, no longer confirmed
    assert implausible(kinematic_evidence(scene)) == []
    scene.speeds = v
    ev = kinematic_evidence(scene)
    assert implausible(ev) == [12] and ev[12].worst == "measured_speed"
    # noise tolerance 0.05 / 0.5 + 0.1 + 0.015 v m/s, v the trapezoid of the true speeds (exact under constant
    # acceleration); flagged against the larger of it and the 0.25 m bar over 0.5 s
    v12 = ev[12].measured_speed
    assert v12 == pytest.approx((v[12] + v[13]) / 2)
    assert ev[12].measured_ratio == pytest.approx(1.0 / (0.2 + 0.015 * v12))
    assert ev[12].ratio == pytest.approx(0.5 / max(0.25, (0.2 + 0.015 * v12) * 0.5)) and not ev[12].speed_agrees
    assert not ev[3].implausible and not ev[3].speed_agrees and ev[3].measured_ratio > 1
    assert all(
        e.speed == pytest.approx(e.measured_speed) and e.speed_agrees for k, e in enumerate(ev) if k not in (3, 12)
    )


def test_neighbours_past_a_run_of_flagged_edges_are_no_reference():
    poses, t, v = accelerating(n=30, dt=0.4, s=lambda t: 5 * t + t**2, v=lambda t: 5 + 2 * t)  # 2 m/s^2
    scene = scene_of(poses, t)
    run = set(range(10, 18))  # flagged edges: the nearest trusted ones before lie 3.6 s back, 7 m/s slower
    ev = kinematic_evidence(scene, exclude=run)
    # the after side alone: its median edge is two steps on, twice the true 2 m/s^2 (the documented one-sided case)
    assert not ev[18].implausible and ev[18].acceleration == pytest.approx(1.6 / 0.4)


def test_noisy_measured_speeds_raise_no_false_alarm():
    poses, t, v = accelerating(n=200)
    scene = scene_of(poses, t)
    rng = np.random.default_rng(1)
    scene.speeds = np.maximum(v * 1.04 + 0.05 * rng.standard_normal(len(v)), 0)  # 4 % scale error, 5 cm/s noise
    ev = kinematic_evidence(scene)
    assert implausible(ev) == [] and max(e.ratio for e in ev) < 1.0


def test_the_speeds_scale_is_calibrated_against_the_registration_ignoring_bad_edges():
    poses, t, v = accelerating(n=40)
    scene = scene_of(poses, t)
    scene.speeds = v * 0.95  # a tyre radius 5 % small
    for k in (5, 6, 7, 20):
        slide(scene, k, (1.5, 0, 0))  # a tenth of the edges off by 1.5 m: the median is not moved
    ev = kinematic_evidence(scene)
    assert implausible(ev) == [5, 6, 7, 20]
    good = [e for k, e in enumerate(ev) if k not in (5, 6, 7, 20)]
    assert all(e.measured_speed == pytest.approx(e.speed, rel=2e-3) and e.measured_ratio < 0.05 for e in good)


def test_motion_model_guess_takes_its_distance_from_the_measured_speeds():
    s, v = (lambda t: 10 * t + 4 * t**3), (lambda t: 10 + 12 * t**2)  # speeding up harder and harder
    poses, t, speeds = accelerating(s=s, v=v)
    scene = scene_of(poses, t)
    run = {20, 21, 22}
    for k in run:
        slide(scene, k, (1.0, 0, 0))

    def worst(exclude):
        return max(abs(motion_model_guess(scene, k, exclude)[0, 3] - poses[k + 1][0, 3] + poses[k][0, 3]) for k in run)

    assert worst(run) == pytest.approx(0.048, abs=1e-4)  # linear in time, the neighbours' rates miss v's curve
    scene.speeds = speeds
    assert worst(run) < 5e-3  # the trapezoid of the speeds: third-order in dt
    for k in run:  # the direction and rotation still come from the neighbours
        guess = motion_model_guess(scene, k, run)
        assert np.allclose(guess[:3, :3], np.eye(3)) and np.allclose(guess[1:3, 3], 0)


def test_scene_speeds_are_checked():
    poses, t, v = accelerating(n=5)
    scene = scene_of(poses, t)
    for bad, msg in ((v[:4], "4 speeds for 5 scans"), (np.r_[v[:4], -1.0], "scan 4"), (np.r_[np.nan, v[1:]], "scan 0")):
        scene.speeds = bad
        with pytest.raises(FactError, match=msg):
            scene.validate()


def test_vehicle_limits_from_config():
    limits = VehicleLimits.from_dict({"max_speed": 20})
    assert limits.max_speed == 20.0 and limits.max_acceleration == VehicleLimits().max_acceleration
    poses, t = drive(speed=25.0)
    ev = kinematic_evidence(scene_of(poses, t), limits)
    assert all(e.implausible and e.worst == "speed" for e in ev)
    for bad in ({"max_sped": 20}, {"max_speed": -1}):
        with pytest.raises(FactError):
            VehicleLimits.from_dict(bad)


LAP = 20  # scans per lap of a circle, radius 10 m


def laps(loops):
    """Three laps of a circle (60 scans), exact odometry, loops (i, i + LAP) for the given i."""
    poses, t = drive(n=3 * LAP, speed=2 * np.pi * 10 / (LAP * 0.1), yaw_rate=2 * np.pi / (LAP * 0.1))
    return scene_of(poses, t, loops=[(i, i + LAP) for i in loops])


def suspects(ev):
    return [k for k, e in enumerate(ev) if e is not None and e.suspect]


def test_exact_loop_graph_has_zero_cycle_residuals():
    scene = laps(range(40))
    cycles = loop_cycles(scene)
    assert len(cycles) == 40 and all(c.consistent and len(c.path) == LAP for c in cycles)
    assert max(c.residual_m for c in cycles) < 1e-9 and max(c.residual_rad for c in cycles) < 1e-9
    assert cycles[0].length == pytest.approx(LAP * 20 * np.sin(np.pi / LAP))  # 20 chords of the 10 m circle
    ev = cycle_evidence(scene)
    assert suspects(ev) == [] and all(e is not None and e.inconsistent == 0 for e in ev)


def test_a_wrong_odometry_edge_is_localised_by_staggered_loops():
    scene = laps(range(40))
    slide(scene, 30, (0, 1.0, 0))  # 1 m sideways
    ev = cycle_evidence(scene)
    assert suspects(ev) == [30] and ev[30].tied == 1
    assert ev[30].cycles == ev[30].inconsistent == LAP and ev[30].min_residual_m == pytest.approx(1.0)
    assert ev[29].inconsistent > 0 and ev[29].min_residual_m < 1e-9  # on a consistent cycle: cleared
    loop = [k for k, e in enumerate(scene.edges) if e.key == (15, 35)][0]
    assert ev[loop].residual_m == pytest.approx(1.0) and ev[loop].share == 1.0 and not ev[loop].suspect


def test_sparse_loops_leave_the_wrong_edge_among_its_cycle():
    scene = laps([0, 20])
    slide(scene, 30, (0, 1.0, 0))
    ev = cycle_evidence(scene)
    cycle = set(range(20, 40)) | {len(scene.edges) - 1}  # odometry 20..39 and loop (20, 40)
    assert set(suspects(ev)) == cycle and ev[30].tied == 21
    assert all(ev[k] is None for k in range(40, 59))  # odometry on no cycle


def test_a_wrong_loop_edge_is_picked_out_when_other_loops_cover_its_odometry():
    scene = laps(range(0, 40, 2))
    loop = [k for k, e in enumerate(scene.edges) if e.key == (10, 30)][0]
    scene.edges[loop].T = scene.edges[loop].T @ from_xyz_rpy(1.0, 0, 0, 0, 0, 0.02)
    ev = cycle_evidence(scene)
    assert suspects(ev) == [loop] and ev[loop].residual_m > 0.9 and ev[loop].tied == 1
    assert [c.loop for c in loop_cycles(scene) if not c.consistent] == [loop]


def test_cycles_from_given_poses_and_a_reversed_loop():
    scene = laps(range(0, 40, 5))
    scene.edges.append(Edge(37, 17, relative(scene.poses[37], scene.poses[17]), "loop"))  # target after source
    slide(scene, 30, (0.5, 0, 0))
    default = loop_cycles(scene)
    given = loop_cycles(scene, rechain(scene.poses, scene.edges))
    assert [c.residual_m for c in given] == pytest.approx([c.residual_m for c in default], abs=1e-9)
    assert default[-1].residual_m == pytest.approx(0.5) and not default[-1].consistent
    assert all(c.residual_m < 1e-9 for c in loop_cycles(scene, scene.poses))  # the scene's exact poses
    with pytest.raises(FactError):
        loop_cycles(scene, scene.poses[:5])


def test_loops_between_unlinked_parts_have_no_cycle():
    scene = laps([0])
    del scene.edges[10]  # odometry (10, 11) gone: scans 0 and 20 no longer linked
    assert loop_cycles(scene) == [] and cycle_evidence(scene) == [None] * len(scene.edges)


# ---- the map and the registration ----------------------------------------------------------------------
def test_map_disagreement_is_the_slide_against_the_true_map():
    poses, t = drive(20)
    scene = scene_of(poses, t)
    slide(scene, 7, (2.0, 0.0, 0.0))
    moved = map_disagreement(poses, scene.edges)
    assert moved[7] == pytest.approx(2.0, abs=1e-9)
    assert max(moved[:7] + moved[8:]) < 1e-9


def test_a_loop_moves_the_weakly_constrained_bad_edge_and_the_review_flags_it():
    """A corridor: odometry edge 7 has next to no information along the travel (x) and is 2 m short there;
    loops from the first scans to the last hold the true length. The solved map takes the 2 m back into edge
    7 and leaves the others: the review's "map" source flags edge 7 alone."""
    from factviz.review import Review

    poses, t = drive(20)
    scene = scene_of(poses, t, loops=[(0, 19), (1, 18), (2, 17)])
    slide(scene, 7, (-2.0, 0.0, 0.0))
    weak = np.eye(6)
    weak[3, 3] = 1e-6
    scene.edges[7] = replace(scene.edges[7], information=weak)
    review = Review(scene)
    assert review.map_moves[7] == pytest.approx(2.0, abs=0.05)
    assert max(m for k, m in enumerate(review.map_moves) if k != 7) < 0.05
    assert [k for k in range(len(review)) if "map" in review.flags(k)] == [7]


def test_registration_drift_is_the_offset_it_undoes():
    rng = np.random.default_rng(1)
    world = make_world(rng)
    P0 = from_xyz_rpy(1.0, -2.0, 1.8, 0, 0, 0.3)
    delta = from_xyz_rpy(0.6, -0.2, 0.0, 0.0, 0.0, np.deg2rad(2.0))
    source, target = make_scan(world, P0 @ delta, rng), make_scan(world, P0, rng)
    assert registration_drift(source, target, delta) < 0.02
    off = delta @ make_T(np.eye(3), [0.3, 0.0, 0.0])
    assert registration_drift(source, target, off) == pytest.approx(0.3, abs=0.02)


def _branching(scene):
    """The laps with odometry (19, 20) replaced by (0, 20): still a tree, no longer a chain."""
    scene.edges = [e for e in scene.edges if e.key != (19, 20)]
    scene.edges.append(Edge(0, 20, relative(scene.poses[0], scene.poses[20]) @ make_T(t=np.array([0.0, 0.2, 0])),
                            "odometry"))  # fmt: skip
    return scene


def _with_gap(scene):
    """The laps with an odometry edge stored backwards, a loop backwards in time, and (44, 45) gone: two trees."""
    scene.edges[12] = Edge(13, 12, invert(scene.edges[12].T), "odometry")
    scene.edges.append(Edge(50, 8, relative(scene.poses[50], scene.poses[8]), "loop"))
    scene.edges = [e for e in scene.edges if e.key != (44, 45)]
    return scene


@pytest.mark.parametrize("shape", [_with_gap, _branching])
def test_paths_read_from_the_odometry_forest_are_those_searched_edge_by_edge(monkeypatch, shape):
    from fact.mapping import evidence

    scene = laps(range(0, 40, 3))
    slide(scene, 30, (0.2, 1.0, 0))
    scene = shape(scene)
    paths = evidence._OdometryPaths(len(scene), scene.edges)
    assert paths.forest and paths.chain == (shape is _with_gap)
    forest = loop_cycles(scene)
    original_init = evidence._OdometryPaths.__init__

    def searched(self, n, edges):
        original_init(self, n, edges)
        self.forest = False  # every path searched breadth first, composed edge by edge

    monkeypatch.setattr(evidence._OdometryPaths, "__init__", searched)
    each = loop_cycles(scene)
    assert [(c.loop, c.path, c.consistent) for c in forest] == [(c.loop, c.path, c.consistent) for c in each]
    assert any(not c.consistent for c in each) and any(c.consistent for c in each)
    if shape is _with_gap:
        assert len(forest) < sum(e.kind == "loop" for e in scene.edges)  # the loops across the gap: none
    for a, b in zip(forest, each):
        assert a.length == pytest.approx(b.length, abs=1e-9)
        assert a.residual_m == pytest.approx(b.residual_m, abs=1e-9)
        assert a.residual_rad == pytest.approx(b.residual_rad, abs=1e-9)
