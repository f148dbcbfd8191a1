"""Whitelist parser: expression strings from a model file to exact SymPy expressions.

User text is never handed to ``eval``, ``exec`` or ``sympify``.  It is parsed by
Python's :mod:`ast` module and translated node by node; only the constructs below
are accepted, everything else raises :class:`~designer.errors.ParseError` with a
message naming the offending piece of text and where it was found.

Accepted
    * integer and decimal literals, converted to exact rationals (``0.1`` -> ``1/10``);
    * declared names (states, inputs, parameters) and the constant ``pi``;
    * ``+ - * / **``, unary ``+``/``-`` and parentheses;
    * calls of the functions in :data:`FUNCTIONS` with positional arguments.

Examples
--------
>>> import sympy as sp
>>> theta, l = sp.symbols("theta l")
>>> parse_expression("tan(theta)/l", {"theta": theta, "l": l}, where="G[3][1]")
tan(theta)/l
>>> parse_number("pi/6", where="setpoint 'phi'")
pi/6
"""

from __future__ import annotations

import ast
import difflib
from types import MappingProxyType
from typing import Callable, Iterable, Mapping

import sympy as sp

from ..errors import ParseError

__all__ = [
    "CONSTANTS",
    "FUNCTIONS",
    "RESERVED_NAMES",
    "did_you_mean",
    "exact_number",
    "parse_expression",
    "parse_number",
    "parse_value",
]

#: Functions a model file may call: name -> (SymPy function, number of arguments).
FUNCTIONS: Mapping[str, tuple[Callable[..., sp.Expr], int]] = MappingProxyType(
    {
        "sin": (sp.sin, 1),
        "cos": (sp.cos, 1),
        "tan": (sp.tan, 1),
        "exp": (sp.exp, 1),
        "log": (sp.log, 1),
        "sqrt": (sp.sqrt, 1),
        "atan": (sp.atan, 1),
        "atan2": (sp.atan2, 2),
        "sinh": (sp.sinh, 1),
        "cosh": (sp.cosh, 1),
        "tanh": (sp.tanh, 1),
        "Abs": (sp.Abs, 1),
        "abs": (sp.Abs, 1),
    }
)

#: Named constants a model file may use.
CONSTANTS: Mapping[str, sp.Expr] = MappingProxyType({"pi": sp.pi})

#: Names a model cannot declare, because expressions already give them a meaning.
RESERVED_NAMES: frozenset[str] = frozenset(FUNCTIONS) | frozenset(CONSTANTS)

MAX_LENGTH = 10_000
"""Longest accepted expression, in characters."""

MAX_DEPTH = 200
"""Deepest accepted nesting of the syntax tree (Python's own limit for parentheses)."""

MAX_EXPONENT = 1000
"""Largest absolute numeric exponent accepted in ``a ** b``."""

MAX_BITS = 100_000
"""Largest exact rational a power of numbers may produce, in bits of numerator or denominator."""

_OPERATORS: Mapping[type, Callable[[sp.Expr, sp.Expr], sp.Expr]] = MappingProxyType(
    {
        ast.Add: lambda a, b: a + b,
        ast.Sub: lambda a, b: a - b,
        ast.Mult: lambda a, b: a * b,
        ast.Div: lambda a, b: a / b,
        ast.Pow: lambda a, b: a**b,
    }
)

_OPERATOR_SYMBOLS: Mapping[type, str] = MappingProxyType(
    {
        ast.FloorDiv: "//",
        ast.Mod: "%",
        ast.MatMult: "@",
        ast.BitXor: "^",
        ast.BitAnd: "&",
        ast.BitOr: "|",
        ast.LShift: "<<",
        ast.RShift: ">>",
        ast.Not: "not",
        ast.Invert: "~",
    }
)

