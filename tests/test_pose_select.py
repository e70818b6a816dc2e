"""Reliability selection (paper eq. selection)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from leader.errors import PoseError
from leader.pose import select_reliable, selection_size, top_k_by_reliability


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 2000))
def test_selection_semantics(seed: int, n: int) -> None:
    u = np.random.default_rng(seed).normal(size=n)
    idx = select_reliable(u)
    expected = max(min(50, n), int(0.5 * n))
    assert idx.dtype == np.int64 and len(idx) == expected == selection_size(n)
    assert len(np.unique(idx)) == len(idx)
    assert np.all(np.diff(u[idx]) <= 0)  # descending u
    rest = np.setdiff1d(np.arange(n), idx)
    if len(rest):
        assert u[idx].min() >= u[rest].max()  # these are the top ones


@pytest.mark.parametrize(("n", "k"), [(10, 10), (49, 49), (50, 50), (80, 50), (101, 50),
                                      (102, 51), (835, 417), (1000, 500)])
def test_selection_sizes(n: int, k: int) -> None:
    """Half, but at least 50; everything when there are fewer than 50."""
    assert len(select_reliable(np.arange(n, dtype=float))) == k


def test_ties_by_ascending_index_and_determinism() -> None:
    u = np.array([0.5, 0.9, 0.5, 0.9, 0.1, 0.5])
    np.testing.assert_array_equal(top_k_by_reliability(u, 4), [1, 3, 0, 2])
    np.testing.assert_array_equal(select_reliable(u, ratio=0.5, min_points=0), [1, 3, 0])
    u = np.random.default_rng(0).integers(0, 5, 300).astype(float)  # many ties
    np.testing.assert_array_equal(select_reliable(u), select_reliable(u.copy()))


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 500))
def test_permutation_equivariance(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    u = rng.permutation(n).astype(float)  # distinct values: no ties
    perm = rng.permutation(n)
    np.testing.assert_array_equal(np.sort(perm[select_reliable(u[perm])]),
                                  np.sort(select_reliable(u)))


def test_torch_and_errors() -> None:
    u = torch.tensor([0.1, 0.3, 0.2])
    np.testing.assert_array_equal(select_reliable(u), [1, 2, 0])
    with pytest.raises(PoseError, match="1-D"):
        select_reliable(np.ones((3, 2)))
    with pytest.raises(PoseError, match="NaN"):
        select_reliable(np.array([1.0, np.nan]))
    with pytest.raises(PoseError, match="ratio"):
        select_reliable(np.ones(3), ratio=0.0)
