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
    bad = s.Implicit(lambda x: x[2], lambda x: np.array([0.0, 0.0, 1.0]))
    bad._phi, bad._grad = (lambda x: float("nan")), (lambda x: np.zeros(2))  # broken later
    with pytest.raises(ValueError, match="non-finite"):
        bad.phi(np.zeros(3))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        bad.gradient(np.zeros(3))
    bad._grad = lambda x: np.zeros(3)
    with pytest.raises(ValueError, match="normal is undefined"):
        bad.normal(np.zeros(3))


# --- a user's own surface: mistakes caught at construction -----------------------------------
A = 2.0  # the paraboloid z = 0.1 + A ((x − 0.5)² + y²), curvature 2A = 4 /m at its bottom


def paraboloid_phi(x):
    return x[2] - 0.1 - A * ((x[0] - 0.5) ** 2 + x[1] ** 2)


def paraboloid_grad(x):
    return np.array([-2 * A * (x[0] - 0.5), -2 * A * x[1], 1.0])


@pytest.mark.parametrize(
    "grad, match",
    [
        (lambda x: np.array([0.0, 1.0]), r"grad_phi must return shape \(3,\)"),
        (lambda x: np.zeros(3), "grad_phi is zero"),
        (lambda x: np.array([0.0, np.nan, 1.0]), "grad_phi returned"),
        (lambda x: -paraboloid_grad(x), "grad_phi does not match"),  # a sign slip
        (lambda x: np.array([-A * (x[0] - 0.5), -A * x[1], 1.0]), "grad_phi does not match"),
    ],
    ids=["shape", "zero", "nan", "sign", "factor"],
)
def test_broken_gradient_raises_at_construction_naming_grad_phi(grad, match):
    with pytest.raises(ValueError, match=match):
        s.Implicit(paraboloid_phi, grad, point=(0.55, 0.02, 0.11))


def test_broken_phi_and_unreachable_surface_are_named():
    with pytest.raises(ValueError, match="phi returned nan"):
        s.Implicit(lambda x: float("nan"), paraboloid_grad)
    with pytest.raises(ValueError, match="phi must return a number"):
        s.Implicit(lambda x: np.array([x[2], 0.0]), paraboloid_grad)
    with pytest.raises(ValueError, match="point must have shape"):
        s.Implicit(paraboloid_phi, paraboloid_grad, point=(0.5, 0.0))
    # a sphere centred on the origin: ∇φ vanishes at the default probe, the message says why
    ball_phi = lambda x: float(x @ x) - 0.04  # noqa: E731
    ball_grad = lambda x: 2.0 * np.asarray(x)  # noqa: E731
    with pytest.raises(ValueError, match="give point="):
        s.Implicit(ball_phi, ball_grad)
    ball = s.Implicit(ball_phi, ball_grad, point=(0.0, 0.0, 0.3))
    assert np.allclose(ball.point, [0.0, 0.0, 0.2])


def test_implicit_repr_names_its_functions_and_point():
    surface = s.Implicit(paraboloid_phi, paraboloid_grad, point=(0.5, 0.0, 0.3))
    text = repr(surface)
    assert "paraboloid_phi" in text and "paraboloid_grad" in text
    assert "[0.5, 0.0, 0.1]" in text
    assert repr(surface.offset(0.01)).endswith(".offset(0.01)")


def test_offset_is_exact_on_a_paraboloid():
    """φ is not a distance here (‖∇φ‖ > 1 off the axis): φ − d misses the offset surface by
    millimetres, the offset surface meets every p + d ν(p) to 1e-12 m, and its gradient is ν(p)."""
    surface = s.Implicit(paraboloid_phi, paraboloid_grad, point=(0.5, 0.0, 0.1))
    d = 0.05
    offset = surface.offset(d)
    rng = np.random.default_rng(3)
    naive = []
    for _ in range(20):
        u, v = rng.uniform(-0.12, 0.12, 2)
        p = np.array([0.5 + u, v, 0.1 + A * (u * u + v * v)])  # on the paraboloid, by hand
        g = paraboloid_grad(p)
        nu = g / np.linalg.norm(g)
        x = p + d * nu
        assert abs(offset.phi(x)) < 1e-10
        assert np.allclose(offset.gradient(x), nu, atol=1e-8)
        assert abs(offset.phi(p + 0.08 * nu) - 0.03) < 1e-10  # a signed distance off it too
        assert abs(offset.phi(offset.project(x + 0.01 * rng.standard_normal(3)))) < 1e-10
        naive.append(abs(surface.phi(x) - d))
    assert max(naive) > 1e-3  # what the plain φ − d would have given


def test_offset_says_when_no_foot_point_is_found():
    """Near the bowl's focal point (1/curvature = 0.25 m above its bottom) the nearest point
    jumps between branches: an error, not a silent wrong distance."""
    offset = s.Implicit(paraboloid_phi, paraboloid_grad, point=(0.5, 0.0, 0.1)).offset(0.01)
    with pytest.raises(ValueError, match="no foot point"):
        offset.phi(np.array([0.51, 0.0, 0.3]))
    # on the axis the foot is the bottom (0.5, 0, 0.1): distance 0.2 m, minus the offset
    assert offset.phi(np.array([0.5, 0.0, 0.3])) == pytest.approx(0.19, abs=1e-12)


def test_a_plane_is_fixed_once_made():
    """Its arrays are read-only (the controller reads the plane's normal once): moving a plane
    in place is an error, not a change the controller would miss."""
    plane = s.Plane(point=(0.5, 0.0, 0.1), normal=(0, 0, 2))
    for arr in (plane.point, plane.unit_normal):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1.0
    moved = plane.offset(0.01)
    assert moved.phi(np.array([0.5, 0.0, 0.11])) == pytest.approx(0.0, abs=1e-15)
    assert plane.phi(np.array([0.5, 0.0, 0.11])) == pytest.approx(0.01, abs=1e-15)
