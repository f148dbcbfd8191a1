"""LaTeX pieces of the proof sketch: text escaping and SymPy expressions broken over lines
so that nothing sticks into the margin (:mod:`designer.products.proof` arranges them)."""

from __future__ import annotations

import re
import unicodedata
from typing import Iterable, Mapping

import sympy as sp

#: Width of a line of mathematics, in visible characters, before it is broken.
LINE_WIDTH = 60


# ---------------------------------------------------------------------------------------
# LaTeX pieces
# ---------------------------------------------------------------------------------------
_TEXT_ESCAPES = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "<": r"\textless{}",
    ">": r"\textgreater{}",
    "|": r"\textbar{}",
}
_UNICODE_TEXT = {
    "≤": r"$\leq$",
    "≥": r"$\geq$",
    "−": "-",
    "–": "--",
    "—": "---",
    "×": r"$\times$",
    "·": r"$\cdot$",
    "’": "'",
    "‘": "`",
    "“": "``",
    "”": "''",
    "°": r"$^\circ$",
    "π": r"$\pi$",
    "θ": r"$\theta$",
    "φ": r"$\varphi$",
    "α": r"$\alpha$",
    "ρ": r"$\rho$",
    "η": r"$\eta$",
}


def tex_escape(text: object) -> str:
    """Plain text made safe for LaTeX (special characters, non-Latin-1 symbols)."""
    out = []
    for ch in str(text):
        if ch in _TEXT_ESCAPES:
            out.append(_TEXT_ESCAPES[ch])
        elif ch in _UNICODE_TEXT:
            out.append(_UNICODE_TEXT[ch])
        elif ord(ch) < 128:
            out.append(ch)
        elif ord(ch) < 256 and unicodedata.category(ch).startswith("L"):
            out.append(ch)  # Latin-1 letters: inputenc utf8 handles them
        else:
            out.append("?")
    return "".join(out)


def _tex(expr: object) -> str:
    return sp.latex(sp.sympify(expr))


def _signed_terms(expr: sp.Expr) -> list[tuple[str, sp.Expr]]:
    """The terms of a sum as ``(sign, term)`` with ``term`` free of a leading minus."""
    expr = sp.sympify(expr)
    out = []
    for t in expr.as_ordered_terms() if expr.is_Add else [expr]:
        out.append(("-", -t) if t.could_extract_minus_sign() else ("+", t))
    return out


def _factor_pieces(term: sp.Expr) -> list[str]:
    """The LaTeX of a product as pieces to put on separate lines if it is too long.

    Symbols, numbers and their powers stay together in front (``\\frac{v_1}{d_2}``);
    every other factor (a function, a sum in parentheses) is one piece of its own.
    """
    term = sp.sympify(term)
    if not term.is_Mul:
        return [_tex(term)]
    simple, other = [], []
    for f in term.as_ordered_factors():
        base = f.base if f.is_Pow else f
        (simple if base.is_Atom else other).append(f)
    if len(other) < 2 and not simple:
        return [_tex(term)]
    pieces = [_tex(sp.Mul(*simple))] if simple else []
    for f in other:
        pieces.append(rf"\left({_tex(f)}\right)" if f.is_Add else _tex(f))
    return pieces


def _visible_length(tex: str) -> int:
    """A rough count of the characters ``tex`` shows (commands count as one, scripts as half)."""
    tex = re.sub(r"\\(left|right|quad|qquad|,|;)", "", tex)
    tex = re.sub(r"\\(sin|cos|tan|exp|log|atan|sinh|cosh|tanh|operatorname\{[^{}]*\})(?![A-Za-z])", "xxx", tex)
    tex = re.sub(r"\\[A-Za-z]+", "x", tex)
    scripts = len(re.findall(r"[_^]\{[^{}]*\}", tex))
    return len(re.sub(r"[{}_^ ]", "", tex)) - scripts // 2


