"""Type stubs of the QP layer's compiled input guard (``cpp/guard.cpp``)."""

import numpy as np
from numpy.typing import NDArray

from hqp_hybrid.qp.problem import Problem

def fill_stack(
    problem: Problem,
    products: NDArray[np.float64],
    rhs: NDArray[np.float64],
    limits: NDArray[np.float64],
    n_eq: int,
    n_ineq: int,
    level_rows: tuple[int, ...],
) -> tuple[float, ...] | None:
    """The problem copied into a solver's stack: the levels' weights, or None (the full path
    decides)."""

def check_stack(
    products: NDArray[np.float64],
    rhs: NDArray[np.float64],
    limits: NDArray[np.float64],
    n_ineq: int,
) -> bool:
    """Whether the numbers of a stack's own problem pass ``fill_stack``'s checks where they
    are."""