_REFUSED: Mapping[type, str] = MappingProxyType(
    {
        ast.Attribute: "attribute access is not allowed",
        ast.Subscript: "subscripts (indexing) are not allowed",
        ast.Lambda: "lambda expressions are not allowed",
        ast.Compare: "comparisons are not allowed",
        ast.BoolOp: "'and'/'or' are not allowed",
        ast.IfExp: "conditional expressions are not allowed",
        ast.NamedExpr: "assignments (:=) are not allowed",
        ast.Starred: "starred arguments are not allowed",
        ast.List: "lists are not allowed",
        ast.Tuple: "tuples are not allowed",
        ast.Set: "sets are not allowed",
        ast.Dict: "dicts are not allowed",
        ast.ListComp: "comprehensions are not allowed",
        ast.SetComp: "comprehensions are not allowed",
        ast.DictComp: "comprehensions are not allowed",
        ast.GeneratorExp: "comprehensions are not allowed",
        ast.JoinedStr: "strings are not allowed",
        ast.Await: "'await' is not allowed",
        ast.Yield: "'yield' is not allowed",
        ast.YieldFrom: "'yield' is not allowed",
    }
)


def did_you_mean(word: str, options: Iterable[str]) -> str:
    """A hint naming the option closest to a misspelt ``word``, or ``""``.

    Parameters
    ----------
    word:
        What the user wrote.
    options:
        What would have been accepted.

    Returns
    -------
    str
        ``" (did you mean 'theta'?)"`` or the empty string.

    Examples
    --------
    >>> did_you_mean("thta", ["x", "theta"])
    " (did you mean 'theta'?)"
    >>> did_you_mean("g", ["G"])
    " (did you mean 'G'?)"
    """
    options = list(options)
    same_but_case = [option for option in options if option.lower() == word.lower()]
    close = same_but_case or difflib.get_close_matches(word, options, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def exact_number(value: int | float) -> sp.Rational:
    """Convert a Python number to an exact SymPy rational.

    Floats go through their shortest decimal representation, so ``0.1`` becomes
    ``1/10`` rather than the binary fraction nearest to it.

    Parameters
    ----------
    value:
        An ``int`` or a finite ``float`` (not a ``bool``).

    Returns
    -------
    sympy.Rational

    Raises
    ------
    ParseError
        For ``bool``, ``nan`` and infinities.

    Examples
    --------
    >>> exact_number(0.1)
    1/10
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParseError(f"{value!r} is not a number.")
    if isinstance(value, int):
        return sp.Integer(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise ParseError(f"{value!r} is not a finite number.")
    return sp.Rational(repr(value))


def parse_expression(
    text: str, names: Mapping[str, sp.Symbol], *, where: str, field: str | None = None, entry: str | None = None
) -> sp.Expr:
    """Parse one expression string into an exact SymPy expression.

    Parameters
    ----------
    text:
        The expression, e.g. ``"tan(phi)/l"``.
    names:
        The declared names and their symbols; any other name is refused.
    where:
        Where the text comes from (e.g. ``"G[3][1]"``), quoted in error messages.
    field, entry:
        The same place for programs (e.g. ``"G"`` and ``"row 3, column 1"``), stored on the
        :class:`ParseError` as its ``field`` and ``entry``.

    Returns
    -------
    sympy.Expr

    Raises
    ------
    ParseError
        For syntax errors and for anything outside the whitelist (unknown names or
        functions, attribute access, subscripts, strings, comparisons, lambdas, ...),
        and for numeric results that are undefined (``1/0``) or too large.

    Examples
    --------
    >>> import sympy as sp
    >>> x = sp.Symbol("x")
    >>> parse_expression("0.5*x**2", {"x": x}, where="f[1]")
    x**2/2
    """
    return _Translator(text, names, where, numeric_only=False, field=field, entry=entry).run()


def parse_number(value: object, *, where: str, field: str | None = None, entry: str | None = None) -> sp.Expr:
    """Parse a numeric constant: a number or a numeric expression such as ``"pi/6"``.

    Parameters
    ----------
    value:
        An ``int``, ``float`` or string; strings may use ``pi`` and the functions of
        :data:`FUNCTIONS` but no names.
    where:
        What the value is (e.g. ``"parameter 'l'"``), quoted in error messages.
    field, entry:
        The same for programs (e.g. ``"parameters"`` and ``"l"``), stored on the
        :class:`ParseError`.

    Returns
    -------
    sympy.Expr
        An exact, finite, real number.

    Raises
    ------
    ParseError
        If the value is not numeric (a name, a boolean, a list, ...), not real, or
        not finite.

    Examples
    --------
    >>> parse_number("sqrt(2)/2", where="setpoint 'theta'")
    sqrt(2)/2
    """
    if isinstance(value, str):
        number = _Translator(value, {}, where, numeric_only=True, field=field, entry=entry).run()
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        number = _exact_or_fail(value, where, field, entry)
    else:
        raise ParseError(
            f"{where}: non-numeric value {value!r}; give a number or a numeric expression such as \"pi/6\".",
            field=field,
            entry=entry,
        )
    if not (number.is_real and number.is_finite):
        raise ParseError(
            f"{where}: {value!r} is not a finite real number (it evaluates to {number}).", field=field, entry=entry
        )
    return number


def parse_value(
    value: object, names: Mapping[str, sp.Symbol], *, where: str, field: str | None = None, entry: str | None = None
) -> sp.Expr:
    """Parse one matrix or vector entry, which may be a number or an expression string.

    Parameters
    ----------
    value:
        ``int``, ``float`` or expression string.
    names:
        The declared names and their symbols.
    where:
        Where the value comes from, quoted in error messages.
    field, entry:
        As for :func:`parse_expression`.

    Returns
    -------
    sympy.Expr

    Raises
    ------
    ParseError
        If the value is neither a number nor a string, or the string is refused by
        :func:`parse_expression`.
    """
    if isinstance(value, str):
        return parse_expression(value, names, where=where, field=field, entry=entry)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return _exact_or_fail(value, where, field, entry)
    raise ParseError(f"{where}: expected a number or an expression string, got {value!r}.", field=field, entry=entry)


def _exact_or_fail(value: int | float, where: str, field: str | None, entry: str | None) -> sp.Rational:
    try:
        return exact_number(value)
    except ParseError as exc:
        raise ParseError(f"{where}: {exc}", field=field, entry=entry) from None


def _short(text: str, limit: int = 80) -> str:
    """``repr`` of ``text``, shortened for messages."""
    return repr(text if len(text) <= limit else text[: limit - 3] + "...")


def _depth(tree: ast.AST) -> int:
    """Depth of a syntax tree, computed without recursion."""
    deepest, stack = 0, [(tree, 1)]
    while stack:
        node, level = stack.pop()
        deepest = max(deepest, level)
        stack.extend((child, level + 1) for child in ast.iter_child_nodes(node))
    return deepest


class _Translator:
    """Translate one parsed expression into SymPy, refusing whatever is not whitelisted."""

    def __init__(
        self,
        text: object,
        names: Mapping[str, sp.Symbol],
        where: str,
        *,
        numeric_only: bool,
        field: str | None = None,
        entry: str | None = None,
    ) -> None:
        self.text = text
        self.names = names
        self.where = where
        self.numeric_only = numeric_only
        self.field = field
        self.entry = entry
        self.handlers: dict[type, Callable[[ast.AST], sp.Expr]] = {
            ast.Constant: self._constant,
            ast.Name: self._name,
            ast.BinOp: self._binop,
            ast.UnaryOp: self._unaryop,
            ast.Call: self._call,
        }

    def run(self) -> sp.Expr:
        """Parse and translate the whole text."""
        if not isinstance(self.text, str):
            raise self._error(f"expected an expression string, got {self.text!r}")
        if not self.text.strip():
            raise self._error("empty expression")
        if len(self.text) > MAX_LENGTH:
            raise self._error(f"expression longer than {MAX_LENGTH} characters")
        tree = self._parse()
        if _depth(tree) > MAX_DEPTH:
            raise self._error(f"expression nested more than {MAX_DEPTH} levels deep; simplify or split it")
        return self._visit(tree.body)

    def _parse(self) -> ast.Expression:
        try:
            return ast.parse(self.text.strip(), mode="eval")
        except SyntaxError as exc:
            column = f" at column {exc.offset}" if exc.offset else ""
            raise self._error(f"syntax error{column} ({exc.msg})") from None
        except (ValueError, MemoryError, RecursionError) as exc:
            raise self._error(f"cannot parse ({type(exc).__name__})") from None

    def _error(self, problem: str, hint: str = "", node: ast.AST | None = None) -> ParseError:
        """A :class:`ParseError` saying where, what, in which piece of text, and how to fix it."""
        prefix = f"{self.where}: " if self.where else ""
        if not isinstance(self.text, str):
            return ParseError(f"{prefix}{problem}{hint}.", field=self.field, entry=self.entry)
        segment = ast.get_source_segment(self.text.strip(), node) if node is not None else None
        if segment is not None and segment != self.text.strip():
            problem = f"{problem} ({_short(segment)})"
        return ParseError(f"{prefix}{problem} in {_short(self.text)}{hint}.", field=self.field, entry=self.entry)

    def _visit(self, node: ast.AST) -> sp.Expr:
        handler = self.handlers.get(type(node))
        if handler is None:
            problem = _REFUSED.get(type(node), f"{type(node).__name__} is not allowed")
            raise self._error(problem, node=node)
        return handler(node)

    def _constant(self, node: ast.Constant) -> sp.Expr:
        value = node.value
        if isinstance(value, str):
            raise self._error("strings are not allowed", node=node)
        if isinstance(value, complex):
            raise self._error("complex numbers are not allowed", node=node)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self._error(f"{value!r} is not a number")
        if isinstance(value, float) and value in (float("inf"), float("-inf")):
            raise self._error("number too large", node=node)
        return exact_number(value)

    def _name(self, node: ast.Name) -> sp.Expr:
        if node.id in self.names:
            return self.names[node.id]
        if node.id in CONSTANTS:
            return CONSTANTS[node.id]
        if node.id in FUNCTIONS:
            raise self._error(f"function {node.id!r} used without arguments", f"; call it, e.g. {node.id}(x)")
        if self.numeric_only:
            raise self._error(
                f"non-numeric value: {node.id!r} is a name",
                "; only numbers, pi and the allowed functions may appear here",
            )
        declared = ", ".join(self.names) or "none"
        suggestion = did_you_mean(node.id, self.names)
        raise self._error(f"unknown name {node.id!r}{suggestion}", f"; declared names are {declared}")

    def _binop(self, node: ast.BinOp) -> sp.Expr:
        operator = _OPERATORS.get(type(node.op))
        if operator is None:
            symbol = _OPERATOR_SYMBOLS.get(type(node.op), type(node.op).__name__)
            hint = "; use ** for powers" if isinstance(node.op, ast.BitXor) else ""
            raise self._error(f"operator {symbol!r} is not supported", hint)
        left, right = self._visit(node.left), self._visit(node.right)
        if isinstance(node.op, ast.Pow):
            self._check_power(left, right, node)
        return self._checked(operator(left, right), node)

    def _check_power(self, base: sp.Expr, exponent: sp.Expr, node: ast.AST) -> None:
        if not (exponent.is_Rational and base.is_number):
            return
        size = abs(exponent.p)
        if base.is_Rational:
            size *= max(base.p.bit_length(), base.q.bit_length(), 1)
        else:
            size *= MAX_BITS // MAX_EXPONENT
        if abs(exponent.p) > MAX_EXPONENT or size > MAX_BITS:
            raise self._error("number too large", node=node)

    def _unaryop(self, node: ast.UnaryOp) -> sp.Expr:
        if isinstance(node.op, ast.USub):
            return -self._visit(node.operand)
        if isinstance(node.op, ast.UAdd):
            return self._visit(node.operand)
        symbol = _OPERATOR_SYMBOLS.get(type(node.op), type(node.op).__name__)
        raise self._error(f"operator {symbol!r} is not supported")

    def _call(self, node: ast.Call) -> sp.Expr:
        allowed = f"; allowed functions are {', '.join(sorted(FUNCTIONS, key=str.lower))}"
        if not isinstance(node.func, ast.Name):
            raise self._error("only whitelisted functions may be called, by name", allowed, node=node)
        name = node.func.id
        if name not in FUNCTIONS:
            raise self._error(f"unsupported function {name!r}", allowed)
        if node.keywords:
            raise self._error("keyword arguments are not allowed", node=node)
        function, arity = FUNCTIONS[name]
        if len(node.args) != arity:
            plural = "argument" if arity == 1 else "arguments"
            raise self._error(f"{name}() takes {arity} {plural}, got {len(node.args)}")
        args = [self._visit(arg) for arg in node.args]
        return self._checked(function(*args), node)

    def _checked(self, result: sp.Expr, node: ast.AST) -> sp.Expr:
        if result.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
            raise self._error("undefined value (division by zero or a pole)", node=node)
        return result
