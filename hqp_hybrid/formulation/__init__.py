"""The QP of each tick, one formulation per law (DESIGN §3): QP-K in τ, QP-D in (q̈, f)."""

from hqp_hybrid.formulation.base import Bounds, Dims, Formulation
from hqp_hybrid.formulation.qp_d import QPD
from hqp_hybrid.formulation.qp_k import QPK

FORMULATIONS: dict[str, type[Formulation]] = {"K": QPK, "D": QPD}

__all__ = ["FORMULATIONS", "QPD", "QPK", "Bounds", "Dims", "Formulation"]
