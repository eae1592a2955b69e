"""The backend layer: one interface over DAQP, ProxQP and qpsolvers, built once."""

from __future__ import annotations

import numpy as np
import pytest

from hqp_hybrid.errors import SolverNotFound
from hqp_hybrid.qp import backend_names, make_backend

BACKENDS = backend_names()  # every installed one, qpsolvers:daqp / :proxqp included


def box_qp(d: int = 3):
    """min ½‖z − c‖² s.t. −1 ≤ z ≤ 1 (unit rows) and z0 + z1 ≤ 0.5 (normalised)."""
    c = np.array([2.0, 0.2, -3.0])[:d]
    H = np.eye(d)
    g = -c
    G = np.vstack([np.eye(d), np.r_[1.0, 1.0, np.zeros(d - 2)] / np.sqrt(2.0)])
    lo = np.r_[-np.ones(d), -np.inf]
    hi = np.r_[np.ones(d), 0.5 / np.sqrt(2.0)]
    return H, g, G, lo, hi


def test_registry_lists_native_and_installed_qpsolvers_backends():
    names = backend_names()
    assert names[:2] == ("daqp", "proxqp")
    assert "qpsolvers:quadprog" in names


@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_solves_a_known_qp_with_duals_on_the_active_rows(backend):
    H, g, G, lo, hi = box_qp()
    be = make_backend(backend, n=5, m=G.shape[0], max_iter=100, eps=1e-10)  # padded n > d
    out = be.solve(H, g, G, lo, hi)
    assert out.status == "solved"
    # z0 = 1 at its bound, then z0 + z1 ≤ 0.5 → z1 = −0.5; z2 = −1 at its bound
    assert np.allclose(out.z, [1.0, -0.5, -1.0], atol=1e-8)
    assert out.duals is not None and out.duals.shape == (4,)
    assert np.all(np.abs(out.duals[[0, 2, 3]]) > 1e-6)
    assert abs(out.duals[1]) < 1e-9
    # a changed linear term through the cheap path gives the new optimum
    again = be.resolve(np.zeros(3))
    assert again.status == "solved" and np.allclose(again.z, 0.0, atol=1e-8)


@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_reports_infeasible_rows_as_failure_not_as_solved(backend):
    H, g, G, lo, hi = box_qp()
    lo = lo.copy()
    lo[3] = 5.0  # z0 + z1 ≥ 5/√2 · … with |z| ≤ 1: infeasible
    hi = hi.copy()
    hi[3] = np.inf
    out = make_backend(backend, 3, 4, max_iter=200, eps=1e-9).solve(H, g, G, lo, hi)
    assert out.status != "solved"
    # ProxQP does not detect this one and stops at its cap, returning its last iterate
    assert out.z is None or out.status == "max_iter"


def test_daqp_model_is_reused_while_the_size_is_unchanged():
    be = make_backend("daqp", 3, 4, 100, 1e-9)
    H, g, G, lo, hi = box_qp()
    be.solve(H, g, G, lo, hi)
    model = be._model
    be.solve(H, 2.0 * g, G, lo, hi)
    assert be._model is model
    be.solve(*box_qp(2))  # new size → new setup

    assert be._model is not model


def test_daqp_regularised_nearly_singular_hessian_task_value_is_exact():
    """H = aaᵀ/s + ε I: the task value a·z is exact; below DAQP's singularity tolerance
    the backend fails loudly instead of switching to DAQP's automatic proximal mode."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=6)
    scale = float(np.max(a * a))
    for eps, ok in ((1e-9, True), (1e-12, False)):
        H = np.outer(a, a) / scale + eps * np.eye(6)
        exact = a / (a @ a + eps * scale)  # a is an eigenvector of H
        out = make_backend("daqp", 6, 6, 100, 1e-9).solve(
            H, -a / scale, np.eye(6), np.full(6, -1e3), np.full(6, 1e3)
        )
        if ok:
            assert out.status == "solved"
            assert abs(a @ out.z - a @ exact) <= 1e-14
        else:
            assert out.status == "failed" and out.z is None


def test_unknown_and_missing_backends():
    with pytest.raises(ValueError, match="valid names"):
        make_backend("cplex", 2, 2, 10, 1e-9)
    with pytest.raises(SolverNotFound, match="pip install"):
        make_backend("qpsolvers:nonexistent", 2, 2, 10, 1e-9)
