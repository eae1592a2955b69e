"""The tick's compiled checks (``cpp/kernels.cpp``) against their numpy definitions: finiteness
of the inputs, the continuity of the stream, the gravity-torque margin, the QP levels left short."""

from __future__ import annotations

import numpy as np
import pytest

from hqp_hybrid import _kernels, _validate
from hqp_hybrid.margin import gravity_margin
from hqp_hybrid.sensing import Continuity

BAD = (np.nan, np.inf, -np.inf)


@pytest.mark.parametrize("shape", [(1,), (3,), (7,), (3, 3), (6, 7)])
def test_finite_matches_numpy_on_every_entry(shape):
    rng = np.random.default_rng(1)
    a = rng.normal(size=shape) * 1e300  # large but finite: no overflow in a check
    assert _validate.finite(a)
    for index in np.ndindex(*shape):
        for bad in BAD:
            b = a.copy()
            b[index] = bad
            assert _validate.finite(b) == bool(np.isfinite(b).all()) is False


def test_finite_on_strided_views_and_several_arrays():
    a = np.arange(12.0).reshape(3, 4)
    a[1, 1] = np.nan
    assert not _validate.finite(a.T)  # not contiguous
    assert _validate.finite(a[:, ::3])  # the NaN is not in this view
    assert not _validate.finite(a[:, 1])
    assert _kernels.all_finite(np.ones(3), None, np.eye(3), None)
    assert not _kernels.all_finite(np.ones(3), None, a)
    assert _kernels.all_finite()  # nothing to check
    with pytest.raises(TypeError, match="float64"):
        _kernels.all_finite(np.ones(3, dtype=np.float32))


def _continuity_by_numpy(qs, vs, dt, tol):
    out, prev = [], None
    for q, v in zip(qs, vs, strict=True):
        out.append(prev is not None and bool(np.max(np.abs(q - prev)) <= tol))
        prev = q + v * dt
    return out


def test_continuity_matches_its_definition():
    rng = np.random.default_rng(2)
    dt, tol = 1e-3, 1e-2
    qs = [rng.normal(size=7)]
    vs = [rng.normal(size=7) for _ in range(40)]
    for i in range(39):  # steps that follow the prediction, some off by more than tol
        off = rng.choice([0.0, 0.5 * tol, 2 * tol]) * rng.choice([-1, 1])
        qs.append(qs[-1] + vs[i] * dt + off * (np.arange(7) == i % 7))
    check = Continuity(tol, dt)
    got = [check.check(q, v) for q, v in zip(qs, vs, strict=True)]
    assert got == _continuity_by_numpy(qs, vs, dt, tol)
    assert any(got) and not all(got[1:])


def test_continuity_at_the_tolerance_after_reset_and_with_nan():
    check = Continuity(0.1, 0.01)
    q, v = np.zeros(3), np.array([1.0, -2.0, 0.0])
    assert not check.check(q, v)  # the first tick
    q1 = q + v * 0.01 + np.array([0.0, 0.0, 0.1])  # exactly at the tolerance
    assert check.check(q1, v)
    q2 = q1 + v * 0.01 + np.array([0.0, 0.1000001, 0.0])
    assert not check.check(q2, v)
    check.reset()
    assert not check.check(q2 + v * 0.01, v)
    assert not check.check(np.full(3, np.nan), v)
    buffer = q2.copy()
    check.check(buffer, v)
    buffer += 5.0  # the caller's buffer reused: the prediction is the check's own copy
    assert check.check(q2 + v * 0.01, v)


def test_gravity_margin_matches_numpy():
    rng = np.random.default_rng(3)
    for _ in range(20):
        g, limits = rng.normal(scale=30, size=7), rng.uniform(5, 90, size=7)
        assert gravity_margin(g, limits) == pytest.approx(1 - np.max(np.abs(g) / limits), 1e-15)
    with pytest.raises(ValueError, match="limits"):
        gravity_margin(np.ones(7), np.ones(6))


