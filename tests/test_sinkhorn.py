import numpy as np
import pytest
import torch
from geomloss import SamplesLoss
from geomloss._legacy.sinkhorn_divergence import epsilon_schedule as geomloss_schedule

from fact.features.reference import torch_threads
from fact.features.sinkhorn import epsilon_schedule, sinkhorn_divergences


def segments(sets):
    counts = np.array([len(s) for s in sets])
    flat = np.concatenate([np.asarray(s, np.float64).reshape(-1, 3) for s in sets])
    return flat, counts


def geomloss_values(xs, ys, dtype=torch.float64):
    loss = SamplesLoss("sinkhorn", p=2, blur=0.05, debias=True, backend="tensorized")
    with torch_threads(1):  # many tiny ops: fast and steady on a shared machine
        return np.array(
            [loss(torch.tensor(x, dtype=dtype), torch.tensor(y, dtype=dtype)).item() for x, y in zip(xs, ys)]
        )


@pytest.mark.parametrize("diameter", [1e-3, 0.05, 0.07, 1.0, 3.3, 26.0])
def test_epsilon_schedule_is_geomloss(diameter):
    assert epsilon_schedule(diameter, 0.05, 0.5) == pytest.approx(geomloss_schedule(2, diameter, 0.05, 0.5), rel=1e-12)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_matches_geomloss_on_random_sets(dtype):
    rng = np.random.default_rng(0)
    xs, ys = [], []
    for k in range(24):
        scale = [0.01, 0.3, 1.0, 4.0][k % 4]  # diameters below blur up to many blurs: schedules of all lengths
        xs.append(rng.normal(size=(rng.integers(1, 40), 3)) * scale)
        ys.append(rng.normal(size=(rng.integers(1, 40), 3)) * scale + rng.normal(size=3) * 0.3 * scale)
    ours = sinkhorn_divergences(*segments(xs), *segments(ys), dtype=dtype)
    ref = geomloss_values(xs, ys, getattr(torch, np.dtype(dtype).name))
    np.testing.assert_allclose(ours, ref, rtol=1e-3, atol=1e-9)
    if dtype == np.float64:
        np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-12)


def test_empty_sides_get_the_constant_and_do_not_disturb_the_others():
    rng = np.random.default_rng(1)
    xs = [rng.normal(size=(5, 3)), rng.normal(size=(7, 3)) + 9.0, np.zeros((0, 3)), rng.normal(size=(4, 3))]
    ys = [rng.normal(size=(6, 3)), np.zeros((0, 3)), rng.normal(size=(3, 3)), rng.normal(size=(8, 3))]
    ours = sinkhorn_divergences(*segments(xs), *segments(ys), dtype=np.float64, empty_value=-1.0)
    assert ours[1] == -1.0 and ours[2] == -1.0
    ref = geomloss_values([xs[0], xs[3]], [ys[0], ys[3]])
    np.testing.assert_allclose(ours[[0, 3]], ref, rtol=1e-9)


def test_batch_result_does_not_depend_on_batch_mates():
    rng = np.random.default_rng(2)
    xs = [rng.normal(size=(n, 3)) for n in (3, 30, 12, 60)]
    ys = [rng.normal(size=(n, 3)) + 0.2 for n in (50, 4, 12, 9)]
    together = sinkhorn_divergences(*segments(xs), *segments(ys))
    alone = [sinkhorn_divergences(*segments([x]), *segments([y]))[0] for x, y in zip(xs, ys)]
    np.testing.assert_allclose(together, alone, rtol=1e-6)


def test_identical_clouds_give_zero():
    x = np.random.default_rng(3).uniform(-1, 1, size=(200, 3))
    assert abs(sinkhorn_divergences(x, [200], x, [200])[0]) < 1e-6


@pytest.mark.parametrize("t", [[0.3, 0.0, 0.0], [0.1, -0.2, 0.05], [1.0, 1.0, 0.0]])
def test_translation_gives_half_squared_shift(t):
    # With cost |x-y|^2/2 a translation adds the separable term <x - y, t>, constant on couplings:
    # the debiased divergence of a cloud and its translate is |t|^2 / 2 for every blur.
    x = np.random.default_rng(4).uniform(-1, 1, size=(150, 3))
    t = np.array(t)
    s = sinkhorn_divergences(x, [150], x + t, [150], dtype=np.float64)[0]
    assert s == pytest.approx(0.5 * t @ t, rel=1e-3)


def test_single_points():
    x, y = np.zeros((1, 3)), np.array([[0.0, 0.0, 2.0]])
    assert sinkhorn_divergences(x, [1], y, [1], dtype=np.float64)[0] == pytest.approx(2.0, rel=1e-9)
    assert sinkhorn_divergences(x, [1], x, [1])[0] == pytest.approx(0.0, abs=1e-9)  # zero diameter


@pytest.mark.parametrize("dtype, rtol", [(np.float64, 1e-14), (np.float32, 3e-7)])
def test_the_vectorised_exp_matches_numpys_down_to_its_floor(dtype, rtol):
    from fact.features.sinkhorn import _FORMATS, EXP_FLOOR, _constants, _exp_terms

    c, bias, mant = _constants(dtype)
    t = np.concatenate([np.linspace(-90.0, 0.0, 200_001), [0.0, -1e-30, -0.5 * np.log(2), EXP_FLOOR]]).astype(dtype)
    z, kf = t.copy(), np.empty_like(t)
    _exp_terms(z, kf, kf.view(_FORMATS[np.dtype(dtype)][0]), c, bias, mant, len(t))
    want = np.exp(np.maximum(t, EXP_FLOOR).astype(np.float64))  # below the floor: e^-80
    np.testing.assert_allclose((z * kf).astype(np.float64), want, rtol=rtol, atol=0)
