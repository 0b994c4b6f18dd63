import numpy as np
import pytest

from fact.eval.metrics import confusion_png, pcr_metrics, recall_at_precision


def test_pcr_metrics_by_hand():
    true = np.array([0, 0, 1, 2, 3, 4, 4])
    pred = np.array([0, 1, 1, 4, 3, 3, 2])
    m = pcr_metrics(true, pred)
    assert m["accuracy"] == pytest.approx(3 / 7)
    assert m["within_one"] == pytest.approx(5 / 7)  # misses by 2: (2->4), (4->2)
    assert m["confusion"][2][4] == 1 and sum(map(sum, m["confusion"])) == 7
    # bad = true >= 3: indices 4, 5, 6; flagged = pred >= 3: indices 3, 4, 5 -> tp 2
    assert m["bad_recall"] == pytest.approx(2 / 3) and m["bad_precision"] == pytest.approx(2 / 3)
    # Nothing to count: None (valid JSON), not NaN.
    good = pcr_metrics(np.array([0, 1]), np.array([0, 0]))
    assert good["bad_recall"] is None and good["bad_precision"] is None and good["accuracy"] == 0.5


def test_recall_at_precision():
    pos = np.array([1, 1, 0, 1, 0, 0], bool)
    score = np.array([0.9, 0.8, 0.7, 0.6, 0.2, 0.1])
    # thresholds: top1 p=1 r=1/3; top2 p=1 r=2/3; top3 p=2/3; top4 p=3/4 r=1
    assert recall_at_precision(pos, score, 0.9) == pytest.approx(2 / 3)
    assert recall_at_precision(pos, score, 0.7) == pytest.approx(1.0)


def test_confusion_png(tmp_path):
    p = confusion_png(np.eye(5, dtype=int) * 3, tmp_path / "c.png", "t")
    assert p.stat().st_size > 500
