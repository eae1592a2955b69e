import numpy as np
import pytest

import hqp_hybrid.surfaces as s


def numeric_gradient(surface, x, h=1e-6):
    return np.array(
        [(surface.phi(x + h * e) - surface.phi(x - h * e)) / (2 * h) for e in np.eye(3)]
    )


SURFACES = [
    s.Plane(point=(0.5, 0.0, 0.1), normal=(0, 0, 2)),
    s.Plane(point=(0.0, 0.3, 0.0), normal=(0.2, -1, 0.4)),
    s.Sphere(center=(0.5, 0.0, 0.0), radius=0.2),
    s.Cylinder(point=(0.5, 0.0, 0.0), axis=(0, 1, 0), radius=0.1),
    s.Implicit(lambda x: x[2] - 0.1 * x[0] ** 2, lambda x: np.array([-0.2 * x[0], 0, 1])),
]


@pytest.mark.parametrize("surface", SURFACES, ids=lambda x: type(x).__name__)
def test_normal_is_unit_gradient(surface):
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = rng.uniform(-1, 1, 3)
        grad = numeric_gradient(surface, x)
        nu = surface.normal(x)
        assert np.isclose(np.linalg.norm(nu), 1.0)
        assert np.allclose(nu, grad / np.linalg.norm(grad), atol=1e-6)
        t = surface.tangent_basis(x)
        assert np.allclose(t.T @ t, np.eye(2), atol=1e-12)
        assert np.allclose(t.T @ nu, 0, atol=1e-12)
        assert np.allclose(np.cross(t[:, 0], t[:, 1]), nu, atol=1e-12)


@pytest.mark.parametrize("surface", SURFACES[:4], ids=lambda x: type(x).__name__)
def test_signed_distance_and_projection(surface):
    rng = np.random.default_rng(2)
    for _ in range(20):
        x = rng.uniform(-1, 1, 3)
        p = surface.project(x)
        assert abs(surface.phi(p)) < 1e-12
        # a signed distance: |φ(x)| is the distance to the projection, along the normal
        assert np.isclose(abs(surface.phi(x)), np.linalg.norm(x - p), atol=1e-9)
        d = 0.03
        assert np.isclose(surface.offset(d).phi(x), surface.phi(x) - d)


def test_sign_convention_free_space_positive():
    table = s.Plane(point=(0, 0, 0.1), normal=(0, 0, 1))
    assert table.phi(np.array([0, 0, 0.3])) > 0
    ball = s.Sphere(center=(0, 0, 0), radius=0.2)
    assert ball.phi(np.array([0, 0, 0.5])) > 0 and ball.phi(np.zeros(3) + 0.01) < 0
    assert np.allclose(ball.normal(np.array([0, 0, 0.5])), [0, 0, 1])


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: s.Plane(point=(0, 0, 0), normal=(0, 0, 0)), "normal must be non-zero"),
        (lambda: s.Plane(point=(0, 0, 0), normal=(0, np.nan, 1)), "normal must be finite"),
        (lambda: s.Plane(point=(0, 0), normal=(0, 0, 1)), r"point must have shape \(3,\)"),
        (lambda: s.Sphere(center=(0, 0, 0), radius=-1), "radius must be a positive"),
        (lambda: s.Sphere(center=(0, 0, 0), radius=np.nan), "radius must be a positive"),
        (lambda: s.Cylinder(point=(0, 0, 0), axis=(0, 0, 0), radius=1), "axis must be non-zero"),
        (lambda: s.Implicit(3.0, lambda x: x), "phi must be a callable"),
    ],
)
def test_bad_construction_names_the_argument(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_implicit_guards_its_callables():
    bad = s.Implicit(lambda x: float("nan"), lambda x: np.zeros(2))
    with pytest.raises(ValueError, match="non-finite"):
        bad.phi(np.zeros(3))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        bad.gradient(np.zeros(3))
    flat = s.Implicit(lambda x: 0.0, lambda x: np.zeros(3))
    with pytest.raises(ValueError, match="normal is undefined"):
        flat.normal(np.zeros(3))
