"""The NLP of (6) with its derivatives assembled stage by stage from compiled interval functions.

Multiple shooting couples the stages only through the dynamics gaps
``x_{k+1} - F_x(x_k, u_k)``, and the objective is the sum of the interval costs
``F_q(x_k, u_k)``: the constraint Jacobian is block bidiagonal (identity blocks and
``-dF_x/dz_k``), the Hessian of the Lagrangian block diagonal (one ``(n + m)``-block
per stage, nothing for ``x_N``).  CasADi's automatic differentiation of the NLP finds
the same matrices, but evaluates them through its MX virtual machine, stage by stage;
here the blocks of all ``N`` stages come from one mapped call of a compiled function
and are only placed into the sparse matrices: the car's first solve (``N = 400``) takes
about 40 % less CPU time, with the same iterations and optimal value.

The three compiled functions of one interval are

* ``E(z) -> (x_next, q)``: the interval map (objective and constraints; line search),
* ``S(z) -> (x_next, q, dx_next/dz, dq/dz)``: with first derivatives,
* ``H(z, lam, sigma) -> triu(d^2/dz^2 (sigma q - lam' x_next))``: the stage's block of
  the Hessian of the Lagrangian (the gap is ``x_{k+1} - x_next``, hence the sign),

with ``z = (x_k, u_k)``.  :func:`stage_functions` builds them (SX), :func:`structured_nlp`
assembles the NLP and the options ``grad_f``, ``jac_g``, ``hess_lag`` that hand the
assembled derivatives to ``nlpsol``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

__all__ = ["StructuredNLP", "compiled_stage_functions", "library_functions", "stage_functions", "structured_nlp"]


def stage_functions(F: ca.Function) -> tuple[ca.Function, ca.Function, ca.Function]:
    """``E``, ``S`` and ``H`` (module docstring) of the interval map ``F(x, u) -> (x_next, q)``."""
    n, m = F.size1_in(0), F.size1_in(1)
    z = ca.SX.sym("z", n + m)
    lam = ca.SX.sym("lam", n)
    sigma = ca.SX.sym("sigma")
    xf, qf = F(z[:n], z[n:])
    E = ca.Function("stage_E", [z], [xf, qf], ["z"], ["xf", "qf"])
    S = ca.Function("stage_S", [z], [xf, qf, ca.jacobian(xf, z), ca.gradient(qf, z)],
                    ["z"], ["xf", "qf", "A", "b"])
    H = ca.Function("stage_H", [z, lam, sigma], [ca.triu(ca.hessian(sigma * qf - ca.dot(lam, xf), z)[0])],
                    ["z", "lam", "sigma"], ["H"])
    return E, S, H


def _placed(nrow: int, ncol: int, rows: Sequence[int], cols: Sequence[int], values: ca.MX) -> ca.MX:
    """The sparse ``nrow x ncol`` matrix with ``values[i]`` at ``(rows[i], cols[i])``."""
    sparsity, mapping = ca.Sparsity.triplet(nrow, ncol, list(rows), list(cols), True)
    order = np.empty(sparsity.nnz(), dtype=int)
    order[np.asarray(mapping, dtype=int)] = np.arange(len(rows))
    return ca.MX(sparsity, values[order.tolist()])


@dataclass(frozen=True)
class StructuredNLP:
    """The NLP (6) in the controller's layout and the derivative functions for ``nlpsol``.

    ``nlp`` has the entries ``x`` (``x0, u0, ..., x_N``), ``p`` (the measured state and the
    objective's scale), ``f`` and ``g`` (per stage the dynamics gap; the initial-state
    constraint after the first gap); ``options`` holds ``grad_f``, ``jac_g`` and ``hess_lag``.
    ``cost`` is the unscaled objective (a function of ``x`` only).
    """

    nlp: dict
    options: dict
    cost: ca.Function


def structured_nlp(
    E: ca.Function, S: ca.Function, H: ca.Function, n: int, m: int, N: int, scaled: bool = False
) -> StructuredNLP:
    """The NLP of ``N`` intervals from the (compiled) stage functions of :func:`stage_functions`.

    With ``scaled`` the NLP's variables are the plan divided by ``n + m`` sizes, a parameter
    after the objective's scale (``variable_scaling = "dilation"``): the stage functions are
    called at ``z = d z~``, each gap is divided by its state's size, and the derivative
    blocks are scaled accordingly (``A`` by ``d_j / d_i``, ``b`` by ``d``, ``H`` by
    ``d_i d_j``, the gaps' multipliers divided by their sizes inside ``H``).  ``cost`` then
    takes the sizes as its second argument.
    """
    nz = n + m
    nw = N * nz + n
    w = ca.MX.sym("w", nw)
    p = ca.MX.sym("p", n + 1 + (nz if scaled else 0))
    x_init, scale = p[:n], p[n]
    d = p[n + 1:] if scaled else None
    Z = ca.reshape(w[: N * nz], nz, N)
    x_end = w[N * nz:]
    X_next = ca.horzcat(ca.reshape(w[nz: N * nz], nz, N - 1)[:n, :], x_end) if N > 1 else x_end
    Zs = Z if d is None else ca.repmat(d, 1, N) * Z  # the stages in the model's units
    per_size = (lambda M: M) if d is None else (lambda M: M / ca.repmat(d[:n], 1, M.shape[1]))

    def gaps(XF: ca.MX) -> ca.MX:
        G = X_next - per_size(XF)
        return ca.vertcat(G[:, 0], Z[:n, 0] - per_size(x_init), ca.vec(G[:, 1:]))

    XF, QF = E.map(N)(Zs)
    J = ca.sum2(QF)
    nlp = {"x": w, "p": p, "f": scale * J, "g": gaps(XF)}
    ng = N * n + n

    # the derivative functions return f and g from S's own x_next and q (one mapped call each)
    XF, QF, A, b = S.map(N)(Zs)
    f_S, g_S = scale * ca.sum2(QF), gaps(XF)
    grad = ca.vertcat(ca.vec(scale * (b if d is None else ca.repmat(d, 1, N) * b)), ca.MX.zeros(n))

    # Jacobian of the gaps: +I at x_{k+1}, -A_k at z_k (row block of stage k: 0 for k = 0,
    # then n + k n, after the initial-state block); +I at x_0 for the initial state.
    a_rows, a_cols = S.sparsity_out(2).get_triplet()
    rows, cols, source = [], [], []
    for k in range(N):
        r0 = 0 if k == 0 else n + k * n
        rows += [r0 + i for i in range(n)]
        cols += [(k + 1) * nz + i for i in range(n)]
        source += [0] * n
        rows += [r0 + i for i in a_rows]
        cols += [k * nz + j for j in a_cols]
        source += [1 + k * len(a_rows) + e for e in range(len(a_rows))]
    rows += [n + i for i in range(n)]
    cols += list(range(n))
    source += [0] * n
    a_values = ca.vec(A.nz[:])
    if d is not None and a_rows:
        a_values = a_values * ca.repmat(d[list(a_cols)] / d[list(a_rows)], N, 1)
    values = ca.vertcat(ca.MX.ones(1), -a_values)
    jac = _placed(ng, nw, rows, cols, values[source])

    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", ng)
    lam_gaps = ca.horzcat(lam_g[:n], ca.reshape(lam_g[2 * n:], n, N - 1)) if N > 1 else lam_g[:n]
    blocks = H.map(N)(Zs, per_size(lam_gaps), lam_f * scale)
    h_rows, h_cols = H.sparsity_out(0).get_triplet()
    per = len(h_rows)
    h_values = ca.vec(blocks.nz[:])
    if d is not None and per:
        h_values = h_values * ca.repmat(d[list(h_rows)] * d[list(h_cols)], N, 1)
    hess = _placed(
        nw, nw,
        [k * nz + i for k in range(N) for i in h_rows],
        [k * nz + j for k in range(N) for j in h_cols],
        h_values,
    ) if per else ca.MX(nw, nw)

    options = {
        "grad_f": ca.Function("nlp_grad_f", [w, p], [f_S, grad], ["x", "p"], ["f", "grad"]),
        "jac_g": ca.Function("nlp_jac_g", [w, p], [g_S, jac], ["x", "p"], ["g", "jac"]),
        "hess_lag": ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"], ["hess"]),
    }
    if d is None:
        cost = ca.Function("J", [w], [J])
    else:
        sizes = ca.MX.sym("sizes", nz)
        cost = ca.Function("J", [w, sizes], [ca.Function("J", [w, p], [J])(w, ca.vertcat(ca.MX.zeros(n + 1), sizes))])
    return StructuredNLP(nlp=nlp, options=options, cost=cost)


def library_functions(F: ca.Function) -> list[ca.Function]:
    """What a library of the stage functions of ``F`` holds: ``E``, ``S``, ``H``, and ``E``'s
    reverse derivative under the name CasADi looks up (``adj1_stage_E``), which the solver's
    final multipliers (``lam_p``) take through ``E``.  The C controller compiles the same list."""
    E, S, H = stage_functions(F)
    return [E, S, H, E.reverse(1)]


def compiled_stage_functions(F: ca.Function) -> tuple[ca.Function, ca.Function, ca.Function]:
    """:func:`stage_functions` of ``F`` compiled to C in one library (gcc, interruptible).

    :func:`structured_nlp` hands the solver the derivatives of its iterations, assembled
    from ``S`` and ``H``; only ``E``'s reverse derivative is compiled besides.
    """
    from ._transcription import compiled_library

    # -O1 keeps the compile of the long straight-line code of the Hessian blocks short
    E, S, H, _ = compiled_library(library_functions(F), f"{F.name()}_stages", optimization="-O1")
    return E, S, H
