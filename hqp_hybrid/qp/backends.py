"""QP backends behind one small interface.

Every level of the hierarchy is reduced (see :mod:`hqp_hybrid.qp.cascade`) to the same
inequality-only QP in a reduced variable z ∈ ℝᵈ:

    minimise ½ zᵀ H z + gᵀ z   subject to   lo ≤ G z ≤ hi,      G ∈ ℝ^{m×d},  d ≤ n,

with H symmetric positive semidefinite (positive definite when ``needs_pd``), every row
of G of unit norm or zero (then ``lo = −inf``, ``hi = +inf``), ``lo ≤ hi`` and lo / hi
possibly ±inf. A backend is built once per cascade level with the largest size (n, m)
and reused every tick (warm-started where the solver allows it).

Registry names: ``"daqp"``, ``"proxqp"`` and ``"qpsolvers:<name>"`` for any solver that
``qpsolvers.available_solvers`` lists (e.g. ``"qpsolvers:quadprog"``).

Measured quirks this module works around (daqp 0.11, proxsuite 0.8):

- DAQP: with its default ``eps_prox = -1e-6`` a Hessian it finds near-singular is solved
  by automatic proximal iterations, only to ~1e-7; we pass ``eps_prox = 0`` and regularise
  ourselves (DAQP then rejects H with an eigenvalue below ``sing_tol`` as non-convex, exit
  flag −5, so ``needs_pd`` is true). ``Model.update`` silently ignores arrays whose shape
  differs from the setup, so a change of d triggers a new ``setup``.
- ProxQP: ``eps_abs`` is absolute (default 1e-5); we set ``eps_abs = eps`` and
  ``eps_rel = 0`` on a problem scaled to ‖H‖ ≈ 1. It stops on primal and dual residuals
  only unless ``check_duality_gap`` is set: it then returned "solved" with multipliers on
  inactive rows (duality gap 1e-6) and levels ~1e-5 relative off their optimum; we set
  it. Even then its x is only eps-accurate (error ≈ eps · cond(H)), hence the polish
  step of :func:`hqp_hybrid.qp.cascade.polish_level`. Its QP object has fixed
  dimensions, so the problem is zero-padded to (n, m); padded variables get a unit
  Hessian.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from typing import ClassVar, NamedTuple

import numpy as np

from hqp_hybrid.errors import SolverNotFound
from hqp_hybrid.qp.problem import FloatArray

#: qpsolvers backends that accept a positive semidefinite H.
_SEMIDEFINITE_OK = frozenset({"proxqp", "osqp", "clarabel", "piqp", "scs", "highs", "ecos"})

#: Backend names accepted without a ``qpsolvers:`` prefix.
NATIVE_BACKENDS: tuple[str, ...] = ("daqp", "proxqp")


class BackendResult(NamedTuple):
    """What one backend solve returns.

    Attributes:
        z: Primal solution (d,), or ``None`` when the backend produced none.
        status: ``"solved"``, ``"infeasible"``, ``"max_iter"`` or ``"failed"``; with
            ``"max_iter"`` a backend may still return its last iterate in ``z``.
        iterations: Backend iterations (0 if the backend does not report them).
        duals: Multipliers of the m rows (d,)-independent; nonzero only for rows the
            backend holds active (sign not used). ``None`` if unavailable.
    """

    z: FloatArray | None
    status: str
    iterations: int
    duals: FloatArray | None


class QPBackend(ABC):
    """A QP solver of fixed maximal size (n variables, m rows), reused every tick.

    Args:
        n: Largest number of variables d it will be given.
        m: Number of constraint rows (fixed).
        max_iter: Iteration cap of one solve (bounded tick time).
        eps: Solver tolerance on the scaled problem (primal feasibility for DAQP,
            absolute primal/dual residual for ProxQP).
    """

    name: ClassVar[str] = ""
    #: True when H must be positive definite (the caller adds ε I and refines).
    needs_pd: ClassVar[bool] = True
    #: Polish levels by default (backends whose stopping test is a residual tolerance).
    polish_default: ClassVar[bool] = False
    #: The backend uses the primal guess ``z0`` (else the caller need not compute it).
    uses_primal_start: ClassVar[bool] = True

    def __init__(self, n: int, m: int, max_iter: int, eps: float) -> None:
        self.n = n
        self.m = m
        self.max_iter = max_iter
        self.eps = eps

    @abstractmethod
    def solve(
        self,
        H: FloatArray,
        g: FloatArray,
        G: FloatArray,
        lo: FloatArray,
        hi: FloatArray,
        z0: FloatArray | None = None,
    ) -> BackendResult:
        """Solve the QP of the module docstring; ``z0`` is an optional primal guess."""

    def resolve(self, g: FloatArray) -> BackendResult:
        """Solve again the last problem with only the linear term changed to ``g``.

        Used by the proximal refinement of the cascade; backends override it when they
        can reuse their factorisation and active set.
        """
        H, G, lo, hi, z = self._last
        return self.solve(H, g, G, lo, hi, z)

    def _remember(
        self, H: FloatArray, G: FloatArray, lo: FloatArray, hi: FloatArray, z: FloatArray | None
    ) -> None:
        self._last = (H, G, lo, hi, z)


def _import(module: str, install: str) -> object:
    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - both are dependencies of the package
        raise SolverNotFound(
            f"QP backend module {module!r} is not installed; install it with `{install}`"
        ) from exc


class DaqpBackend(QPBackend):
    """DAQP (dual active set) through a reused ``daqp.Model``.

    Warm start: after ``update`` DAQP starts from the previous solve's active set (rows
    are the same constraints every tick, so this is meaningful even though the reduced
    coordinates z change). Exit flags: 1 optimal, −1 infeasible, −4 iteration limit,
    any other value is reported as ``"failed"``.
    """

    name = "daqp"
    needs_pd = True
    uses_primal_start = False  # warm-started from its own previous active set

    def __init__(self, n: int, m: int, max_iter: int, eps: float) -> None:
        super().__init__(n, m, max_iter, eps)
        self._daqp = _import("daqp", "pip install daqp")
        self._model: object | None = None
        self._d = -1
        self._settings = {
            "primal_tol": eps,
            "iter_limit": max_iter,
            "eps_prox": 0.0,
            "cycle_tol": 10,
        }
        self.warm_start = True

    def _run(self) -> BackendResult:
        assert self._model is not None
        x, _fval, flag, info = self._model.solve()  # type: ignore[attr-defined]
        iters = int(info["iterations"])
        if flag == 1 or flag == 2:
            return BackendResult(x, "solved", iters, info["lam"])
        status = {-1: "infeasible", -4: "max_iter"}.get(int(flag), "failed")
        self._model = None  # do not warm-start the next solve from a failed state
        return BackendResult(None, status, iters, None)

    def solve(self, H, g, G, lo, hi, z0=None):
        d = H.shape[0]
        if self._model is None or d != self._d or not self.warm_start:
            model = self._daqp.Model()  # type: ignore[attr-defined]
            model.settings = self._settings  # before setup: setup already factorises H
            flag, _ = model.setup(H, g, G, hi, lo)
            self._model, self._d = model, d
            if flag < 0:
                self._model = None
                status = "failed" if flag != -1 else "infeasible"
                return BackendResult(None, status, 0, None)
        else:
            flag = self._model.update(H=H, f=g, A=G, bupper=hi, blower=lo)  # type: ignore[attr-defined]
            if flag < 0:
                self._model = None
                return BackendResult(None, "failed", 0, None)
        return self._run()

    def resolve(self, g):
        if self._model is None:  # pragma: no cover - resolve follows a successful solve
            return BackendResult(None, "failed", 0, None)
        self._model.update(f=g)  # type: ignore[attr-defined]
        return self._run()


class ProxqpBackend(QPBackend):
    """ProxQP dense (``proxsuite.proxqp.dense.QP``), one object of fixed size (n, 0, m).

    The problem is padded to n variables (unit Hessian, zero rows/columns elsewhere);
    the first call does ``init``, later ones ``update`` + ``solve`` warm-started from the
    caller's primal guess and the previous multipliers. Status map: SOLVED → solved,
    MAX_ITER_REACHED → max_iter, PRIMAL_INFEASIBLE / SOLVED_CLOSEST_PRIMAL_FEASIBLE →
    infeasible (SOLVED_CLOSEST_PRIMAL_FEASIBLE with a primal residual ≤ 10 eps → solved),
    anything else → failed. ``eps_primal_inf`` is lowered to 1e-14, the closest-feasible
    mode is on and the duality gap is checked (see the module docstring).
    """

    name = "proxqp"
    needs_pd = False
    polish_default = True

    def __init__(self, n: int, m: int, max_iter: int, eps: float) -> None:
        super().__init__(n, m, max_iter, eps)
        proxsuite = _import("proxsuite", "pip install proxsuite")
        self._proxqp = proxsuite.proxqp  # type: ignore[attr-defined]
        qp = self._proxqp.dense.QP(n, 0, m)
        st = qp.settings
        st.eps_abs = eps
        st.eps_rel = 0.0
        # without this ProxQP stops on primal/dual residuals alone and returned
        # multipliers on inactive rows (duality gap 1e-6, x off by ~1e-5 relative)
        st.check_duality_gap = True
        st.eps_duality_gap_abs = eps
        st.eps_duality_gap_rel = 0.0
        # its default infeasibility threshold (1e-4) declared 0.4 % of feasible random
        # level QPs "primal infeasible"; at 1e-14 still ~1 in 10⁴ (a 3-variable QP that
        # DAQP and quadprog solve was "infeasible" for every setting we tried). In its
        # closest-feasible mode it then returns "SOLVED_CLOSEST_PRIMAL_FEASIBLE" with a
        # primal residual of 1e-13: that is a solution (and the polish certifies it)
        st.eps_primal_inf = 1e-14
        st.primal_infeasibility_solving = True
        st.max_iter = max_iter
        st.max_iter_in = max_iter
        st.verbose = False
        st.compute_timings = False
        st.initial_guess = self._proxqp.InitialGuess.WARM_START
        self._qp = qp
        self._initialised = False
        self._H = np.eye(n)
        self._g = np.zeros(n)
        self._G = np.zeros((m, n))
        self._z0 = np.zeros(n)
        self._dual = np.zeros(m)
        out = self._proxqp.QPSolverOutput
        self._closest = out.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE
        self._status = {
            out.PROXQP_SOLVED: "solved",
            out.PROXQP_MAX_ITER_REACHED: "max_iter",
            out.PROXQP_PRIMAL_INFEASIBLE: "infeasible",
            out.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: "infeasible",
        }

    def solve(self, H, g, G, lo, hi, z0=None):
        d = H.shape[0]
        n = self.n
        Hp, gp, Gp = self._H, self._g, self._G
        Hp[:d, :d] = H
        Hp[:d, d:] = 0.0
        Hp[d:, :d] = 0.0
        Hp[d:, d:] = np.eye(n - d)
        gp[:d] = g
        gp[d:] = 0.0
        Gp[:, :d] = G
        Gp[:, d:] = 0.0
        qp = self._qp
        if not self._initialised:
            # rows are unit-norm and ‖H‖ ≈ 1 already: no equilibration (it would be
            # computed for the first tick's data only, and costs ~40 µs per update)
            qp.init(Hp, gp, None, None, Gp, lo, hi, compute_preconditioner=False)
            self._initialised = True
        else:
            qp.update(Hp, gp, None, None, Gp, lo, hi, update_preconditioner=False)
        self._z0[:d] = 0.0 if z0 is None else z0
        self._z0[d:] = 0.0
        return self._run(d)

    def _run(self, d: int) -> BackendResult:
        qp = self._qp
        qp.solve(self._z0, None, self._dual)
        info = qp.results.info
        status = self._status.get(info.status, "failed")
        iters = int(info.iter)
        if info.status == self._closest and info.pri_res <= 10.0 * self.eps:
            status = "solved"  # closest feasible point with no infeasibility: solved
        if status not in ("solved", "max_iter"):
            self._dual[:] = 0.0
            return BackendResult(None, status, iters, None)
        # at the iteration cap the iterate is returned too: the caller's polish step may
        # certify it (KKT checks) or discard it
        z = np.array(qp.results.x[:d])
        self._dual[:] = qp.results.z
        if not (np.isfinite(z).all() and np.isfinite(self._dual).all()):
            self._dual[:] = 0.0
            return BackendResult(None, "failed", iters, None)
        return BackendResult(z, status, iters, self._dual.copy())

    def resolve(self, g):
        d = g.shape[0]
        self._g[:d] = g
        self._qp.update(g=self._g)
        self._z0[:d] = self._qp.results.x[:d]
        return self._run(d)


class QpsolversBackend(QPBackend):
    """Any ``qpsolvers`` backend through ``qpsolvers.solve_problem`` (cross-checks).

    Two-sided rows become one-sided ``G z ≤ h`` rows (infinite sides dropped). No warm
    start, no iteration count; ``found = False`` is reported as ``"failed"``. Known
    iterative solvers (proxqp, osqp) get tight tolerances and are polished.
    """

    name = "qpsolvers"
    needs_pd = True

    def __init__(self, solver: str, n: int, m: int, max_iter: int, eps: float) -> None:
        super().__init__(n, m, max_iter, eps)
        qpsolvers = _import("qpsolvers", "pip install qpsolvers")
        available = tuple(qpsolvers.available_solvers)  # type: ignore[attr-defined]
        if solver not in available:
            raise SolverNotFound(
                f"qpsolvers backend {solver!r} is not installed (installed: "
                f"{', '.join(available) or 'none'}); install it with "
                f"`pip install qpsolvers[{solver}]` or `pip install {solver}`"
            )
        self._qpsolvers = qpsolvers
        self.solver = solver
        self.name = f"qpsolvers:{solver}"  # type: ignore[misc]
        self._options = self._tolerances(solver, max_iter, eps)
        # iterative solvers stop on residual tolerances: polish their answers; those
        # that take a semidefinite H get it unregularised (no bias to refine away)
        self.polish_default = solver not in ("quadprog", "daqp")  # type: ignore[misc]
        self.needs_pd = solver not in _SEMIDEFINITE_OK  # type: ignore[misc]

    @staticmethod
    def _tolerances(solver: str, max_iter: int, eps: float) -> dict[str, object]:
        """Tolerance options of the solvers we know (qpsolvers' defaults are loose: its
        ProxQP stops at eps_abs = 1e-3); other solvers get their own defaults."""
        if solver == "proxqp":
            return {
                "eps_abs": eps,
                "eps_rel": 0.0,
                "max_iter": max_iter,
                "check_duality_gap": True,
                "eps_duality_gap_abs": eps,
                "eps_duality_gap_rel": 0.0,
            }  # (its one-shot solve takes no eps_primal_inf)
        if solver == "osqp":
            return {"eps_abs": eps, "eps_rel": 0.0, "max_iter": max_iter, "polish": True}
        if solver == "daqp":
            return {"primal_tol": eps, "iter_limit": max_iter, "eps_prox": 0.0}
        return {}

    def solve(self, H, g, G, lo, hi, z0=None):
        up = np.isfinite(hi)
        low = np.isfinite(lo)
        Gi = np.vstack([G[up], -G[low]])
        h = np.concatenate([hi[up], -lo[low]])
        qpsolvers = self._qpsolvers
        problem = qpsolvers.Problem(H, g, Gi if h.size else None, h if h.size else None)  # type: ignore[attr-defined]
        self._remember(H, G, lo, hi, None)
        try:
            sol = qpsolvers.solve_problem(  # type: ignore[attr-defined]
                problem, solver=self.solver, initvals=z0, **self._options
            )
        except Exception:  # the backends raise a variety of errors on infeasible data
            return BackendResult(None, "failed", 0, None)
        if not sol.found or sol.x is None:
            return BackendResult(None, "failed", 0, None)
        duals = np.zeros(G.shape[0])
        if sol.z is not None and h.size:
            zu = np.asarray(sol.z)
            duals[up] += zu[: int(up.sum())]
            duals[low] -= zu[int(up.sum()) :]
        return BackendResult(np.asarray(sol.x, dtype=float), "solved", 0, duals)


def backend_names() -> tuple[str, ...]:
    """Backend names usable here: the native ones and ``qpsolvers:<installed>``."""
    names = list(NATIVE_BACKENDS)
    try:
        import qpsolvers

        names += [f"qpsolvers:{s}" for s in qpsolvers.available_solvers]
    except ImportError:  # pragma: no cover
        pass
    return tuple(names)


def make_backend(name: str, n: int, m: int, max_iter: int, eps: float) -> QPBackend:
    """Build the backend called ``name`` for problems of at most n variables, m rows.

    Raises:
        SolverNotFound: the backend (or its Python module) is not installed.
        ValueError: ``name`` is not a backend name.
    """
    if name == "daqp":
        return DaqpBackend(n, m, max_iter, eps)
    if name == "proxqp":
        return ProxqpBackend(n, m, max_iter, eps)
    if name.startswith("qpsolvers:"):
        return QpsolversBackend(name.split(":", 1)[1], n, m, max_iter, eps)
    raise ValueError(
        f"backend={name!r} is not a QP backend; valid names: 'daqp', 'proxqp', "
        "'qpsolvers:<name>' (e.g. 'qpsolvers:quadprog')"
    )
