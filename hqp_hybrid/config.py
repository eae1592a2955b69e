"""Configuration objects: controller gains and the per-tick target."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class Gains:
    """Gains of the hybrid laws (DESIGN §1-2). All must be finite and ≥ 0.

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
    """

    kp: float = 200.0
    kd: float = 40.0
    kf: float = 50.0
    dn: float = 0.0
    kr: float = 0.0
    kw: float = 0.0
    kq: float = 0.0
    dq: float = 0.0
    ct: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"gains.{f.name} must be a number, got {value!r}") from None
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"gains.{f.name} must be finite and >= 0, got {value}")
            object.__setattr__(self, f.name, value)
        if self.ct > 1.0:
            raise ValueError(f"gains.ct must lie in [0, 1], got {self.ct}")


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


@dataclass(frozen=True)
class Supervisor:
    """A floor under the QP in over-demand (notes/limits.md §3): never worse than clipping.

    The supervisor watches what the model cannot see, the *measured* contact: on entry it sends
    the closed form clipped to the limits (``cmd.status == "fallback"``) with ``cmd.fault`` naming
    why, and it goes back to the QP once the closed form has fitted the limits for a while.

    Args:
        force_error: Measured |f_n − f_d| in contact (N) above which a tick counts as bad.
        enter_ticks: Consecutive bad ticks, with a limit binding, that enter the fallback
            (fault ``"force_error"``).
        lift_off: Enter at once (fault ``"lift_off"``) when contact is lost on a tick where a
            limit binds (the QP "letting go", notes/limits.md §3 b).
        exit_ticks: Consecutive ticks with the closed form inside the limits and the force error
            below ``force_error`` that leave the fallback (there the QP's optimum is the closed
            form, so the hand-back is smooth).

    The defaults are the over-demand case's of ``examples/panda_torque_limits.py`` (measured:
    never worse than clipping there). They also trip where the QP would have won (the onset of
    both cases looks the same in the measured force): leave it off when the limits can carry the
    task.
    """

    force_error: float = 0.5
    enter_ticks: int = 2
    lift_off: bool = True
    exit_ticks: int = 300

    def __post_init__(self) -> None:
        if not np.isfinite(self.force_error) or self.force_error <= 0:
            raise ValueError(f"supervisor.force_error must be > 0 (N), got {self.force_error}")
        for name in ("enter_ticks", "exit_ticks"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"supervisor.{name} must be >= 1, got {getattr(self, name)}")
