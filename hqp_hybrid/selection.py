"""Selection projectors of hybrid control: S_f = ν νᵀ (force) and S_p = I − S_f (motion).

For a pose task (m = 6) the normal is padded to (ν, 0, 0, 0), so every rotation row belongs to
the motion subspace. In free space S_f = 0 and S_p = I.
"""

from __future__ import annotations

import numpy as np


def padded_normal(normal: np.ndarray, m: int) -> np.ndarray:
    """ν padded with zeros to the task dimension ``m`` (3 or 6)."""
    if m not in (3, 6):
        raise ValueError(f"m must be 3 or 6, got {m}")
    out = np.zeros(m)
    out[:3] = normal
    return out


def selection_matrices(normal: np.ndarray | None, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(S_p, S_f), each m×m, for the unit ``normal`` ν; ``None`` means free space."""
    if normal is None:
        return np.eye(m), np.zeros((m, m))
    nu = padded_normal(np.asarray(normal, dtype=float), m)
    s_f = np.outer(nu, nu)
    return np.eye(m) - s_f, s_f


_EYE3 = np.eye(3)
_POSE_T = np.zeros((6, 5))
_POSE_T[3:, 2:] = _EYE3


def tangent_basis(normal: np.ndarray | None, m: int) -> np.ndarray:
    """Orthonormal basis T of range(S_p) as columns (m × (m − 1), or I in free space).

    S_p = T Tᵀ: the motion task's rows Tᵀ(·) have full rank, which the QP needs. The first two
    columns are the Householder reflector's (H e₀ = ±ν, so its other columns span ν⊥ exactly);
    for m = 6 the rotation block is the identity.
    """
    if normal is None:
        return np.eye(m)
    nu = np.asarray(normal, dtype=float)
    v = nu.copy()
    v[0] += 1.0 if nu[0] >= 0 else -1.0
    h = _EYE3 - (2.0 / float(v @ v)) * np.outer(v, v)
    if m == 3:
        return h[:, 1:]
    T = _POSE_T.copy()
    T[:3, :2] = h[:, 1:]
    return T
