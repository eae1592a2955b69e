import numpy as np
import pytest

from hqp_hybrid.selection import padded_normal, selection_matrices, tangent_basis


@pytest.mark.parametrize("m", [3, 6])
def test_projector_identities(m):
    rng = np.random.default_rng(0)
    for _ in range(100):
        nu = rng.normal(size=3)
        nu /= np.linalg.norm(nu)
        S_p, S_f = selection_matrices(nu, m)
        eye = np.eye(m)
        assert np.allclose(S_p @ S_p, S_p, atol=1e-14)
        assert np.allclose(S_f @ S_f, S_f, atol=1e-14)
        assert np.allclose(S_p @ S_f, 0, atol=1e-14)
        assert np.allclose(S_p + S_f, eye, atol=1e-14)
        assert np.allclose(S_f @ padded_normal(nu, m), padded_normal(nu, m))
        assert np.linalg.matrix_rank(S_p) == m - 1
        T = tangent_basis(nu, m)
        assert T.shape == (m, m - 1)
        assert np.allclose(T.T @ T, np.eye(m - 1), atol=1e-14)
        assert np.allclose(T @ T.T, S_p, atol=1e-14)
        if m == 6:  # rotation rows always belong to the motion subspace
            assert np.allclose(S_p[3:, 3:], np.eye(3))


@pytest.mark.parametrize("m", [3, 6])
def test_free_mode_selects_everything(m):
    S_p, S_f = selection_matrices(None, m)
    assert np.array_equal(S_p, np.eye(m))
    assert not S_f.any()
    assert np.array_equal(tangent_basis(None, m), np.eye(m))


def test_bad_task_dimension():
    with pytest.raises(ValueError, match="m must be 3 or 6"):
        padded_normal(np.array([0, 0, 1.0]), 4)
