"""Whitelist parser: expression strings from a model file to exact SymPy expressions.

User text is never handed to ``eval``, ``exec`` or ``sympify``.  It is parsed by
Python's :mod:`ast` module and translated node by node; only the constructs below
are accepted, everything else raises :class:`~designer.errors.ParseError` with a
message naming the offending piece of text and where it was found.

The text is first brought to Unicode's NFKC form, the form in which Python's parser reads
identifiers anyway (``ℓ`` is ``l``, ``ｐｉ`` is ``pi``), so that every later check sees the
names the expression really uses; superscript and subscript characters are refused, since
that form would silently turn ``x²`` into the name ``x2``.

Accepted
    * integer and decimal literals, converted to exact rationals (``0.1`` -> ``1/10``);
    * declared names (states, inputs, parameters) and the constant ``pi``;
    * ``+ - * / **``, unary ``+``/``-`` and parentheses;
    * calls of the functions in :data:`FUNCTIONS` with positional arguments;
    * real, finite values only (``sqrt(-1)`` and ``exp(exp(1000))`` are refused), numbers
      of a size floating point can work with (:data:`NUMBER_RANGE`, as for parameters), and
      expressions of a size the exact analysis can handle (:data:`MAX_DEGREE`,
      :data:`MAX_TERMS`, :data:`MAX_FUNCTION_DEPTH`).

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
import math
import unicodedata
from types import MappingProxyType
from typing import Callable, Iterable, Mapping

import sympy as sp

from ..errors import ParseError

__all__ = [
    "CONSTANTS",
    "FUNCTIONS",
    "NUMBER_RANGE",
    "RESERVED_NAMES",
    "did_you_mean",
    "exact_number",
    "normalized",
    "script_characters",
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

# Sizes the symbolic stages handle in seconds: the library's models stay far below them
# (degree 1, at most 9 terms, functions nested 1 deep), and beyond them the exact analysis
# takes minutes (cos nested 6 deep: 8 s, 7 deep: a minute; (x+y+theta+1)**40: 9 s).
MAX_DEGREE = 100
"""Largest exponent (numerator or denominator) of a power of a non-number, and largest
polynomial degree of an expression."""

MAX_TERMS = 2000
"""Most terms an expression may have once expanded (counting the arguments of functions);
estimated without expanding it."""

MAX_FUNCTION_DEPTH = 3
"""Deepest nesting of functions (other than ``Abs``) and roots, e.g. ``cos(psi + atan(tan(delta)/2))``
is 3 deep."""

NUMBER_RANGE = (1e-100, 1e100)
"""Magnitudes a nonzero number in a model entry may have, as for a parameter
(:data:`designer.model._model.PARAMETER_RANGE`): exact here, but the certificate and the
controller compute in doubles, where ``1e300 * x`` overflows once squared and ``x / 1e200``
underflows to zero."""

_LIMIT_HINT = (
    "; the exact analysis expands every entry in Taylor series, so its cost grows steeply with the "
    "size: write the entry in a simpler form, or introduce a parameter or a state for a large part"
)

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


def normalized(text: str) -> str:
    """``text`` in Unicode's NFKC form: how Python's parser reads identifiers.

    Declared names and expressions are compared in this form, so that a look-alike
    (``ℓ`` for ``l``, full-width ``ｐｉ`` for ``pi``) means what the parser will read.

    Examples
    --------
    >>> normalized("ℓ"), normalized("ｐｉ"), normalized("θ")
    ('l', 'pi', 'θ')
    """
    return unicodedata.normalize("NFKC", text)


def script_characters(text: str) -> list[str]:
    """The superscript and subscript characters of ``text`` (``²``, ``₁``, ...), which
    NFKC turns into plain digits and letters (``x²`` would become the name ``x2``)."""
    return sorted({c for c in text if unicodedata.decomposition(c).startswith(("<super>", "<sub>"))})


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
        number = _exact_or_fail(value, where, field, entry)
        magnitude = _magnitude(number)
        if magnitude != 0 and not NUMBER_RANGE[0] <= magnitude <= NUMBER_RANGE[1]:
            raise ParseError(
                f"{where}: the number {value!r} is outside the range {NUMBER_RANGE[0]:g} to {NUMBER_RANGE[1]:g} (in "
                "magnitude) that floating point can work with; choose other units.",
                field=field,
                entry=entry,
            )
        return number
    raise ParseError(f"{where}: expected a number or an expression string, got {value!r}.", field=field, entry=entry)


def _shown(number: sp.Expr) -> str:
    """A number for a message: as written when short, else its size (``about 1e+600``)."""
    text = sp.sstr(number)
    if len(text) <= 24:
        return repr(text)
    if number.is_Rational:
        exponent = math.log10(abs(number.p)) - math.log10(number.q)
        return f"{'-' if number < 0 else ''}{10 ** (exponent % 1):.3g}e{math.floor(exponent):+d}"
    return f"{_short(text, 40)} (about {_magnitude(number):.3g} in magnitude)"


def _magnitude(number: sp.Expr) -> float:
    """``|number|`` as a float: ``inf`` beyond floating point, ``0.0`` below it, only for zero exactly."""
    if number.is_Rational:
        if number.p == 0:
            return 0.0
        # from the exact digits: float(10**400) overflows, float(10**-400) would read as zero
        exponent = math.log10(abs(number.p)) - math.log10(number.q)
        return math.inf if exponent > 308 else (math.nextafter(0.0, 1.0) if exponent < -307 else abs(float(number)))
    try:
        value = abs(complex(sp.N(number, 15)))
    except (ArithmeticError, ValueError, TypeError, MemoryError, RecursionError):
        return math.inf
    return value if value != 0 or number.is_zero else math.nextafter(0.0, 1.0)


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
        # the parser reads identifiers in NFKC form: so must the table it looks them up in
        self.names = {normalized(name): symbol for name, symbol in names.items()}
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
        scripts = script_characters(self.text)
        if scripts:
            raise self._error(
                f"superscript or subscript character {scripts[0]!r} (it would read as "
                f"{normalized(scripts[0])!r})",
                "; write powers with ** (x**2) and indices as plain digits (x1)",
            )
        # from here on, the text as Python's parser reads it (one expansion, e.g. a ligature,
        # may lengthen it, hence the second length check)
        self.text = normalized(self.text)
        if len(self.text) > MAX_LENGTH:
            raise self._error(f"expression longer than {MAX_LENGTH} characters after Unicode normalization")
        tree = self._parse()
        if _depth(tree) > MAX_DEPTH:
            raise self._error(f"expression nested more than {MAX_DEPTH} levels deep; simplify or split it")
        result = self._visit(tree.body)
        self._check_size(result)
        if not self.numeric_only:  # numeric values (parameters, settings) have their own ranges
            self._check_magnitudes(result)
        return result

    def _check_magnitudes(self, expr: sp.Expr) -> None:
        """Refuse a number of the expression outside :data:`NUMBER_RANGE` in magnitude.

        The numbers are the largest numeric parts of the tree (``exp(-300)`` as a whole, the
        ``10**300`` of ``sin(10**300*x)``); exponents count too, as in ``x**(10**-200)``.
        """
        stack = [expr]
        while stack:
            node = stack.pop()
            if not node.is_number:
                stack.extend(node.args)
                continue
            magnitude = _magnitude(node)
            if magnitude != 0 and not NUMBER_RANGE[0] <= magnitude <= NUMBER_RANGE[1]:
                raise self._error(
                    f"the number {_shown(node)} is outside the range {NUMBER_RANGE[0]:g} to {NUMBER_RANGE[1]:g} (in "
                    "magnitude) that floating point can work with",
                    "; choose other units (rescale the states or parameters) so that the numbers lie in that range",
                )

    def _check_size(self, expr: sp.Expr) -> None:
        """Refuse expressions beyond :data:`MAX_DEGREE`, :data:`MAX_TERMS`, :data:`MAX_FUNCTION_DEPTH`."""
        size = _Size()
        terms, inner, _, depth = size.measure(expr)
        if size.power is not None:
            power, exponent = size.power
            raise self._error(
                f"the power {_short(str(power), 40)} has the exponent {exponent}; exponents of variables are limited "
                f"to {MAX_DEGREE} (numerator and denominator)",
                _LIMIT_HINT,
            )
        if size.degree is not None:
            raise self._error(f"polynomial degree {size.degree}, above the limit of {MAX_DEGREE}", _LIMIT_HINT)
        if terms + inner > MAX_TERMS:
            count = f"{terms + inner}" if terms + inner < _Size.CAP else f"more than {_Size.CAP}"
            raise self._error(f"about {count} terms once expanded, above the limit of {MAX_TERMS}", _LIMIT_HINT)
        if depth > MAX_FUNCTION_DEPTH:
            raise self._error(
                f"functions nested {depth} deep (roots count as functions), above the limit of {MAX_FUNCTION_DEPTH}",
                _LIMIT_HINT,
            )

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
        if result.has(sp.I):
            shown = _short(str(result), 40) if result.is_number else "with the imaginary unit"
            raise self._error(
                f"complex value {shown}, not a finite real number",
                "; model entries are real (a root or a log of a negative number is complex)",
                node=node,
            )
        new_value = isinstance(node, ast.Call) or (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow))
        if new_value and result.is_number and not result.is_Rational:
            self._check_number(result, node)
        return result

    def _check_number(self, value: sp.Expr, node: ast.AST) -> None:
        """A new numeric value (of a call or a power) must be real and of a size that can be evaluated."""
        if value.is_extended_real is False:
            raise self._error(
                f"complex value {_short(str(value), 40)}, not a finite real number",
                "; model entries are real (a root or a log of a negative number is complex; for the real cube root "
                "of -8 write -8**(1/3))",
                node=node,
            )
        try:
            real, imag = (float(part) for part in sp.N(value, 15).as_real_imag())
        except (ArithmeticError, ValueError, TypeError, MemoryError, RecursionError):
            # OverflowError is an ArithmeticError: mpmath gives up on numbers like exp(exp(exp(1000)))
            real = imag = math.inf
        if not (math.isfinite(real) and math.isfinite(imag)):
            # beyond floating point (about 1.8e308): no controller can compute with it
            raise self._error("number too large (beyond floating point)", node=node)
        if abs(imag) > 1e-12 * max(1.0, abs(real)):
            raise self._error(
                f"complex value {_short(str(value), 40)} (about {real:.6g}{imag:+.6g}i), not a finite real number",
                "; model entries are real (a root or a log of a negative number is complex)",
                node=node,
            )


class _Size:
    """Estimated size of an expression once expanded, found without expanding it.

    ``measure`` gives ``(terms, inner, degree, depth)``: the terms of the expanded sum, the
    terms inside the functions' arguments (counted once each), the polynomial degree, and the
    nesting depth of functions and roots.  The first power or degree over :data:`MAX_DEGREE`
    is recorded in ``power`` or ``degree``.
    """

    CAP = 10**12  # counts stop growing here: the limits are far below

    def __init__(self) -> None:
        self.memo: dict[sp.Basic, tuple[int, int, int, int]] = {}
        self.power: tuple[sp.Expr, sp.Rational] | None = None
        self.degree: int | None = None

    def measure(self, expr: sp.Basic) -> tuple[int, int, int, int]:
        if expr in self.memo:
            return self.memo[expr]
        result = self._measure(expr)
        if result[2] > MAX_DEGREE and self.degree is None:
            self.degree = result[2]
        self.memo[expr] = result
        return result

    def _measure(self, expr: sp.Basic) -> tuple[int, int, int, int]:
        cap = self.CAP
        if not expr.args:
            return 1, 0, 1 if expr.is_Symbol else 0, 0
        if expr.is_number and not expr.has(sp.Function, sp.Pow):
            return 1, 0, 0, 0
        parts = [self.measure(arg) for arg in expr.args]
        inner = min(sum(p[1] for p in parts), cap)
        depth = max(p[3] for p in parts)
        if expr.is_Add:
            return min(sum(p[0] for p in parts), cap), inner, max(p[2] for p in parts), depth
        if expr.is_Mul:
            return min(math.prod(p[0] for p in parts), cap), inner, sum(p[2] for p in parts), depth
        if expr.is_Pow:
            base, exponent = expr.args
            (b_terms, b_inner, b_degree, b_depth), e = parts[0], parts[1]
            if exponent.is_Rational and not base.is_number:
                size = max(abs(exponent.p), exponent.q)
                if size > MAX_DEGREE and self.power is None:
                    self.power = (expr, exponent)
                    return 1, b_inner, 0, b_depth
            if exponent.is_Integer and not base.is_number:
                k = abs(int(exponent))  # a negative power is a fraction: its denominator is expanded too
                terms = math.comb(b_terms + k - 1, k) if b_terms < cap and k <= MAX_DEGREE else cap
                return min(terms, cap), b_inner, k * b_degree, b_depth
            if exponent.is_Integer:
                return 1, b_inner, 0, b_depth
            # a root, or a variable exponent (exp(e log(b)) for the analysis): one opaque term
            inner = min(b_terms + b_inner + e[0] + e[1], cap)
            return 1, inner, 0, max(b_depth, e[3]) + 1
        # a function call: one term, its arguments inside
        inner = min(sum(p[0] + p[1] for p in parts), cap)
        return 1, inner, 0, depth + (0 if isinstance(expr, sp.Abs) else 1)