def _lines(expr: object, width: int = LINE_WIDTH) -> list[str]:
    """The LaTeX of ``expr`` cut into lines of about ``width`` visible characters.

    Sums are cut between terms; a term that is too long by itself is cut between the
    factors of its product (continued with ``\\cdot``).  A single factor is never cut.
    """
    expr = sp.sympify(expr)
    if _visible_length(_tex(expr)) <= width:
        return [_tex(expr)]
    lines: list[str] = []
    current = ""

    def put(piece: str, wrapped: str) -> None:
        nonlocal current
        if current and _visible_length(current) + _visible_length(piece) > width:
            lines.append(current)
            current = wrapped
        else:
            current = f"{current} {piece}".strip()

    for i, (sign, term) in enumerate(_signed_terms(expr)):
        prefix = ("-" if sign == "-" else "") if i == 0 else f"{sign} "
        whole = _tex(term)
        if _visible_length(whole) <= width:
            put(prefix + whole, prefix + whole)
            continue
        for k, piece in enumerate(_factor_pieces(term)):
            if k == 0:
                put(prefix + piece, prefix + piece)
            else:
                put(piece, r"\cdot " + piece)
    lines.append(current)
    return lines


def _rows(lhs: str, expr: object, rel: str = "=") -> list[str]:
    """Rows for an ``align*``: ``lhs &= line1``, ``&\\quad line2``, ..."""
    lines = _lines(expr)
    rows = [f"{lhs} &{rel} {lines[0]}"]
    rows += [f"&\\qquad {ln}" for ln in lines[1:]]
    return rows


def _dot(symbol: object) -> str:
    """``\\dot`` over the base of a symbol: ``z_{1}`` -> ``\\dot{z}_{1}``."""
    tex = sp.latex(symbol)
    m = re.fullmatch(r"(\\?[A-Za-z]+)(_.*)?", tex)
    if m:
        return rf"\dot{{{m.group(1)}}}{m.group(2) or ''}"
    return rf"\dot{{{tex}}}"


def _vector(items: Iterable[object]) -> str:
    """A column vector; strings are taken as LaTeX already."""
    body = r" \\ ".join(x if isinstance(x, str) else _tex(x) for x in items)
    return r"\begin{bmatrix} " + body + r" \end{bmatrix}"


def _tuple(items: Iterable[object]) -> str:
    """``(a, b, c)``: sized parentheses around fractions, else plain ones that may break after a comma."""
    parts = [_tex(x) for x in items]
    if any(r"\frac" in p for p in parts):
        return r"\left(" + ", ".join(parts) + r"\right)"
    return "(" + r",\allowbreak ".join(parts) + ")"


def _plain_tuple(items: Iterable[object]) -> str:
    return "(" + ", ".join(str(x) for x in items) + ")"


def _frame_label(label: str) -> str:
    """``[X1,[X1,X2]]`` -> ``[X_{1}, [X_{1}, X_{2}]]``."""
    return re.sub(r"X(\d+)", r"X_{\1}", label).replace(",", ", ")


def _number(x: object) -> str:
    x = sp.sympify(x)
    if x.is_Rational or x.is_number and x.free_symbols == set() and not x.is_Float:
        return _tex(x)
    return f"{float(x):.6g}"


def _dilated_latex(expr: sp.Expr, weights: Mapping[sp.Symbol, object]) -> str:
    """``expr`` with each variable ``x`` written as ``(alpha^w x)`` (not simplified)."""
    names = {}
    for v, w in weights.items():
        w = sp.sympify(w)
        power = r"\alpha" if w == 1 else rf"\alpha^{{{_tex(w)}}}"
        names[v] = rf"\left({power} {_tex(v)}\right)"
    return sp.latex(sp.sympify(expr), symbol_names=names)


def _alpha_power(p: object) -> str:
    p = sp.sympify(p)
    if p == 0:
        return ""
    if p == 1:
        return r"\alpha"
    return rf"\alpha^{{{_tex(p)}}}"


# ---------------------------------------------------------------------------------------
# the context of the template
# ---------------------------------------------------------------------------------------