def _short_by_numpy(levels, residuals, x_ref):
    """The definition: r > 1e-6 and r > ‖A x_ref − b‖ + 1e-6 (1 + ‖b‖)."""
    out = []
    for lv in levels:
        r = residuals[lv.name]
        tol = 1e-6 * (1.0 + np.linalg.norm(lv.b))
        if r > 1e-6 and r > tol and r > np.linalg.norm(lv.A @ x_ref - lv.b) + tol:
            out.append(lv.name)
    return tuple(out)


def test_short_levels_match_their_definition():
    """Levels of 0 to 6 rows, residuals drawn below, at and above the reference's (their sum
    with the tolerance), against the numpy definition."""
    from hqp_hybrid.qp import Level

    rng = np.random.default_rng(4)
    for trial in range(200):
        n = 9
        x_ref = rng.normal(size=n)
        levels, residuals = [], {}
        for k, rows in enumerate(rng.integers(0, 7, size=4)):
            A = rng.normal(size=(rows, n))
            b = rng.normal(size=rows) * (10.0 ** rng.integers(-8, 3))
            name = f"level{k}"
            levels.append(Level(name, A, b))
            at_ref = np.linalg.norm(A @ x_ref - b)
            tol = 1e-6 * (1.0 + np.linalg.norm(b))
            residuals[name] = float(
                rng.choice([0.0, 5e-7, at_ref, at_ref + 0.5 * tol, at_ref + 2 * tol, 3 * at_ref])
            )
        got = _kernels.short_levels(levels, residuals, x_ref)
        assert got == _short_by_numpy(levels, residuals, x_ref), trial
    # a strided A (a view) reads the same as its copy
    A = rng.normal(size=(6, 2 * n))[:, ::2]
    lv = Level("view", A, np.zeros(6))
    r = {"view": float(np.linalg.norm(A @ x_ref)) + 1e-3}
    assert _kernels.short_levels([lv], r, x_ref) == ("view",)
    assert _kernels.short_levels([Level("view", A.copy(), np.zeros(6))], r, x_ref) == ("view",)
    with pytest.raises(TypeError, match="x_ref"):
        _kernels.short_levels([lv], r, x_ref[:4].astype(np.float32))


def test_clip_is_numpys_clip_with_its_nan_rules():
    rng = np.random.default_rng(5)
    lo, hi = -rng.uniform(0.5, 2.0, size=7), rng.uniform(0.5, 2.0, size=7)
    lo[2], hi[4] = -np.inf, np.inf
    for _ in range(50):
        tau = rng.normal(scale=2.0, size=7)
        tau[rng.integers(7)] = rng.choice([np.nan, np.inf, -np.inf, 0.0])
        expected = np.minimum(np.maximum(tau, lo), hi)
        np.testing.assert_array_equal(_kernels.clip(tau, lo, hi), expected)
        assert np.array_equal(np.clip(tau, lo, hi), expected, equal_nan=True)
    tau = np.ones(7)
    out = _kernels.clip(tau, lo, hi)
    assert out is not tau and tau.tolist() == [1.0] * 7  # a new array, the input untouched
    with pytest.raises(ValueError, match="hi must have 7 entries"):
        _kernels.clip(tau, lo, hi[:3])
    with pytest.raises(TypeError, match="tau"):
        _kernels.clip(tau.astype(np.float32), lo, hi)


def test_affine_matches_the_product():
    rng = np.random.default_rng(6)
    for rows, cols in ((7, 9), (7, 8), (1, 1), (6, 13)):
        C, x, offset = rng.normal(size=(rows, cols)), rng.normal(size=cols), rng.normal(size=rows)
        np.testing.assert_allclose(
            _kernels.affine(C, x, offset), C @ x + offset, rtol=0, atol=1e-14
        )
    C = rng.normal(size=(7, 18))[:, ::2]  # a strided view
    x, offset = rng.normal(size=9), np.zeros(7)
    np.testing.assert_allclose(_kernels.affine(C, x, offset), C @ x, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="x must have 9 entries"):
        _kernels.affine(C, x[:4], offset)
    with pytest.raises(ValueError, match="offset must have 7 entries"):
        _kernels.affine(C, x, offset[:2])
