"""VL (eq. 4) and the two-finger closed form (eqs. 7-8) against the paper; the registry."""

import numpy as np
import pytest

from ifdt_cli.errors import MethodError
from ifdt_cli.grasp import grasp_matrix, null_space_basis
from ifdt_cli.methods import METHODS, decompose
from reference import PAPER_POSITIONS, paper_forces


def test_vl_paper_numbers():
    # Paper section III, eps = 0, two decimals as printed.
    result = decompose(paper_forces(0.0), PAPER_POSITIONS, "vl")
    np.testing.assert_allclose(result.manipulating[0], [[0.67, 0], [0.17, 0.29], [0.17, -0.29]], atol=5e-3)
    np.testing.assert_allclose(result.compensating[0], [[0.33, 2], [-0.17, -1.29], [-0.17, -0.71]], atol=5e-3)
    # contact 2 carries virtual forces: |f_m2|^2 + |f_c2|^2 > |f_2|^2
    assert result.bound_violation[0] > 0.1


def test_vl_cf_in_null_space_and_mf_minimal():
    rng = np.random.default_rng(0)
    positions = rng.normal(size=(4, 3))
    forces = rng.normal(size=(10, 4, 3))
    result = decompose(forces, positions, "vl")
    w = grasp_matrix(positions)
    assert np.abs(result.compensating.reshape(10, -1) @ w.T).max() < 1e-10
    # f_m is orthogonal to the null space: the minimum-norm split
    assert np.abs(result.manipulating.reshape(10, -1) @ null_space_basis(positions)).max() < 1e-10


def test_two_finger_table_one():
    positions = np.array([[0.0, 0.0], [1.0, 0.0]])
    squeeze = decompose(np.array([[2.0, 1.0], [-1.0, 3.0]]), positions, "two-finger")
    np.testing.assert_allclose(squeeze.compensating[0], [[1, 0], [-1, 0]])
    stretch = decompose(np.array([[-0.5, 0.0], [2.0, 0.0]]), positions, "two-finger")
    np.testing.assert_allclose(stretch.compensating[0], [[-0.5, 0], [0.5, 0]])
    same_way = decompose(np.array([[1.0, 0.0], [1.0, 0.0]]), positions, "two-finger")
    np.testing.assert_allclose(same_way.compensating[0], 0)


def test_registry_and_errors():
    assert {"ifdt", "vl", "two-finger"} <= set(METHODS)
    with pytest.raises(MethodError, match="unknown method 'nope'.*ifdt"):
        decompose(paper_forces(0.0), PAPER_POSITIONS, "nope")
    with pytest.raises(MethodError, match="exactly 2 contacts"):
        decompose(paper_forces(0.0), PAPER_POSITIONS, "two-finger")
    with pytest.raises(MethodError, match="no option"):
        decompose(paper_forces(0.0), PAPER_POSITIONS, "vl", solver="x")


def test_missing_samples_keep_rows():
    forces = np.stack([paper_forces(0.0), np.full((3, 2), np.nan), paper_forces(0.1)])
    result = decompose(forces, PAPER_POSITIONS, "ifdt")
    assert list(result.status) == ["ok", "missing", "ok"]
    assert np.all(np.isnan(result.compensating[1]))
