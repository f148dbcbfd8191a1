"""The certificate of the residual bound (4): :func:`residual_certificate`.

The exact input (``rho``, ``eta``, parameter values) is checked, ``rho`` is kept inside
the admissible radius (``_admissible``), every nonzero component gets a certified
bound (``_bounds``) and the constants are rounded up (``_format``).

The box is the max-norm box ``|z_k|, |v_l| <= rho``; it contains the Euclidean balls
``||z||, ||v|| <= rho`` of the paper's Proposition 3.1, so the certificate is (if
anything) stronger than (4) requires.
"""

from __future__ import annotations

import math
import time
from typing import Mapping

import sympy as sp

from ..errors import SettingsError
from ._admissible import admissible_radius
from ..symbolic._budget import check_budget, time_budget
from ._bounds import _check_lower_coefficients, _ComponentBound, _vertex_roots
from ._exact import _exact, _fraction_above, _positive
from ._format import SIGNIFICANT_DIGITS, _round_up
from ._result import ResidualCertificate
from ._search import A_TRUSTED, ratio_function, search_candidates


DEFAULT_CELLS = 8
"""Number of first pieces ``[k/N, (k+1)/N]`` of ``b in [0, 1]`` (``a = b^q``) of the branch and bound."""

DEFAULT_SUBDIVISIONS = 1000
"""Default budget: pieces evaluated per residual component (beyond the first ones)."""

CHUNK = 64
"""Pieces spent on the component with the largest bound before the largest is looked up again."""

GOOD_ENOUGH = 0.25
"""Past ``subdivisions`` pieces in all, refinement stops once ``M`` is within ``1 + GOOD_ENOUGH`` of
the largest value attained (the rest of the budget only serves a looser bound)."""

ROUNDS = 4
"""A round of the diminishing-returns test is ``subdivisions // ROUNDS`` pieces (at least ``CHUNK``)."""

PROJECTED_GOAL = 1.5
"""Past ``subdivisions`` pieces in all, refinement stops after a round once ``M``, projected to the
end of the budget, stays above ``PROJECTED_GOAL`` times the largest value attained (issue 14's goal
for the library models: 1.5 times the sampled supremum).

The projection is a power law, ``M ~ n^-p`` in the pieces ``n`` spent, with ``p`` from the last
round: bisection in ``d`` free coordinates narrows the pieces near the top like ``n^(-1/d)``, and
the law predicted the end of the old, whole budget to within 5 % (the car with 5 trailers: 26.9
projected after 4336 of 8000 pieces, 27.8 reached; the car with 3 trailers 6.7 after 3000 of 6000,
7.01 reached).  So a refinement that cannot get there is stopped early (the car with 5 trailers
after 2500 pieces, the 3-trailer system at its degree-8 point after 1300, where the goal is 30
times away), and one that can is not (the car with 3 trailers: 1.43 times its sampled supremum)."""

CPU_PER_PIECE = 0.02
"""The certificate's CPU time is capped at ``subdivisions * CPU_PER_PIECE`` seconds (20 s by default):
past it, refinement stops after the pass over every component.  A piece costs 0.3 ms (the car) to
6 ms (a generic 12-state system, whose 12 components in 15 variables would take its budget of
12000 pieces to a minute); the time of the process (``time.process_time``), not the wall clock,
so that other jobs on the machine do not change the bound."""

DEFAULT_RTOL = 0.01
"""Refinement stops once the certified bound is within ``1 + DEFAULT_RTOL`` of a value attained at a point."""

SAFE_FRACTION = sp.Rational(3, 4)
"""Default ``rho = min(1, SAFE_FRACTION * admissible bound)``."""


MAX_SCALING_DENOMINATOR = 1000
"""Largest common denominator ``q`` of the weights, ``tau`` and ``eta`` (``a = b^q``): the
Taylor series in ``b`` grow with ``q``."""


def _parameter_substitution(residual, parameter_values) -> dict:
    params = {} if parameter_values is None else dict(parameter_values)
    return {sp.Symbol(str(k)) if isinstance(k, str) else k: _exact(v) for k, v in params.items()}


