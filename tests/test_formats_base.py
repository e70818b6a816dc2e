"""The checks every format shares (``leader.data.formats.base``), each at its bound.

The format tests reach these through the readers and writers; mutation testing (tests/README.md,
round five) found their bounds unpinned: the tolerance of a pose's last row, the uint8 range,
fractional intensities, a rotation exactly at its tolerance, a one-value CSV, a header line
with another field count.
"""

from __future__ import annotations

import numpy as np
import pytest

from leader.data.formats import base
from leader.errors import FormatError


@pytest.mark.parametrize("shape", [(2, 3, 4), (2, 4, 3), (4, 4), (1, 4, 4, 1)])
def test_poses_must_be_n_by_4_by_4(shape: tuple) -> None:
    with pytest.raises(FormatError, match=rf"gt\.csv: poses: expected shape \(N, 4, 4\), got "
                                          rf"shape \({', '.join(map(str, shape))}"):
        base.as_poses(np.zeros(shape), "gt.csv")


def test_the_last_row_of_a_pose_is_checked_to_1e12() -> None:
    T = np.tile(np.eye(4), (2, 1, 1))
    T[1, 3, 0] = 1e-12  # at the tolerance: kept
    np.testing.assert_array_equal(base.as_poses(T, None), T)
    for bad in (3e-12, 0.5):
        T[1, 3, 0] = bad
        with pytest.raises(FormatError, match="last row"):
            base.as_poses(T, None)
    T[1, 3, 0] = np.nan
    with pytest.raises(FormatError, match="finite values"):
        base.as_poses(T, None)


def test_uint8_values_cover_0_to_255_only() -> None:
    got = base.as_uint8([0, 255, 7], (3,), None, "intensity")
    assert got.dtype == np.uint8 and got.tolist() == [0, 255, 7]
    assert base.as_uint8(None, (2, 2), None, "intensity").tolist() == [[0, 0], [0, 0]]
    assert base.as_uint8(np.array([3.0, 250.0]), (2,), None, "i").tolist() == [3, 250]
    for bad in ([256, 0], [-1, 0]):
        with pytest.raises(FormatError, match=r"intensity: expected \(2,\) values in \[0, 255\]"):
            base.as_uint8(bad, (2,), None, "intensity")
    with pytest.raises(FormatError, match="intensity: expected integer values"):
        base.as_uint8(np.array([1.5, 2.0]), (2,), None, "intensity")
    with pytest.raises(FormatError, match="shape"):
        base.as_uint8([1, 2, 3], (2,), None, "intensity")


def test_a_rotation_exactly_at_the_tolerance_passes() -> None:
    R = np.eye(3)[None].copy()
    R[0, 0, 1] = 1e-3  # not orthonormal: its error is the tolerance below
    tol = float(base.rotation_errors(R)[0])
    assert tol > 0
    base.check_rotations(R, tol, None, "rotation")
    with pytest.raises(FormatError, match=r"rotation: expected orthonormal rotations .*row 0"):
        base.check_rotations(R, tol * 0.999, None, "rotation")
    with pytest.raises(FormatError, match="rotation"), np.errstate(invalid="ignore"):
        base.check_rotations(np.full((1, 3, 3), np.nan), 1.0, None, "rotation")  # never within


def test_project_rotations_gives_proper_rotations() -> None:
    rng = np.random.default_rng(3)
    M = rng.normal(size=(20, 3, 3))
    R = base.project_rotations(M)
    assert base.rotation_errors(R).max() < 1e-12
    assert np.all(np.linalg.det(R) > 0)  # reflections come back as rotations


def test_format_rows_needs_one_first_column_value_per_row() -> None:
    text = base.format_rows(np.array([5, 6]), np.array([[0.1, 2.0], [3.0, -0.25]]))
    assert text == "5,0.1,2.0\n6,3.0,-0.25\n"
    with pytest.raises(ValueError):
        base.format_rows(np.array([5, 6]), np.zeros((3, 2)))


def test_numeric_csv_of_one_value_and_of_none(tmp_path) -> None:
    path = tmp_path / "one.csv"
    path.write_text("7\n")
    np.testing.assert_array_equal(base.load_numeric_csv(path, ("t",), (0,)), [[7.0]])
    path.write_text("")
    empty = base.load_numeric_csv(path, ("t", "x"), (0, 1))
    assert empty.shape == (0, 2)


def test_the_header_line_may_have_another_field_count(tmp_path) -> None:
    path = tmp_path / "data.csv"
    path.write_text("a free-text header without commas\n1,2.5,3\n2,3.5,4\n")
    got = base.load_numeric_csv(path, ("t", "x", "y"), (0, 1), skiprows=1)
    np.testing.assert_array_equal(got, [[1.0, 2.5], [2.0, 3.5]])
    path.write_text("header\n1,2.5,3\n2,3.5\n")
    with pytest.raises(FormatError, match=r"data\.csv: line 3: expected 3 comma-separated fields"):
        base.load_numeric_csv(path, ("t", "x", "y"), (0, 1), skiprows=1)
