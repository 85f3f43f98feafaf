"""Is the solid analysis-suitable?  A Poisson problem solved on it by a real IGA solver (nutils).

Paper 2 builds volumes "for isogeometric analysis"; the proof offered here is the
standard one: solve ``-Δu = f`` in the physical domain ``Ω = T([0, 1]^3)`` with
``u = g`` on ``∂Ω`` for a *manufactured* solution ``u*`` (``f = -Δu*``, ``g = u*``), by
Galerkin's method in the isoparametric spline space (the volume's own B-spline basis,
push-forward by the geometry map ``T``), under uniform h-refinement, and check that the
errors fall at the optimal rates of degree ``p``: ``||u - u_h||_L2 ~ h^(p+1)`` and
``||u - u_h||_H1 ~ h^p`` (Bazilevs et al. 2006).  A folded or badly distorted map shows
up as lost rates (or a singular system).

Method choices:

* The solver is `nutils <https://nutils.org>`_ (extra ``iga``): a structured topology
  with one element per knot span, its ``spline`` basis with the volume's breaks and knot
  multiplicities, the geometry ``x = sum_i N_i P_i`` as a nutils function of that basis
  and nutils' own gradients, Jacobians, Gauss quadrature and direct solver.  Nothing of
  nurbsfit's det J machinery is involved, so the check is independent.
* Refinement is knot insertion at the midpoints of every knot span
  (:meth:`nurbsfit.spline.Volume.refine`): the geometry is exactly the same map at every
  level, each level is a fresh nutils topology with its own (finer) control net.  (nutils'
  ``topology.refine`` on the coarse topology gave the same numbers but was ~3x slower per
  element: the coarse geometry is then evaluated through transform chains.)
* Dirichlet values: nutils' L2 projection of ``u*`` onto the boundary trace of the basis
  (the usual IGA treatment; its error is of the same order as the interior's).  Its drop
  tolerance is relative to ``d^2`` (an interior function's trace is zero up to rounding that
  scales with the area; an absolute 1e-14 constrained interior functions of a box 100 units
  wide), and the count of constrained functions is checked against the boundary's.
* Manufactured solutions in the normalised coordinates ``y = (x - x_min) / d`` (``d`` the
  diagonal of the control net's bounding box, so the problem is scale-free):
  ``"smooth"`` ``u* = sin(2 y0 + 0.5) cos(1.5 y1 + 0.3) exp(y2)`` (``-Δu* = (2^2 + 1.5^2 - 1)
  u* / d^2``, closed form), ``"sines"`` ``u* = sin(pi y0) sin(pi y1) sin(pi y2)`` (the
  textbook one, ``-Δu* = 3 pi^2 u* / d^2``; a second smooth solution, to see that the rates
  do not hinge on the choice), and ``"quadratic"`` ``u* = y0^2 + 2 y1^2 + y0 y2 + y1``
  (``-Δu* = -6 / d^2``): on an affine volume of degree >= 2 it lies in the discrete space,
  so the Galerkin solution is exact to rounding -- an oracle for the assembly.
* Which H1 error: the rate ``rates["h1"]`` is that of the H1 *seminorm* ``|u - u_h|_1``, the
  energy norm of this problem (the one Galerkin's method minimises) and scale-free like the
  L2 rate; ``rates["h1_full"]`` is that of the full norm ``sqrt(||e||^2 + |e|_1^2)`` in the
  volume's units.  The full norm adds a length-squared (L2) and a length-free (seminorm)
  quantity, so its rate depends on the units: on the tooth (diagonal 135 mm) the L2 part is
  74 % of the seminorm at the second level and converges at rate 3, which lifted the full
  norm's rate to 2.76 and 2.32 while the seminorm's were 2.25 and 2.09 (measured; the same
  with ``"sines"``: full 2.66, 2.35, seminorm 2.11, 2.09).  Both tend to ``p``; the full norm
  only once ``||e|| << |e|_1``.
* Quadrature: ``2p + 1`` (stiffness and load) and ``2p + 2`` (errors) per direction
  (``2p + 2``: the square of the leading ``h^(p+1)`` error term is integrated exactly).
  The errors are integrated per element (``element_errors=True`` returns them, to locate
  where the error lies; ``benchmarks/bench_solid_iga.py --where``).
* Linear solve: nutils' direct solver up to 20k unknowns, above that conjugate gradients
  to a relative residual of 1e-11 (the stiffness is symmetric positive definite; a sparse
  LU of the duck's finest level, ~97k unknowns with 125 entries a row, fills in far beyond
  the machine), preconditioned by the diagonal (default) or by one V-cycle of pyamg's
  smoothed aggregation (``preconditioner="amg"``).  Measured on the same assembled systems:
  diagonal 101 / 152 iterations in 0.26 / 1.8 s on the tooth's 23k and the duck's 97k
  unknowns, AMG 22 / 19 iterations but 0.83 / 4.3 s with its setup (28 iterations, 32 s on
  the tooth's 168k): the solve is a small part of a level either way, the diagonal wins.

Where the error lies (``benchmarks/bench_solid_iga.py --where``, per element; the smooth
solution): on the tooth the coarse net's edge layer (12 % of the volume) holds 31 % of the
H1-seminorm error at every level, and the error density follows the element's condition
number (correlation of the logs 0.66-0.74; the worst 1 % of elements, 22 % of the error,
have a median condition number of 11 against 4 overall); along one cube edge the density
is 15 times the mean, but the edges nearest 180° (dihedral up to 177°) are not the worst
ones.  The distortion raises the constant, not the rate: restricted to the interior / face /
edge / corner layers, the seminorm rates are 2.15 / 2.21 / 2.32 / 2.57 at the first pair
(edge and corner elements pre-asymptotic there), 2.06 / 2.10 / 2.08 / 2.07 at the second
and 2.03 / 2.05 / 2.03 / 2.04 at the third (each of the 12 edge layers 2.01-2.08).  The
duck, whose 12 edges are all near-degenerate (G1 faces, dihedral 179.5-179.8°),
concentrates more: its worst 1 % of elements (1.7 % of the volume, along two edges at 20
and 36 times the mean density) hold 38-49 % of the error; layer rates 2.27-3.66 at the
first pair, 2.13-2.23 at the second.

Cost: nutils evaluates element by element and the time goes into its numpy kernels per
element and point (the tooth's level 1: 0.9 / 1.6 / 2.7 ms CPU per element for 27 / 64 /
125 points of the error integrand, 0.9 ms for the stiffness; a ``basis @ P`` geometry, or
element-wise integration, the same), and there is no redundant pass to drop: the stiffness
and the load are one pass, the errors a second at ``2p + 2`` points (the identity
``|e|_1^2 = |u*|_1^2 - 2 a(u*, u_h) + u^T K u`` reuses the stiffness but still needs a volume
pass of ``u*``, and cancels digits).  nutils' fork parallelism (``nprocs`` here,
``nutils.parallel.maxprocs``, env ``NUTILS_NPROCS``) needs idle cores: on this shared 2-core
machine it was slower (2.8 -> 3.8 s for a level-1 stiffness at load 4).  The linear solve
is a small part (above).  Before / after on the tooth's three levels, the
same machine minutes apart: 1.8 / 7.8 / 60 s wall, 64 s CPU (the previous code) against
2.0 / 9.5 / 59 s CPU, 71 s CPU in all (this one, with the AMG preconditioner) -- no speed-up to report; nutils cannot be
made much faster here.  A fourth level is affordable anyway, if slowly, and shows the
asymptotic rates: the tooth *produced from its mesh* (``nurbsfit solid
tooth_molar_t8.stl``, net 8 x 9 x 9), 294 / 2352 / 18816 / 150528 elements, 1.9 / 8.7 / 54 /
433 s CPU (3.7 / 29 / 144 / 1378 s wall: a 2-core machine shared by 4 engineers, load ~6;
6.3 GB peak), L2 rates 3.23, 3.16, 3.10, H1 seminorm 2.25, 2.09, 2.04, full H1 norm 2.76,
2.32, 2.11.  The duck (1309 / 10472 / 83776 elements, 5 / 36 / 249 s CPU, 17 / 142 / 909 s
wall): L2 3.38, 3.18, H1 seminorm (= full, its L2 part is 1 %) 2.44, 2.16.  The check is
opt-in (``nurbsfit solid --check-iga``) and its level count an option.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import InputError, MissingDependencyError

__all__ = ["require_nutils", "poisson_convergence", "SOLUTIONS"]

SOLUTIONS = ("smooth", "sines", "quadratic")
_DIRECT_MAX_DOFS = 20000  # above: conjugate gradients (the sparse LU of a 3-D degree-2 stiffness fills in)
_PACKAGE, _EXTRA = "nutils", "iga"


def require_nutils(what: str = "the IGA check (--check-iga)"):
    """Import nutils or raise :class:`MissingDependencyError` naming the ``iga`` extra.

    Returns
    -------
    the ``nutils`` module
    """
    try:
        import nutils  # noqa: F401
        from nutils import function, mesh, solver  # noqa: F401
    except ImportError:
        raise MissingDependencyError(_PACKAGE, _EXTRA, what) from None
    return nutils


class _ConjugateGradients:
    """A linear-solve method for ``nutils.solver.System.solve``: scipy's CG, AMG or diagonal preconditioner.

    nutils assembles the (constrained) stiffness and residual; the matrix is exported to
    scipy and solved by ``scipy.sparse.linalg.cg``.  nutils' own ``Direct(solver="cg")``
    forwards a ``symmetric`` keyword that scipy's ``cg`` refuses (nutils 9.2), and its
    CG wrapper broke down (``p.Ap = 0``) on the duck's 97k unknowns; this path agreed
    with the direct solve to 7e-10 on the duck's 14k-unknown level.

    ``preconditioner="jacobi"`` (default): the diagonal; ``"amg"``: one V-cycle of pyamg's
    smoothed-aggregation hierarchy of the stiffness (pyamg is a core dependency; fewer
    iterations, but its setup made it slower here, see the module docstring).
    """

    def __init__(self, rtol: float = 1e-11, preconditioner: str = "jacobi"):
        self.rtol = float(rtol)
        self.preconditioner = str(preconditioner)
        self.iterations = 0
        self.seconds = 0.0

    @property
    def __nutils_hash__(self):
        from nutils import types

        return types.nutils_hash(("nurbsfit.ConjugateGradients", self.rtol, self.preconditioner))

    def __str__(self):
        return f"conjugate gradients ({self.preconditioner})"

    def __call__(self, system, *, arguments={}, constrain={}):  # noqa: B006 - nutils' signature
        arguments, x = system.deconstruct(arguments, constrain)
        import scipy.sparse as sp
        from scipy.sparse.linalg import LinearOperator, cg

        jac, res = system.assemble_jacobian_residual(arguments, x)
        t0 = time.perf_counter()
        A = sp.csr_array(jac.export("csr"))
        d = A.diagonal()
        if not np.all(d > 0):
            raise InputError("IGA check: the stiffness matrix has a non-positive diagonal entry (a degenerate "
                             "basis function support); the volume is not analysis-suitable", parameter="volume")
        if self.preconditioner == "amg":
            import pyamg

            M = pyamg.smoothed_aggregation_solver(sp.csr_matrix(A), symmetry="symmetric",
                                                  max_coarse=500).aspreconditioner(cycle="V")
        else:
            M = LinearOperator(A.shape, matvec=lambda r: r / d, dtype=float)
        it = [0]

        def count(_xk):
            it[0] += 1

        dx, info = cg(A, res, rtol=self.rtol, atol=0.0, M=M, maxiter=20 * int(np.sqrt(A.shape[0])) + 1000,
                      callback=count)
        self.iterations = it[0]
        self.seconds = time.perf_counter() - t0
        if info != 0 or not np.all(np.isfinite(dx)):
            raise InputError(f"IGA check: conjugate gradients did not converge ({it[0]} iterations, info {info})",
                             parameter="volume")
        x -= dx
        return system.construct(arguments, x), float(np.linalg.norm(res - A @ dx))


def _spans(t, p):
    t = np.asarray(t, dtype=np.float64)
    return np.unique(t[p: t.size - p])


def _refined(volume):
    """The same map with every knot span halved (knot insertion, The NURBS Book A5.4)."""
    V = volume
    for d in range(3):
        br = _spans(V.knots[d], V.degrees[d])
        V = V.refine(d, 0.5 * (br[:-1] + br[1:]))
    return V


def _space(volume):
    """(topology, basis, geometry) of a volume in nutils: one element per knot span."""
    from nutils import mesh

    t, p = volume.knots, volume.degrees
    breaks = [_spans(t[d], p[d]) for d in range(3)]
    mults = [[int(c) for c in np.unique(np.asarray(t[d]), return_counts=True)[1]] for d in range(3)]
    topo, _ = mesh.rectilinear([np.arange(len(b), dtype=float) for b in breaks])
    basis = topo.basis("spline", degree=[int(x) for x in p], knotvalues=[list(map(float, b)) for b in breaks],
                       knotmultiplicities=mults)
    cp = np.asarray(volume.control_points, dtype=np.float64).reshape(-1, 3)
    geom = (basis[:, None] * cp).sum(0)  # nutils orders the tensor dofs in C order, u slowest
    return topo, basis, geom


_FORMULAS = {"smooth": "sin(2 y0 + 0.5) cos(1.5 y1 + 0.3) exp(y2)",
             "sines": "sin(pi y0) sin(pi y1) sin(pi y2)",
             "quadratic": "y0^2 + 2 y1^2 + y0 y2 + y1"}


def _manufactured(kind, geom, lo, d):
    """(u*, -Δu*) as nutils functions of the geometry."""
    y = (geom - lo) / d
    if kind == "smooth":
        a, b, c = 2.0, 1.5, 1.0
        u = np.sin(a * y[0] + 0.5) * np.cos(b * y[1] + 0.3) * np.exp(c * y[2])
        return u, (a * a + b * b - c * c) / d ** 2 * u
    if kind == "sines":
        u = np.sin(np.pi * y[0]) * np.sin(np.pi * y[1]) * np.sin(np.pi * y[2])
        return u, 3.0 * np.pi ** 2 / d ** 2 * u
    u = y[0] ** 2 + 2.0 * y[1] ** 2 + y[0] * y[2] + y[1]
    return u, -6.0 / d ** 2 + 0.0 * y[0]


def _level(V, solution, lo, d, q, *, preconditioner, element_errors):
    """Solve one level on the volume ``V``; one row of :func:`poisson_convergence`'s ``levels``."""
    from nutils import function, solver

    wall, cpu = [time.perf_counter()], [time.process_time()]

    def tick():
        wall.append(time.perf_counter())
        cpu.append(time.process_time())

    topo, basis, geom = _space(V)
    u_ex, f = _manufactured(solution, geom, lo, d)
    u = function.field("u", basis)
    v = function.field("v", basis)
    J = function.J(geom)
    # droptol relative to the size: a basis function is constrained where its boundary mass row
    # has an entry above droptol; an interior function's trace is zero up to rounding, which
    # scales with the area (an absolute 1e-14 constrained interior functions of a 100x box)
    cons = topo.boundary.project(u_ex, onto=basis, geometry=geom, degree=q, droptol=1e-12 * d * d)
    n = [int(m) for m in V.n_control]
    n_boundary = int(np.prod(n) - np.prod([max(m - 2, 0) for m in n]))
    if int(np.sum(~np.isnan(cons))) != n_boundary:
        raise InputError(f"IGA check: the Dirichlet projection constrained {int(np.sum(~np.isnan(cons)))} "
                         f"basis functions, the volume has {n_boundary} on its boundary (a degenerate boundary "
                         "face?)", parameter="volume")
    tick()
    res = topo.integral((function.grad(u, geom) @ function.grad(v, geom) - f * v) * J, degree=q)
    cg = None
    if basis.shape[0] <= _DIRECT_MAX_DOFS:
        args = solver.solve_linear("u:v", res, constrain={"u": cons})
    else:
        cg = _ConjugateGradients(preconditioner=preconditioner)
        args = solver.System(res, "u", "v").solve(constrain={"u": cons}, method=cg)
    tick()
    e = u - u_ex
    ge = function.grad(u, geom) - function.grad(u_ex, geom)
    el2, eh1 = topo.integrate_elementwise([e * e * J, (ge @ ge) * J], degree=q + 1, arguments=args)
    tick()
    l2sq, h1sq = float(np.sum(el2)), float(np.sum(eh1))
    shape = [len(_spans(V.knots[i], V.degrees[i])) - 1 for i in range(3)]
    row = {"n_elements": int(np.prod(shape)), "n_dofs": int(basis.shape[0]),
           "l2_error": float(np.sqrt(max(l2sq, 0.0))), "h1_error": float(np.sqrt(max(l2sq + h1sq, 0.0))),
           "h1_seminorm_error": float(np.sqrt(max(h1sq, 0.0))),
           "solver": "direct" if cg is None else str(cg), "cg_iterations": None if cg is None else cg.iterations,
           "cg_seconds": None if cg is None else round(cg.seconds, 3),
           "seconds_by_phase": {k: round(wall[i + 1] - wall[i], 3) for i, k in enumerate(_PHASES)},
           "cpu_seconds": round(cpu[-1] - cpu[0], 3), "seconds": round(wall[-1] - wall[0], 3)}
    if element_errors:  # per element, nutils' element order = C order of the (u, v, w) knot spans
        row["element_l2_sq"] = np.asarray(el2, dtype=np.float64).reshape(shape)
        row["element_h1_seminorm_sq"] = np.asarray(eh1, dtype=np.float64).reshape(shape)
    return row


