"""FACT's training losses: 0.5 cross-entropy + 0.5 1-D Wasserstein (paper eq. 5), and the regression MSE."""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F

from fact.learn.distributed import global_normaliser


def weighted_mean(per_sample: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """The batch mean sum(w l) / sum(w) (w = 1 without weights); in a distributed run the denominator is the
    global batch's (fact.learn.distributed.global_normaliser)."""
    if weights is None:
        return per_sample.sum() / global_normaliser(per_sample.new_tensor(float(per_sample.numel())))
    return (weights * per_sample).sum() / global_normaliser(weights.sum())


def _mean(per_sample: torch.Tensor, target: torch.Tensor, class_weights: torch.Tensor | None) -> torch.Tensor:
    """Batch mean, or the class-weighted mean sum(w_y l) / sum(w_y)."""
    return weighted_mean(per_sample, None if class_weights is None else class_weights.to(per_sample)[target])


def wasserstein_per_sample(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """sum_k |CDF_y(k) - CDF_p(k)| for each sample, with p = softmax(logits) and y one-hot."""
    p_cdf = F.softmax(logits, dim=-1).cumsum(dim=-1)
    y_cdf = F.one_hot(target, logits.shape[-1]).to(p_cdf).cumsum(dim=-1)
    return (y_cdf - p_cdf).abs().sum(dim=-1)


def wasserstein_loss(
    logits: torch.Tensor, target: torch.Tensor, class_weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Discrete 1-D Wasserstein loss W1 between one-hot targets and softmax predictions, batch mean."""
    return _mean(wasserstein_per_sample(logits, target), target, class_weights)


def cross_entropy_loss(
    logits: torch.Tensor, target: torch.Tensor, class_weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Cross-entropy -log p_y, batch mean (class-weighted mean when weights are given)."""
    return _mean(F.cross_entropy(logits, target, reduction="none"), target, class_weights)


def fact_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    class_weights: torch.Tensor | None = None,
    ce_weight: float = 0.5,
) -> torch.Tensor:
    """The paper's loss ce_weight * CE + (1 - ce_weight) * W1 (0.5 / 0.5)."""
    per = ce_weight * F.cross_entropy(logits, target, reduction="none")
    per = per + (1.0 - ce_weight) * wasserstein_per_sample(logits, target)
    return _mean(per, target, class_weights)


def distillation_loss(logits: torch.Tensor, teacher_probs: torch.Tensor) -> torch.Tensor:
    """KL(teacher || student) per sample, batch mean: keeps a fine-tuned network near its teacher's calls."""
    logp = F.log_softmax(logits, dim=-1)
    return weighted_mean(F.kl_div(logp, teacher_probs.to(logp), reduction="none").sum(dim=-1))


# The regression head's target is epsilon capped here: every epsilon above I4's lower bound (0.5 m) is one class,
# and uncapped targets of metres (perturbations reach 10 m) would swamp the squared error of the centimetre classes.
REGRESSION_CAP_M = 1.0


def regression_loss(pred_eps: torch.Tensor, eps: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared error between the regression head's epsilon (after softplus) and the true epsilon, capped at
    REGRESSION_CAP_M (the paper's regression variant, its targets bounded)."""
    target = eps.to(pred_eps).clamp(max=REGRESSION_CAP_M)
    return weighted_mean((pred_eps - target) ** 2, weights)


def get_loss(head: str, class_weights: torch.Tensor | None = None) -> Callable[[torch.Tensor, dict], torch.Tensor]:
    """Loss of a batch dict (with 'label' and 'eps') given the network output, for a head type."""
    if head == "classification":
        return lambda out, batch: fact_loss(out, batch["label"], class_weights)
    if head == "regression":

        def reg(out: torch.Tensor, batch: dict) -> torch.Tensor:
            w = None if class_weights is None else class_weights.to(out)[batch["label"]]
            return regression_loss(out, batch["eps"], w)

        return reg
    raise ValueError(f"unknown head {head!r}")