def residual_certificate(
    residual,
    *,
    rho: object | None = None,
    eta: object | None = None,
    parameter_values: Mapping[sp.Symbol, object] | None = None,
    subdivisions: int = DEFAULT_SUBDIVISIONS,
    cells: int = DEFAULT_CELLS,
    rtol: float = DEFAULT_RTOL,
    progress: bool | None = None,
) -> ResidualCertificate:
    """Certified ``rho, M, eta`` for the residual bound (4).

    Parameters
    ----------
    residual:
        A :class:`designer.symbolic.residual.Residual` (or any object with ``states``, ``inputs``,
        ``components``, ``orders``, ``eta``, ``r``, ``s``, ``tau``; the drift analysis'
        residual qualifies).
    rho:
        Radius of the box ``|z_k|, |v_l| <= rho``.  Default ``min(1, 3/4 of the
        admissible radius)``.  A ``rho`` beyond the admissible radius (a pole of
        ``tan``, a division by zero, ... on the box) raises :class:`SettingsError`.
    eta:
        The exponent of (4), ``0 < eta <= residual.eta`` (default ``residual.eta``).
    parameter_values:
        Numeric values of the model's parameters (``analysis.model.parameter_values``);
        needed when the components contain parameters.
    subdivisions:
        Budget of pieces evaluated (>= 0).  After a short pass over every component the pieces
        go to the component with the largest bound, the one that sets ``M``.  The first
        ``subdivisions`` pieces in all are spent unless ``M`` comes within ``1 + rtol`` of the
        largest value attained; past them refinement stops at ``1 + GOOD_ENOUGH`` (1.25) of
        it, or by diminishing returns (``PROJECTED_GOAL``: when ``M``, projected from the
        last round of ``subdivisions // 4`` pieces to the end of the budget, stays above 1.5
        times it).  The budget: ``subdivisions`` pieces per nonzero component, and
        ``subdivisions * CPU_PER_PIECE`` seconds of CPU time (20 s by default) after the first
        pass over every component.  Spent or not, the bound is rigorous; a larger budget makes
        it tighter, and the result says why the refinement stopped
        (``ResidualCertificate.stopped``).
    cells:
        Number of first pieces of ``alpha``'s range ``[0, 1]`` (1 to 256).
    rtol:
        Refinement of a component stops once its bound is within ``1 + rtol`` of a
        value actually attained (or below the largest value attained by any component,
        which ``M = max_i M_i`` cannot go below).
    progress:
        Show a tqdm bar (pieces evaluated, the component refined, its bound and the value
        attained) on stderr; ``None``: only on a terminal.

    The stage runs within the time budget of :mod:`designer.symbolic._budget` (stage
    ``"certificate"``, ``DESIGNER_BUDGET`` or ``--budget``), and Ctrl-C stops it.

    Returns
    -------
    ResidualCertificate

    Raises
    ------
    SettingsError
        For an invalid ``rho``, ``eta`` or budget, or missing parameter values.
    BudgetExceeded
        If the certificate runs past its time budget.
    VerificationError
        If a lower Taylor coefficient is not zero or the box cannot be bounded.
    """
    started = time.perf_counter()
    cpu_started = time.process_time()
    if not (isinstance(subdivisions, int) and subdivisions >= 0):
        raise SettingsError(f"subdivisions must be a non-negative integer, got {subdivisions!r}.")
    if not (isinstance(cells, int) and 1 <= cells <= 256):
        raise SettingsError(f"cells must be an integer between 1 and 256, got {cells!r}.")
    if not (rtol >= 0):
        raise SettingsError(f"rtol must be non-negative, got {rtol!r}.")
    states = tuple(residual.states)
    inputs = tuple(residual.inputs)
    variables = states + inputs
    weights = [sp.nsimplify(w) for w in residual.r] + [sp.nsimplify(w) for w in residual.s]
    tau = sp.nsimplify(residual.tau)
    subs = _parameter_substitution(residual, parameter_values)
    comps = [_exact(sp.sympify(c).xreplace(subs)) for c in residual.components]
    for c in comps:
        extra = c.free_symbols - set(variables)
        if extra:
            raise SettingsError(
                f"the residual uses {sorted(map(str, extra))} without numeric values; pass "
                "parameter_values=analysis.model.parameter_values."
            )
    margins = [None if o is None else sp.nsimplify(o) - sp.nsimplify(r) - tau for o, r in zip(residual.orders, residual.r)]
    known = [m for m in margins if m is not None]
    margin = min(known) if known else None
    if eta is None:
        eta_q = sp.nsimplify(residual.eta) if residual.eta is not None else sp.Integer(1)
    else:
        eta_q = _positive(eta, "eta", rational=True)
        if margin is not None and eta_q > margin:
            raise SettingsError(
                f"eta = {eta_q} is too large: the largest exponent (4) allows is min_i(order_i - r_i - tau) = "
                f"{margin}, since some R_i(Lambda_a z, Delta_a v) has a nonzero term a^(r_i + tau + {margin}) "
                f"and (4) with a larger eta fails for small a; choose 0 < eta <= {margin}."
            )
    adm = admissible_radius(comps, variables)
    if rho is None:
        if adm.is_finite:
            if adm.bound <= 0:
                raise SettingsError(f"no box around the setpoint keeps the residual analytic: {adm.reason}.")
            cap = sp.Rational(math.floor(float(SAFE_FRACTION * adm.bound) * 1000), 1000)
            rho_q = min(sp.Integer(1), cap) if cap > 0 else SAFE_FRACTION * sp.nsimplify(adm.bound)
        else:
            rho_q = sp.Integer(1)
    else:
        rho_q = _positive(rho, "rho", rational=False)
        if not adm.allows(rho_q):
            raise SettingsError(
                f"rho = {rho_q} is beyond the admissible radius: {adm.reason} (~{float(adm.bound):.6g}); "
                f"the residual is not analytic on the box |z|, |v| <= {rho_q}. Choose a smaller rho."
            )
    # the box actually covered: rho itself, or a rational just above an irrational rho
    rho_f = _fraction_above(rho_q)

    # the scaling a = b^q makes every exponent an integer
    dens = [sp.nsimplify(x).q for x in [*weights, tau, eta_q]]
    q = 1
    for d in dens:
        q = q * int(d) // math.gcd(q, int(d))
    if q > MAX_SCALING_DENOMINATOR:
        raise SettingsError(
            f"the certificate writes a = b^{q} to make the weights, tau and eta integers; a denominator of {q} "
            f"(from tau = {tau}, eta = {eta_q}, weights {list(weights)}) would need Taylor series of that length. "
            f"Choose tau and eta with small denominators (e.g. --tau 0 or 1/2), at most {MAX_SCALING_DENOMINATOR}.",
            field="tau",
        )
    M_list: list[float | None] = [None] * len(comps)
    K_list: list[sp.Rational | None] = [None] * len(comps)
    low_list: list[float | None] = [None] * len(comps)
    jobs = []
    for i, (c, order) in enumerate(zip(comps, residual.orders)):
        if order is None or sp.expand(c) == 0:
            continue
        K = sp.nsimplify(residual.r[i]) + tau + eta_q
        vs = [v for v in variables if v in c.free_symbols]
        ex = [int(q * weights[variables.index(v)]) for v in vs]
        Kb = int(q * K)
        _check_lower_coefficients(c, vs, ex, Kb)
        K_list[i] = K
        jobs.append((i, c, vs, ex, Kb, K))
    if not jobs:
        return _result(rho_q, eta_q, 0.0, M_list, K_list, low_list, cells, subdivisions, adm, subs, 0, residual,
                       time.perf_counter() - started, "")
    from tqdm.auto import tqdm

    bar = tqdm(total=len(jobs) * subdivisions, desc="certificate", unit="box", leave=False,
               disable=None if progress is None else not progress)
    try:
        with time_budget("certificate"):
            workers = {}
            for i, c, vs, ex, Kb, K in jobs:
                check_budget()
                bar.set_postfix_str(f"R{i + 1}: start")
                fn = sp.lambdify(vs, c, modules="numpy")
                w_float = [float(weights[variables.index(v)]) for v in vs]
                found = search_candidates(ratio_function(fn, w_float, float(K)), len(vs), float(rho_f), seed=i,
                                          a_min=A_TRUSTED)
                prefer = [k for k, v in enumerate(vs) if v in inputs]
                roots = _vertex_roots(c, vs, rho_f, prefer)
                w = _ComponentBound(c, vs, ex, Kb, rho_f, roots, cells=cells, tick=bar.update)
                workers[i] = w.start(hints=[(a ** (1 / q), x) for _, x, a in found])
            spent, stopped = _refine(workers, subdivisions, rtol, bar, cpu_started + subdivisions * CPU_PER_PIECE)
            bar.update(max(0, len(workers) * subdivisions - spent))
    finally:
        bar.close()
    evaluations = 0
    for i, w in workers.items():
        M_list[i] = _round_up(w.certified())
        low_list[i] = w.lower
        evaluations += w.evaluations
    M = max(m for m in M_list if m is not None)
    return _result(rho_q, eta_q, M, M_list, K_list, low_list, cells, subdivisions, adm, subs, evaluations, residual,
                   time.perf_counter() - started, stopped)


