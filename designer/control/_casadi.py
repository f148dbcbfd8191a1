"""The one SymPy -> CasADi translation.

Everything before this module is pure SymPy and testable without a solver; the
controller, the simulator and the generated code all go through
:func:`to_casadi` / :func:`to_casadi_function`.

The translation walks the expression tree and maps each node onto CasADi
``SX`` operations.  Only a whitelist of functions is supported (the same one the
model parser accepts): ``sin cos tan exp log sqrt atan atan2 sinh cosh tanh Abs``,
powers, ``pi``, ``E``, integers, rationals and floats.  Parameters are replaced by
their exact values (converted to floating point only at the very end).

Examples
--------
>>> import sympy as sp
>>> x, u = sp.symbols("x u")
>>> F = to_casadi_function([x**2 + sp.sin(u)], [[x], [u]], "F")
>>> float(F(3.0, 0.0))
9.0
"""

from __future__ import annotations

from typing import Callable, Mapping, Sequence

import casadi as ca
import sympy as sp

from ..errors import ModelError

__all__ = ["to_casadi", "to_casadi_function", "SUPPORTED_FUNCTIONS"]

#: SymPy function class -> CasADi operation (one argument).
_UNARY: dict[type, Callable[[ca.SX], ca.SX]] = {
    sp.sin: ca.sin,
    sp.cos: ca.cos,
    sp.tan: ca.tan,
    sp.exp: ca.exp,
    sp.log: ca.log,
    sp.atan: ca.atan,
    sp.sinh: ca.sinh,
    sp.cosh: ca.cosh,
    sp.tanh: ca.tanh,
    sp.Abs: ca.fabs,
}

#: Names of the functions the translation accepts (for error messages and docs).
SUPPORTED_FUNCTIONS = tuple(sorted([f.__name__ for f in _UNARY] + ["sqrt", "atan2", "pow"]))


def _pow(base: ca.SX, exponent: sp.Expr, convert: Callable[[sp.Basic], ca.SX]) -> ca.SX:
    if exponent.is_Integer:
        k = int(exponent)
        if k == 0:
            return ca.SX(1.0) + 0 * base
        if k < 0:
            return 1 / _pow(base, -exponent, convert)
        # constpow keeps derivatives exact (k x^(k-1)) and is defined for negative bases.
        return ca.constpow(base, k) if k > 1 else base
    if exponent == sp.Rational(1, 2):
        return ca.sqrt(base)
    if exponent == sp.Rational(-1, 2):
        return 1 / ca.sqrt(base)
    if exponent.is_number:
        return ca.constpow(base, float(exponent))
    return ca.power(base, convert(exponent))


def to_casadi(
    expr: sp.Basic,
    symbols: Mapping[sp.Symbol, ca.SX],
    parameter_values: Mapping[sp.Symbol, sp.Expr] | None = None,
) -> ca.SX:
    """Translate one scalar SymPy expression into a CasADi ``SX`` expression.

    Parameters
    ----------
    expr:
        The expression (scalar).
    symbols:
        SymPy symbol -> CasADi ``SX`` scalar it stands for.
    parameter_values:
        Symbols replaced by numbers before translation (model parameters).

    Raises
    ------
    ModelError
        If the expression uses a symbol that is neither mapped nor a parameter,
        or a function outside the whitelist.
    """
    expr = sp.sympify(expr)
    if parameter_values:
        expr = expr.xreplace(dict(parameter_values))
    cache: dict[sp.Basic, ca.SX] = {}

    def convert(e: sp.Basic) -> ca.SX:
        if e in cache:
            return cache[e]
        out = _convert(e)
        cache[e] = out
        return out

    def _convert(e: sp.Basic) -> ca.SX:
        if e.is_Symbol:
            if e not in symbols:
                raise ModelError(
                    f"the expression uses {e.name!r}, which is neither a state, an input nor a "
                    "parameter with a value; declare it in the model."
                )
            return symbols[e]
        if e.is_Number or e in (sp.pi, sp.E) or (e.is_number and not e.free_symbols and e.is_real and not e.args):
            value = complex(sp.N(e, 20))
            if value.imag != 0:
                raise ModelError(f"the constant {e} is not real.")
            return ca.SX(value.real)
        if isinstance(e, sp.Add):
            args = [convert(a) for a in e.args]
            total = args[0]
            for a in args[1:]:
                total = total + a
            return total
        if isinstance(e, sp.Mul):
            args = [convert(a) for a in e.args]
            prod = args[0]
            for a in args[1:]:
                prod = prod * a
            return prod
        if isinstance(e, sp.Pow):
            return _pow(convert(e.base), e.exp, convert)
        if isinstance(e, sp.atan2):
            return ca.atan2(convert(e.args[0]), convert(e.args[1]))
        if isinstance(e, sp.re):  # SymPy's Abs(exp(x)) = exp(re(x)): the models' variables are real
            return convert(e.args[0])
        if isinstance(e, sp.im):
            return ca.SX(0.0)
        for cls, op in _UNARY.items():
            if isinstance(e, cls):
                return op(convert(e.args[0]))
        if e.is_number:  # e.g. sqrt(2)*pi folded into one node
            return ca.SX(float(sp.N(e, 20)))
        raise ModelError(
            f"cannot translate {type(e).__name__} in {e} to CasADi; supported functions are "
            f"{', '.join(SUPPORTED_FUNCTIONS)}."
        )

    return convert(expr)


def to_casadi_function(
    exprs: sp.Basic | Sequence[sp.Basic],
    inputs_symbols: Sequence[Sequence[sp.Symbol]],
    name: str,
    parameter_values: Mapping[sp.Symbol, sp.Expr] | None = None,
    input_names: Sequence[str] | None = None,
) -> ca.Function:
    """A CasADi ``Function`` evaluating ``exprs``.

    Parameters
    ----------
    exprs:
        One expression, a sequence of expressions, or a SymPy matrix; the output is
        a column vector of the (flattened) entries.
    inputs_symbols:
        One group of symbols per function argument; each group becomes one column
        vector argument (e.g. ``[states, inputs]`` gives ``F(x, u)``).
    name:
        Name of the CasADi function.
    parameter_values:
        Parameters substituted by their values.
    input_names:
        Optional names of the arguments (default ``i0, i1, ...``).
    """
    if isinstance(exprs, sp.MatrixBase):
        items = list(exprs)
    elif isinstance(exprs, (list, tuple)):
        items = list(exprs)
    else:
        items = [exprs]
    args = [ca.SX.sym(f"a{k}", len(group)) for k, group in enumerate(inputs_symbols)]
    symbols: dict[sp.Symbol, ca.SX] = {}
    for arg, group in zip(args, inputs_symbols):
        for i, s in enumerate(group):
            symbols[s] = arg[i]
    out = ca.vertcat(*[to_casadi(e, symbols, parameter_values) for e in items]) if items else ca.SX(0, 1)
    names = list(input_names) if input_names is not None else [f"i{k}" for k in range(len(args))]
    return ca.Function(name, args, [out], names, ["o0"])
