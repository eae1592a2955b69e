"""The contact-loss policy: re-approach along −ν when the contact is lost while a force is
asked, a bounded re-touch, and no pushing into a face that the surface model does not know.

Without it, free mode tracks the target on the modelled surface: after a lift-off the tool
parks at the surface at 0 N, and past a table's edge it stays in the air (docs/findings.md).

**Re-approach.** On the tick the mode goes from contact to free while f_d is above the contact
threshold (flag ``"contact_lost"`` from that tick on), the target's height above the modelled
surface is replaced by a search level that starts at the tool's height and descends along −ν
at ``speed``, down to ``depth`` below the surface; past it the surface is missing (flag
``"surface_missing"``) and the level rises back to ``guard`` above the surface at the same
speed, then descends again. The tangential target is the caller's. The search ends on the
next contact, or when f_d drops to the threshold or below.

**Depth guard.** In contact, a tool centre more than ``depth`` below the modelled surface is
pressing through where the surface should be (a table's edge rolling away under the tool): flag
``"surface_missing"`` and f_d = 0 on those ticks, then the re-touch ramp.

**Re-touch.** After a contact regained by the search, f_d ramps from the contact threshold to
the caller's f_d over ``retouch_time``; after the safe command of a lost wrench, from the force
measured when the readings come back (:meth:`ContactLossPolicy.start_ramp`).

**Unknown face.** A measured force above ``face_force`` more than ``face_angle`` from ν (in
either mode) is contact on a face the model does not know (flag ``"unknown_face"``): the
component of the motion target into the face (along −F/‖F‖) and the face's force in the
wrench the law compensates are dropped, so the controller no longer pushes into it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from hqp_hybrid.config import Target
from hqp_hybrid.options import ContactLossOptions


@dataclass(frozen=True)
class Adjusted:
    """What the policy changed this tick: the target and wrench the law gets, and the flags."""

    target: Target
    wrench: np.ndarray
    flags: tuple[str, ...] = ()


class ContactLossPolicy:
    """See the module docstring.

    Args:
        options: The settings.
        dt: The control period (s).
    """

    def __init__(self, options: ContactLossOptions, dt: float) -> None:
        self.options = options
        self.dt = dt
        self._cos_face = float(np.cos(np.radians(options.face_angle)))
        self._tan_face = float(np.tan(np.radians(options.face_angle)))
        self.reset()

    def reset(self) -> None:
        """Forget the search, the re-touch ramp and the face."""
        self.searching = False
        self._level = 0.0
        self._down = True
        self._missing = False
        self._retouch = -1.0  # s into the re-touch ramp; < 0: none
        self._ramp_from: float | None = None  # N: where the ramp starts (None: the threshold)
        self._face: np.ndarray | None = None

    def start_ramp(self, force: float) -> None:
        """Ramp f_d from ``force`` (N) to the caller's over ``retouch_time``, from the next
        contact tick on (after the safe command, so that resuming does not overshoot)."""
        self._retouch, self._ramp_from = 0.0, max(0.0, force)

    def face_normal(
        self,
        wrench: np.ndarray,
        normal: np.ndarray,
        in_contact: bool,
        target_position: np.ndarray,
        position: np.ndarray,
    ) -> np.ndarray | None:
        """The unknown face's outward normal, latched while its force stays above half
        ``face_force`` or the target still points into it (x_d − x, from ``target_position``
        x_d and the tool centre ``position`` x, m); None when
        there is none. In free mode the face's force is the measured
        force, in contact its part tangent to the modelled surface (the surface's own share is
        along ν plus friction); either is an unknown face when it exceeds ``face_force`` and lies
        more than ``face_angle`` from ν (in contact: exceeds tan(face_angle) · f_n)."""
        fx, fy, fz = wrench[:3].tolist()  # plain floats for the common tick's few products
        nx, ny, nz = normal.tolist()
        f_n = nx * fx + ny * fy + nz * fz
        if in_contact:
            fx, fy, fz = fx - f_n * nx, fy - f_n * ny, fz - f_n * nz
        size = math.sqrt(fx * fx + fy * fy + fz * fz)
        if size <= 0.5 * self.options.face_force and self._face is None:
            return None  # the common tick: nothing near a face
        face_force = np.array([fx, fy, fz])
        if in_contact:
            far = size > self._tan_face * max(f_n, 0.0)
        else:
            far = f_n < self._cos_face * size
        if self._face is not None and size < 0.5 * self.options.face_force:
            if float(self._face @ (target_position - position)) >= 0.0:  # the target left it
                self._face = None
        elif size > self.options.face_force and far:
            self._face = face_force / size
        return self._face

    def adjust(
        self,
        target: Target,
        wrench: np.ndarray,
        position: np.ndarray,
        normal: np.ndarray,
        heights: tuple[float, float],
        modes: tuple[bool, bool],
        threshold: float,
    ) -> Adjusted:
        """This tick's target and wrench for the law.

        Args:
            target: The caller's target.
            wrench: The (conditioned) F_c, shape (6,).
            position: The tool centre x (m).
            normal: ν at the tool centre (3,).
            heights: φ(x) of the tool centre and φ(x_d) of the target (m).
            modes: Contact mode on the previous tick (False when this tick does not follow it:
                a new motion) and on this one.
            threshold: The contact threshold in use (N).
        """
        distance, target_height = heights
        was_in_contact, in_contact = modes
        opts, flags = self.options, []
        asked = target.force > threshold
        if not asked:
            self.searching = False
            self._retouch = -1.0
        elif was_in_contact and not in_contact:
            level = min(max(distance, -opts.depth), opts.guard)
            self.searching, self._level, self._down = True, level, True
            self._missing = distance <= -opts.depth
        if in_contact and self.searching:  # re-touched
            self.searching = False
            self._retouch, self._ramp_from = 0.0, None
        if self.searching:
            flags.append("contact_lost")
            target = self._search(target, normal, target_height)
            if self._missing:
                flags.append("surface_missing")
        if in_contact and distance < -opts.depth:  # pressing through where the surface should be
            flags.append("surface_missing")
            target = replace(target, force=0.0)
            self._retouch = 0.0
        elif in_contact and self._retouch >= 0.0:
            s = 1.0 if opts.retouch_time == 0.0 else min(1.0, self._retouch / opts.retouch_time)
            start = threshold if self._ramp_from is None else min(self._ramp_from, target.force)
            force = start + (target.force - start) * s
            target = replace(target, force=max(0.0, force))
            self._retouch = -1.0 if s >= 1.0 else self._retouch + self.dt
        face = self.face_normal(wrench, normal, in_contact, target.position, position)
        if face is not None:
            flags.append("unknown_face")
            target, wrench = _off_the_face(target, wrench, face, position)
        return Adjusted(target, wrench, tuple(flags))

    def _search(self, target: Target, normal: np.ndarray, target_height: float) -> Target:
        """The target with its height replaced by the search level (which moves one step)."""
        opts = self.options
        step = opts.speed * self.dt
        if self._down:
            self._level -= step
            if self._level <= -opts.depth:
                self._level, self._down, self._missing = -opts.depth, False, True
        else:
            self._level += step
            if self._level >= opts.guard:
                self._level, self._down = opts.guard, True
        velocity = np.zeros(3) if target.velocity is None else target.velocity.copy()
        velocity -= (normal @ velocity) * normal
        velocity += (-opts.speed if self._down else opts.speed) * normal
        acceleration = None
        if target.acceleration is not None:
            acceleration = target.acceleration - (normal @ target.acceleration) * normal
        position = target.position + (self._level - target_height) * normal  # first order in ν
        return replace(target, position=position, velocity=velocity, acceleration=acceleration)


def _off_the_face(
    target: Target, wrench: np.ndarray, face: np.ndarray, position: np.ndarray
) -> tuple[Target, np.ndarray]:
    """Drop the target's motion into the face (along −face) and the face's force."""
    out = wrench.copy()
    out[:3] -= float(face @ wrench[:3]) * face
    changes: dict[str, np.ndarray] = {}
    into = float(face @ (target.position - position))
    if into < 0.0:
        changes["position"] = target.position - into * face
    for name in ("velocity", "acceleration"):
        value = getattr(target, name)
        if value is not None and float(face @ value) < 0.0:
            changes[name] = value - float(face @ value) * face
    return replace(target, **changes), out
