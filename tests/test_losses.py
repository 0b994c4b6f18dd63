import math

import numpy as np
import pytest
import torch

from fact.learn.losses import (
    cross_entropy_loss,
    distillation_loss,
    fact_loss,
    get_loss,
    regression_loss,
    wasserstein_loss,
    wasserstein_per_sample,
)

NEG = -math.inf  # softmax gives exact zeros for these logits


def logits_of(p):
    """Logits whose softmax is exactly the distribution p (zeros allowed)."""
    p = torch.tensor(p, dtype=torch.float64)
    return torch.where(p > 0, p.clamp_min(1e-300).log(), torch.tensor(NEG, dtype=torch.float64))


def test_w1_by_hand_half_half():
    # y = class 0, p = (0.5, 0.5, 0, 0, 0): CDF_y = (1,1,1,1,1), CDF_p = (0.5,1,1,1,1) -> 0.5.
    logits = logits_of([[0.5, 0.5, 0, 0, 0]])
    assert wasserstein_loss(logits, torch.tensor([0])).item() == pytest.approx(0.5)


def test_w1_by_hand_uniform():
    # y = class 2, p uniform: CDF_y = (0,0,1,1,1), CDF_p = (.2,.4,.6,.8,1) -> .2+.4+.4+.2+0 = 1.2.
    logits = torch.zeros(1, 5)
    assert wasserstein_loss(logits, torch.tensor([2])).item() == pytest.approx(1.2)


def test_ce_by_hand():
    logits = logits_of([[0.5, 0.5, 0, 0, 0], [0.1, 0.2, 0.3, 0.4, 0.0]])
    target = torch.tensor([0, 3])
    expected = (-math.log(0.5) - math.log(0.4)) / 2
    assert cross_entropy_loss(logits, target).item() == pytest.approx(expected)


def test_combined_is_half_ce_half_w1():
    logits = logits_of([[0.5, 0.5, 0, 0, 0], [0.1, 0.2, 0.3, 0.4, 0.0]])
    target = torch.tensor([0, 3])
    # Second sample: CDF_y = (0,0,0,1,1), CDF_p = (.1,.3,.6,1,1) -> W1 = 1.0.
    ce = (-math.log(0.5) - math.log(0.4)) / 2
    w1 = (0.5 + 1.0) / 2
    assert fact_loss(logits, target).item() == pytest.approx(0.5 * ce + 0.5 * w1)
    assert fact_loss(logits, target, ce_weight=1.0).item() == pytest.approx(ce)


def test_w1_zero_when_perfect_and_ordinal_in_the_miss():
    target = torch.tensor([0])
    per_k = []
    for k in range(5):
        one_hot = [0.0] * 5
        one_hot[k] = 1.0
        per_k.append(wasserstein_loss(logits_of([one_hot]), target).item())
    assert per_k == pytest.approx([0.0, 1.0, 2.0, 3.0, 4.0])
    # Cross-entropy alone cannot tell near from far misses; W1 can.
    near, far = logits_of([[0.5, 0.5, 0, 0, 0]]), logits_of([[0.5, 0, 0, 0, 0.5]])
    assert cross_entropy_loss(near, target).item() == pytest.approx(cross_entropy_loss(far, target).item())
    assert wasserstein_loss(near, target) < wasserstein_loss(far, target)


def test_class_weighted_mean():
    logits = torch.zeros(2, 5)
    target = torch.tensor([0, 2])
    w = torch.tensor([1.0, 1.0, 3.0, 1.0, 1.0])
    per = wasserstein_per_sample(logits, target)  # (0.2+0.4+0.6+0.8, 1.2) = (2.0, 1.2)
    assert per.tolist() == pytest.approx([2.0, 1.2])
    assert wasserstein_loss(logits, target, w).item() == pytest.approx((2.0 + 3 * 1.2) / 4)


def test_regression_mse_by_hand():
    assert regression_loss(torch.tensor([0.1, 0.3]), torch.tensor([0.0, 0.5])).item() == pytest.approx(0.025)
    # targets above the cap count as the cap: a 7 m error predicted at 1 m costs nothing, at 0.6 m 0.16
    assert regression_loss(torch.tensor([1.0, 0.6]), torch.tensor([7.0, 3.0])).item() == pytest.approx(0.08)


def test_get_loss_on_batches_and_gradient():
    logits = torch.randn(4, 5, requires_grad=True)
    batch = {"label": torch.tensor([0, 1, 2, 4]), "eps": torch.tensor([0.01, 0.05, 0.2, 1.0])}
    loss = get_loss("classification")(logits, batch)
    loss.backward()
    assert torch.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0
    pred = torch.tensor([0.02, 0.05, 0.1, 0.5])
    assert get_loss("regression")(pred, batch).item() == pytest.approx(((0.01**2) + 0.1**2 + 0.5**2) / 4)
    with pytest.raises(ValueError):
        get_loss("ranking")


def test_distillation_is_kl_by_hand_and_zero_at_the_teacher():
    teacher = torch.tensor([[0.5, 0.5, 0.0, 0.0, 0.0]])
    logits = torch.log(torch.tensor([[0.25, 0.25, 0.25, 0.125, 0.125]]))
    # KL = 0.5 log(0.5 / 0.25) * 2 = log 2; the teacher's zero classes add nothing
    assert distillation_loss(logits, teacher).item() == pytest.approx(np.log(2), rel=1e-6)
    z = torch.randn(3, 5)
    assert distillation_loss(z, torch.softmax(z, -1)).item() == pytest.approx(0.0, abs=1e-6)
