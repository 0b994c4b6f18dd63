"""TUM trajectory text: exact round trip and errors naming file and line."""

import numpy as np
import pytest

from fact.errors import FactError
from fact.geometry import random_perturbation
from fact.io.tum import read_tum, write_tum


def _poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = np.stack([random_perturbation(np.pi, 500.0, rng) for _ in range(n)])
    return poses


def test_round_trip_is_exact(tmp_path):
    poses = _poses(20)
    stamps = 1.6e9 + np.random.default_rng(1).uniform(0, 100, 20)
    write_tum(tmp_path / "p.txt", stamps, poses)
    t2, p2 = read_tum(tmp_path / "p.txt")
    assert np.array_equal(t2, stamps)
    np.testing.assert_allclose(p2, poses, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p2[:, :3, :3], poses[:, :3, :3], rtol=0, atol=2e-15)
    # a second trip reproduces the text exactly
    write_tum(tmp_path / "q.txt", t2, p2)
    t3, p3 = read_tum(tmp_path / "q.txt")
    np.testing.assert_allclose(p3, p2, rtol=0, atol=1e-15 * 500)


def test_comments_blank_lines_and_unnormalised_quaternion(tmp_path):
    f = tmp_path / "p.txt"
    f.write_text("# timestamp tx ty tz qx qy qz qw\n\n1.0 1 2 3 0 0 0 2\n2.5 0 0 0 0 0 1 1\n")
    t, p = read_tum(f)
    assert t.tolist() == [1.0, 2.5]
    assert np.allclose(p[0], [[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]])
    assert np.allclose(p[1][:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]])


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n", 2, "expected 8 values"),
        ("1 0 0 0 0 0 0 1 9\n", 1, "expected 8 values"),
        ("1 0 0 x 0 0 0 1\n", 1, "numbers"),
        ("1 0 0 nan 0 0 0 1\n", 1, "finite"),
        ("# c\n1 0 0 0 0 0 0 0\n", 2, "zero length"),
    ],
)
def test_bad_lines_name_file_and_line(tmp_path, text, line, words):
    f = tmp_path / "bad.txt"
    f.write_text(text)
    with pytest.raises(FactError, match=words) as err:
        read_tum(f)
    assert f"{f}:{line}:" in str(err.value)


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(FactError, match="not found"):
        read_tum(tmp_path / "nope.txt")
    (tmp_path / "e.txt").write_text("# nothing\n")
    with pytest.raises(FactError, match="no poses"):
        read_tum(tmp_path / "e.txt")
