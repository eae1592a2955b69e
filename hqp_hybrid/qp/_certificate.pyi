"""Type stubs of the compiled certificate (``cpp/certificate.cpp``)."""

import numpy as np
from numpy.typing import NDArray

def certify(
    E: NDArray[np.float64],
    e: NDArray[np.float64],
    A: list[NDArray[np.float64]],
    b: list[NDArray[np.float64]],
    G0: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    rows: NDArray[np.int64],
    upper: NDArray[np.bool_],
    tol: float,
    rounds: int,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]] | None:
    """``(x, rows, upper)`` of the certified optimum and its working set, or None."""

def certify_at(
    x0: NDArray[np.float64],
    at_tol: float,
    E: NDArray[np.float64],
    e: NDArray[np.float64],
    A: list[NDArray[np.float64]],
    b: list[NDArray[np.float64]],
    G0: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    tol: float,
    rounds: int,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]] | None:
    """:func:`certify` from the working set of the rows at a limit at x0 (within at_tol)."""

def certify_stack(
    products: NDArray[np.float64],
    rhs: NDArray[np.float64],
    limits: NDArray[np.float64],
    n_eq: int,
    spans: list[int],
    rows: NDArray[np.int64],
    upper: NDArray[np.bool_],
    tol: float,
    rounds: int,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]] | None:
    """:func:`certify` on a solver's stack (see :func:`certify_at_stack`)."""

def certify_at_stack(
    x0: NDArray[np.float64],
    at_tol: float,
    products: NDArray[np.float64],
    rhs: NDArray[np.float64],
    limits: NDArray[np.float64],
    n_eq: int,
    spans: list[int],
    tol: float,
    rounds: int,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]] | None:
    """:func:`certify_at` on a solver's stack: ``products`` = [E; A_1; …; A_L; G0], ``rhs`` =
    [e; b_1; …; b_L], ``limits`` (2, rows of G0), E its first ``n_eq`` rows, the levels'
    (first row, rows) pairs flat in ``spans``."""

def nnls_residual(B: NDArray[np.float64], c: NDArray[np.float64]) -> float:
    """min ‖B λ − c‖ over λ ≥ 0 (Lawson–Hanson)."""

def sides(
    v: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64], tol: float
) -> bytes:
    """One byte per row of v: 1 at its lower limit, 2 at its upper one (within tol (1 + |v|)),
    4 beyond a limit it is at."""
