"""Type stubs of DAQP's hierarchical mode, compiled (``cpp/native.cpp``)."""

import numpy as np
from numpy.typing import NDArray

def fill(
    products: NDArray[np.float64],
    rhs: NDArray[np.float64],
    limits: NDArray[np.float64],
    n_eq: int,
    n_ineq: int,
    levels: list[int],
    matrix: NDArray[np.float64],
    bounds: NDArray[np.float64],
) -> None:
    """A solver's stack in DAQP's hierarchical form (``matrix``, ``bounds``: written in place),
    each level's rows of one norm."""

def quadprog(
    entry: int,
    defaults: int,
    matrix: NDArray[np.float64],
    bounds: NDArray[np.float64],
    sense: NDArray[np.int32],
    breaks: NDArray[np.int32],
    iter_limit: int,
    eps_prox: float,
    primal_tol: float,
    rho_soft: float,
) -> tuple[NDArray[np.float64] | None, int, int]:
    """``(x or None, exit flag, iterations)`` of DAQP's ``daqp_quadprog`` on those arrays."""
