"""The controller's gains and the per-tick target."""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import partial

import numpy as np

from hqp_hybrid import _validate
from hqp_hybrid.errors import InvalidArgument, InvalidType


@dataclass(frozen=True)
class Gains:
    """Gains of the hybrid laws. All must be finite and ≥ 0.

    The defaults are law D's measured set (the Panda wipe: 0.007 N force RMS, 0.006 mm
    tracking); :data:`DEFAULT_GAINS` holds one measured set per law, which the controller uses
    when it is given no gains. The units of the motion gains depend on the law, so a set made
    for one law is wrong for the other.

    Attributes:
        kp: Translational stiffness (law K: N/m; law D: 1/s²).
        kd: Translational damping (law K: N·s/m; law D: 1/s).
        kf: Proportional force-loop gain (dimensionless): f* = f_d + k_f (f_d − f_n) + d_n ν·ẋ.
        dn: Normal damping of the force loop (N·s/m).
        kr: Rotational stiffness (pose task; law K: N·m/rad; law D: 1/s²).
        kw: Rotational damping (pose task; law K: N·m·s/rad; law D: 1/s).
        kq: Posture stiffness in the null space (law K: N·m/rad; law D: 1/s²).
        dq: Posture damping in the null space (law K: N·m·s/rad; law D: 1/s).
        ct: Tangential contact-force compensation c_t ∈ [0, 1]: subtract c_t S_p F_c.
        km: Torque-margin push of the posture (law D: 1/s²; law K: N·m), in the null space,
            away from the joints whose gravity torque exceeds 80 % of their limit
            (:mod:`hqp_hybrid.margin`); 0 for none. Law D's 400 was measured on the capped
            Panda (0.20-0.28× limits); law K's set has none (not measured).
        ki: Integral gain of the force loop (1/s): f* gains k_i ∫(f_d − f_n) dt in contact,
            with the anti-windup of :class:`~hqp_hybrid.IntegralOptions`; 0 for none.
    """

    kp: float = 3950.0
    kd: float = 126.0
    kf: float = 1.0
    dn: float = 60.0
    kr: float = 3950.0
    kw: float = 126.0
    kq: float = 10.0
    dq: float = 4.0
    ct: float = 1.0
    km: float = 400.0
    ki: float = 75.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise InvalidType(f"gains.{f.name} must be a number, got {value!r}") from None
            if not np.isfinite(value) or value < 0.0:
                raise InvalidArgument(f"gains.{f.name} must be finite and >= 0, got {value}")
            object.__setattr__(self, f.name, value)
        if self.ct > 1.0:
            raise InvalidArgument(f"gains.ct must lie in [0, 1], got {self.ct}")


#: Measured gains per law. Law D (1/s², 1/s): the Panda wipe. Law K (N/m, N·s/m, N·m/rad):
#: the textbook kinematic law's comparison set.
DEFAULT_GAINS: dict[str, Gains] = {
    "D": Gains(),
    "K": Gains(kp=4000, kd=120, kf=1, dn=60, kr=60, kw=2, kq=2, dq=0.1, ct=1, km=0),
}

_ROTATION_TOL = 1e-6
_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


def _det3(R: np.ndarray) -> float:
    """det R of a 3×3 matrix as the triple product r₀ · (r₁ × r₂) (plain floats: a target is
    built every tick)."""
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


@dataclass(frozen=True)
class Target:
    """What the tool should do this tick (world frame, SI units).

    Attributes:
        position: Desired tool position x_d (m), shape (3,).
        velocity: Desired velocity ẋ_d (m/s); None means zero.
        acceleration: Desired acceleration ẍ_d (m/s², law D feed-forward); None means zero.
        rotation: Desired tool orientation R_d (3×3); required with ``task="pose"``.
        angular_velocity: Desired angular velocity ω_d (rad/s); None means zero.
        force: Desired contact force f_d ≥ 0 along −ν, i.e. how hard to press (N).
    """

    position: np.ndarray
    velocity: np.ndarray | None = None
    acceleration: np.ndarray | None = None
    rotation: np.ndarray | None = None
    angular_velocity: np.ndarray | None = None
    force: float = 0.0

    def __post_init__(self) -> None:
        """Shapes, f_d ≥ 0 and a proper rotation are checked here, once: they are programming
        errors. Non-finite values are accepted: ``step`` answers them with the safe command and
        ``fault="nonfinite_target"`` (a planner that emits NaN must not crash the loop)."""
        set_ = partial(object.__setattr__, self)
        set_("position", _validate.vector(self.position, (3,), "target.position"))
        for name in ("velocity", "acceleration", "angular_velocity"):
            value = getattr(self, name)
            if value is not None:
                set_(name, _validate.vector(value, (3,), f"target.{name}"))
        if self.rotation is not None:
            R = _validate.vector(self.rotation, (3, 3), "target.rotation")
            if np.isfinite(R).all():
                drift = float(np.abs(R.T @ R - _EYE3).max())
                det = _det3(R)
                if drift > _ROTATION_TOL or abs(det - 1.0) > _ROTATION_TOL:
                    raise InvalidArgument(
                        "target.rotation must be a rotation matrix (orthonormal, det +1), "
                        f"got RᵀR − I up to {drift:.2e} and det {det:.6f}"
                    )
            set_("rotation", R)
        if isinstance(self.force, bool) or not isinstance(
            self.force, int | float | np.integer | np.floating
        ):
            raise InvalidType(f"target.force must be a number (N), got {self.force!r}")
        force = float(self.force)
        if force < 0.0:
            raise InvalidArgument(f"target.force must be >= 0 (N), got {force}")
        set_("force", force)