_PHASES = ("boundary", "solve", "errors")


def poisson_convergence(volume, *, levels: int = 3, solution: str = "smooth", quiet: bool = True,
                        nprocs: int = 1, preconditioner: str = "jacobi", element_errors: bool = False) -> dict:
    """L2 and H1 errors of an IGA Poisson solve on ``volume`` under h-refinement, and their rates.

    Parameters
    ----------
    volume : Volume (polynomial B-spline; a valid solid, e.g. ``build_solid(...).volume``)
    levels : int >= 1, the volume's own knot spans and ``levels - 1`` uniform refinements
        (each halves every span; 3 = the issue's "two h-refinements")
    solution : "smooth" (default), "sines" (``sin(pi y0) sin(pi y1) sin(pi y2)``) or
        "quadratic" (exact on affine volumes), see the module docstring
    quiet : no nutils log
    nprocs : int >= 1, nutils' element loops forked over this many processes
        (``nutils.parallel.maxprocs``; 1 = serial; only worth it on idle cores)
    preconditioner : "jacobi" (default, the diagonal) or "amg", of the conjugate gradients
        used above 20k unknowns
    element_errors : also return, per level, the squared errors per element
        (``element_l2_sq``, ``element_h1_seminorm_sq``: float arrays of the knot-span grid's
        shape; not JSON-ready), for locating where the error concentrates

    Returns
    -------
    dict, JSON-ready: ``solution`` (formula), ``degree`` (min of the degrees),
    ``expected_rates`` ``{"l2": p+1, "h1": p}``, ``levels`` (list per level of
    ``n_elements``, ``n_dofs``, ``l2_error``, ``h1_error`` (full H1 norm of the error),
    ``h1_seminorm_error``, ``solver``, ``cg_iterations``, ``seconds_by_phase``
    (``boundary``: topology and Dirichlet projection, ``solve``: assembly and solve,
    ``errors``: the error integrals), ``cpu_seconds`` and ``seconds`` (wall)),
    ``rates`` ``{"l2": [...], "h1": [...], "h1_full": [...]}`` (``log2`` of successive
    error ratios; ``h1`` of the H1 *seminorm* error, the energy norm of the problem,
    ``h1_full`` of the full H1 norm ``sqrt(L2^2 + seminorm^2)`` in the volume's units),
    ``within_0.3`` (the last L2 and H1-seminorm rates are within 0.3 of the expected ones,
    None with a single level) and ``seconds``.

    Raises
    ------
    MissingDependencyError
        nutils is not installed (extra ``iga``)
    InputError
        bad ``levels`` / ``solution`` / ``nprocs`` / ``preconditioner``, or a rational volume
        with unequal weights
    """
    require_nutils("poisson_convergence (the IGA check)")
    import contextlib

    from nutils import parallel

    if solution not in SOLUTIONS:
        raise InputError(f"solution must be one of {', '.join(SOLUTIONS)}, got {solution!r}", parameter="solution")
    if int(levels) != levels or levels < 1:
        raise InputError(f"levels must be a positive integer, got {levels!r}", parameter="levels")
    if not isinstance(nprocs, (int, np.integer)) or isinstance(nprocs, bool) or nprocs < 1:
        raise InputError(f"nprocs must be a positive integer (1 = serial), got {nprocs!r}", parameter="nprocs")
    if preconditioner not in ("jacobi", "amg"):
        raise InputError(f"preconditioner must be 'jacobi' or 'amg', got {preconditioner!r}",
                         parameter="preconditioner")
    w = getattr(volume, "weights", None)
    if w is not None and np.ptp(np.asarray(w)) > 1e-12 * np.abs(np.asarray(w)).max():
        raise InputError("the IGA check is implemented for polynomial B-spline volumes; this one has unequal "
                         "weights", parameter="volume")
    t_all = time.perf_counter()
    p = min(int(x) for x in volume.degrees)
    cp0 = np.asarray(volume.control_points, dtype=np.float64).reshape(-1, 3)
    lo = cp0.min(axis=0)
    d = float(np.linalg.norm(cp0.max(axis=0) - lo)) or 1.0
    formula = _FORMULAS[solution] + ", y = (x - x_min) / diagonal"
    q = 2 * max(int(x) for x in volume.degrees) + 1
    rows = []
    V = volume
    if quiet:
        import treelog  # nutils logs through treelog (a nutils dependency)

        ctx = treelog.set(treelog.NullLog())
    else:
        ctx = contextlib.nullcontext()
    with ctx, parallel.maxprocs(int(nprocs)):
        for k in range(int(levels)):
            t0 = time.perf_counter()
            if k:
                V = _refined(V)
            rows.append(_level(V, solution, lo, d, q, preconditioner=preconditioner, element_errors=element_errors))
            rows[-1]["seconds"] = round(time.perf_counter() - t0, 3)

    def rates(key):
        e = [r[key] for r in rows]
        return [float(np.log2(a / b)) if a > 0 and b > 0 else float("nan") for a, b in zip(e[:-1], e[1:])]

    # "h1": the H1 seminorm (the energy norm, scale-free); "h1_full": the full H1 norm in the
    # physical units, whose L2 part (rate p + 1) is not negligible at coarse levels on a large
    # domain (see the module docstring)
    out = {"solver": "nutils", "solution": formula, "degree": p, "expected_rates": {"l2": p + 1, "h1": p},
           "levels": rows, "rates": {"l2": rates("l2_error"), "h1": rates("h1_seminorm_error"),
                                     "h1_full": rates("h1_error")}}
    if len(rows) > 1:
        out["within_0.3"] = bool(abs(out["rates"]["l2"][-1] - (p + 1)) <= 0.3 and abs(out["rates"]["h1"][-1] - p) <= 0.3)
    else:
        out["within_0.3"] = None
    out["seconds"] = round(time.perf_counter() - t_all, 3)
    return out