def _refine(workers: dict, subdivisions: int, rtol: float, bar, cpu_deadline: float) -> tuple[int, str]:
    """Spend the budget of pieces over the components (``residual_certificate``, ``subdivisions``).

    Returns the pieces spent and why refinement stopped before ``M`` came within ``1 + rtol``
    of the largest value attained (``""`` when it did).
    """
    # a short pass over every component, then the pieces where they lower M = max_i M_i: always the
    # component with the largest bound, since the others cannot lower M before it does
    first = min(subdivisions, max(8, subdivisions // 8))
    total = len(workers) * subdivisions
    spent = 0
    for i, w in workers.items():
        bar.set_postfix_str(f"R{i + 1}: M_i <= {w.estimate():.4g}, attained {w.lower:.4g}")
        spent += w.refine(first, rtol, check=check_budget)
    round_len = max(CHUNK, subdivisions // ROUNDS)
    mark: tuple[int, float] | None = None  # (pieces, M) at the start of the current round
    while True:
        target = max(w.lower for w in workers.values())
        i, w = max(workers.items(), key=lambda item: item[1].estimate())
        M = w.estimate()
        if M <= target * (1 + rtol):
            return spent, ""
        ratio = f"M = {M:.4g} is {M / target:.3g} times the largest value attained, {target:.4g}" if target > 0 else (
            f"M = {M:.4g}")
        more = f"a larger subdivisions (now {subdivisions}; --subdivisions N) refines further"
        if not w.heap:
            return spent, (f"stopped refining after {spent} pieces: the pieces of R_{i + 1} are too small to split; "
                           f"{ratio}")
        if spent >= total:
            return spent, (f"stopped refining after {spent} pieces, the whole budget ({subdivisions} per component); "
                           f"{ratio}; {more}")
        if time.process_time() > cpu_deadline:
            return spent, (f"stopped refining after {spent} pieces, at the CPU time budget of {subdivisions} x "
                           f"{1000 * CPU_PER_PIECE:g} ms = {subdivisions * CPU_PER_PIECE:g} s; {ratio}; {more}")
        if spent >= subdivisions:
            if M <= target * (1 + max(rtol, GOOD_ENOUGH)):
                return spent, (f"stopped refining after {spent} pieces: within {1 + GOOD_ENOUGH:g} times the largest "
                               f"value attained ({ratio}); {more}")
            if mark is None or not math.isfinite(mark[1]):
                mark = (spent, M)  # (an unbounded piece is refined until it is bounded; no rate before that)
            elif spent - mark[0] >= round_len:
                power = math.log(mark[1] / M) / math.log(spent / mark[0]) if 0 < M < mark[1] else 0.0
                projected = M * (total / spent) ** -power
                if projected > target * PROJECTED_GOAL:
                    return spent, (f"stopped refining after {spent} pieces, by diminishing returns: the last "
                                   f"{spent - mark[0]} lowered M by {100 * (1 - M / mark[1]):.2g}%, and at that rate "
                                   f"(M ~ pieces^-{power:.2g}) the whole budget of {total} would leave it at about "
                                   f"{projected:.3g}, above {PROJECTED_GOAL:g} times the largest value attained; "
                                   f"{ratio}; {more}")
                mark = (spent, M)
        bar.set_postfix_str(f"R{i + 1}: M_i <= {M:.4g}, attained {target:.4g}")
        step = w.refine(min(CHUNK, total - spent), rtol, target=target, check=check_budget)
        if step == 0:
            # nothing left to split below the target (every piece above it is frozen)
            return spent, f"stopped refining after {spent} pieces: no piece of R_{i + 1} can be split further; {ratio}"
        spent += step


def _result(rho_q, eta_q, M, M_list, K_list, low_list, cells, subdivisions, adm, subs, evaluations, residual,
            seconds, stopped) -> ResidualCertificate:
    method = (
        f"Taylor's theorem in alpha (Lagrange remainder) and centred forms with python-flint arb ball "
        f"arithmetic over alpha in [0, 1] and the box |z_k|, |v_l| <= {rho_q}, by branch and bound (monotonicity "
        f"tests, Hansen's successive mean values, at most {subdivisions} pieces per component); rounded up to {SIGNIFICANT_DIGITS} digits"
    )
    return ResidualCertificate(
        rho=rho_q,
        eta=eta_q,
        M=M,
        components=tuple(M_list),
        exponents=tuple(K_list),
        lower=tuple(low_list),
        method=method,
        box=tuple((v.name, -rho_q, rho_q) for v in (*residual.states, *residual.inputs)),
        admissible=adm,
        parameter_values=tuple(subs.items()),
        evaluations=evaluations,
        residual=residual,
        seconds=seconds,
        stopped=stopped,
    )


def analysis_certificate(analysis, **options) -> ResidualCertificate:
    """:func:`residual_certificate` of ``analysis.residual`` with the model's parameter values.

    Works for the driftless :class:`designer.analysis.Analysis` and for the drift
    analysis alike; ``options`` are passed on (``rho``, ``eta``, ``subdivisions``, ...).
    """
    model = getattr(analysis, "model", None)
    values = options.pop("parameter_values", None)
    if values is None and model is not None:
        values = model.parameter_values
    return residual_certificate(analysis.residual, parameter_values=values, **options)
