"""The classical baseline: entropy gain, thresholds by an exact programme, cross-validation; known answers."""

import numpy as np
import pytest

from fact.baselines.classical import classify, cross_validated, entropy_gain, fit_thresholds
from fact.errors import FactError
from fact.features.local import FEATURE_INDEX


def test_separable_scores_are_all_classified_right():
    scores = np.array([0.1, 0.2, 1.1, 1.3, 2.0, 2.2, 3.5, 4.0, 4.1])
    labels = np.array([0, 0, 1, 1, 2, 2, 3, 4, 4])
    t = fit_thresholds(scores, labels, 5)
    assert np.allclose(t, [0.65, 1.65, 2.85, 3.75])
    assert (classify(scores, t) == labels).all()


def test_the_best_monotone_labelling_is_found():
    # one class-1 score sits among the class-0 ones: the best thresholds miss it and nothing else
    scores = np.array([0.0, 0.1, 0.2, 0.3, 1.0, 1.1])
    labels = np.array([0, 1, 0, 0, 1, 1])
    t = fit_thresholds(scores, labels, 2)
    assert (classify(scores, t) == labels).sum() == 5 and t[0] == pytest.approx(0.65)
    # classes absent at the top get an infinite threshold
    assert np.isinf(fit_thresholds(np.array([0.0, 1.0]), np.array([0, 0]), 3)).sum() >= 1


def test_cross_validation_of_a_noisy_monotone_score():
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 5, 400)
    scores = labels + rng.normal(0, 0.2, 400)  # ~1.2 % of the scores cross a class midpoint
    pred = cross_validated(scores, labels, 5, folds=2)
    assert (pred == labels).mean() > 0.95
    with pytest.raises(FactError):
        cross_validated(scores[:1], labels[:1], 5)


def test_entropy_gain_is_the_mean_joint_minus_own_entropy():
    f = np.zeros((2, 4, 8))
    f[..., FEATURE_INDEX["entropy_joint"]] = [[1, 2, 3, 4], [0, 0, 0, 0]]
    f[..., FEATURE_INDEX["entropy_own"]] = [[1, 1, 1, 1], [-1, -1, -1, -1]]
    assert np.allclose(entropy_gain(f), [1.5, 1.0]) and entropy_gain(f[0]) == pytest.approx(1.5)
