"""LaTeX pieces of the proof sketch: text escaping and SymPy expressions broken over lines
so that nothing sticks into the margin (:mod:`designer.products.proof` arranges them)."""

from __future__ import annotations

import re
import unicodedata
from typing import Iterable, Mapping

import sympy as sp

from ._text import latex_powers_of_ten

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


#: Latin-1 letters that inputenc's utf8 cannot set in the document's default (OT1) font encoding.
_NOT_IN_OT1 = frozenset("ÐÞðþ")

#: Capital Greek letters that LaTeX has a command for; the others look like Latin capitals.
_GREEK_CAPITALS = frozenset("GAMMA DELTA THETA LAMBDA XI PI SIGMA UPSILON PHI PSI OMEGA".split())
_GREEK_LATIN = dict(zip("ALPHA BETA EPSILON ZETA ETA IOTA KAPPA MU NU OMICRON RHO TAU CHI".split(), "ABEZHIKMNOPTX"))
_GREEK_SYMBOLS = {
    "GREEK THETA SYMBOL": r"\vartheta",
    "GREEK PHI SYMBOL": r"\phi",
    "GREEK PI SYMBOL": r"\varpi",
    "GREEK RHO SYMBOL": r"\varrho",
    "GREEK KAPPA SYMBOL": r"\varkappa",
    "GREEK LUNATE EPSILON SYMBOL": r"\epsilon",
    "GREEK SMALL LETTER FINAL SIGMA": r"\varsigma",
    # the usual glyphs of U+03B5 and U+03C6 are LaTeX's var forms
    "GREEK SMALL LETTER EPSILON": r"\varepsilon",
    "GREEK SMALL LETTER PHI": r"\varphi",
    "GREEK SMALL LETTER OMICRON": "o",
}


def _greek_math() -> dict[str, str]:
    """Math-mode LaTeX of the Greek letters of Unicode's Greek block: ``θ`` -> ``\\theta``."""
    out = {"ℓ": r"\ell", "ħ": r"\hbar", "ϵ": r"\epsilon"}
    for code in range(0x370, 0x400):
        ch = chr(code)
        name = unicodedata.name(ch, "")
        m = re.fullmatch(r"GREEK (SMALL|CAPITAL) LETTER ([A-Z]+)", name)
        if name in _GREEK_SYMBOLS:
            out[ch] = _GREEK_SYMBOLS[name]
        elif m:
            letter = "LAMBDA" if m.group(2) == "LAMDA" else m.group(2)  # Unicode spells it LAMDA
            if m.group(1) == "SMALL":
                out[ch] = "\\" + letter.lower()
            elif letter in _GREEK_CAPITALS:
                out[ch] = "\\" + letter.capitalize()
            elif letter in _GREEK_LATIN:
                out[ch] = _GREEK_LATIN[letter]
    return out


#: ``θ`` -> ``\theta``: Greek letters (and ``ℓ``, ``ħ``) in math mode.
_GREEK = _greek_math()

#: Runs of more than this many characters without a space get break points (``\allowbreak``).
_LONG_RUN = 40
_BREAK_EVERY = 20


def _text_char(ch: str) -> str:
    """One character of plain text as LaTeX text."""
    if ch in _TEXT_ESCAPES:
        return _TEXT_ESCAPES[ch]
    if ch in _UNICODE_TEXT:
        return _UNICODE_TEXT[ch]
    if ch in _GREEK:
        macro = _GREEK[ch]
        return f"${macro}$" if macro.startswith("\\") else macro
    if ch in "\t\n\r" or ch.isspace():
        return " "  # a newline in a name would end \title's argument at a blank line
    if " " <= ch <= "~":
        return ch
    if ord(ch) < 256 and unicodedata.category(ch).startswith("L") and ch not in _NOT_IN_OT1:
        return ch  # Latin-1 letters: inputenc utf8 handles them
    if unicodedata.category(ch)[0] == "C":
        return ""  # control and format characters (NUL, U+200B, bidi overrides) show nothing
    return f"[U+{ord(ch):04X}]"  # no glyph in the document's fonts: its code point, readable


def tex_escape(text: object) -> str:
    r"""Plain text made safe for LaTeX text mode.

    Special characters are escaped, Greek letters typeset (``θ`` -> ``$\theta$``), Latin-1
    letters kept, control characters dropped, newlines made spaces, and any other character
    written as its code point (``[U+2200]``), for it has no glyph in the document's fonts.
    A word of more than 40 characters gets a break point every 20, so that a long name
    cannot stick into the margin.

    Examples
    --------
    >>> print(tex_escape("50% of $x_1 & #2 {}"))
    50\% of \$x\_1 \& \#2 \{\}
    >>> tex_escape("θ-car\nnext")
    '$\\theta$-car next'
    """
    words = re.split(r"(\s+)", str(text))
    out = []
    for word in words:
        if len(word) > _LONG_RUN and not word.isspace():
            pieces = [word[i : i + _BREAK_EVERY] for i in range(0, len(word), _BREAK_EVERY)]
            out.append(r"\allowbreak{}".join("".join(map(_text_char, p)) for p in pieces))
        else:
            out.append("".join(map(_text_char, word)))
    return "".join(out)


def tex_name(text: object, limit: int = 80) -> str:
    r"""A name (of a model) as LaTeX text, shortened to ``limit`` characters when longer.

    >>> print(tex_name("a" * 100, limit=5))
    aaaaa\ldots{} (100 characters)
    """
    text = str(text)
    if len(text) > limit:
        return tex_escape(text[:limit]) + rf"\ldots{{}} ({len(text)} characters)"
    return tex_escape(text)


def tex_listing(text: str) -> str:
    r"""Plain text for the document's ``lstlisting`` blocks, which read bytes, not characters.

    ASCII passes as it is (listings prints it verbatim); a run of other characters, which
    would break listings' byte-wise reading of UTF-8 (``θ``), is typeset through the escape
    ``(*@ ... @*)`` that the template declares (``escapeinside``).  The text is a SymPy
    expression (identifiers, numbers, operators), which never contains ``@``.  A name longer
    than 40 characters keeps its first 24 and last 12 (``...`` between): listings cannot
    break inside a word, and a line wider than TeX's largest dimension stops pdflatex
    ("Dimension too large").

    >>> print(tex_listing("θ**2 + x"))
    (*@$\theta$@*)**2 + x
    """
    text = re.sub(r"\w{41,}", lambda m: m.group()[:24] + "..." + m.group()[-12:], text)
    return re.sub(r"[^\x20-\x7e]+", lambda m: "(*@" + tex_escape(m.group()) + "@*)", text)


# ---------------------------------------------------------------------------------------
# symbols
# ---------------------------------------------------------------------------------------
#: Symbol names longer than this are shortened in formulas (``\mathrm{first...last}``).
SYMBOL_LIMIT = 24

#: Names that sympy typesets with its conventions (``theta1`` -> ``\theta_{1}``, ``x_dot``).
_CONVENTIONAL = re.compile(r"[A-Za-z]+[0-9]*(?:_[A-Za-z0-9]+)*")

#: Commands sympy's printer may emit for a conventional name, all defined by the document's
#: packages (``\mathscr`` is not: ``xscr`` falls back to ``\mathrm``).
_SAFE_COMMANDS = frozenset(
    {m.lstrip("\\") for m in _GREEK.values() if m.startswith("\\")}
    | set("alpha beta gamma delta epsilon zeta eta theta iota kappa lambda mu nu xi pi rho sigma tau upsilon phi chi "
          "psi omega Gamma Delta Theta Lambda Xi Pi Sigma Upsilon Phi Psi Omega varepsilon varkappa varphi varpi "
          "varrho varsigma vartheta aleph beth daleth ell eth gimel hbar hslash mho wp mathrm mathbf mathcal "
          "mathfrak boldsymbol dot ddot dddot ddddot hat check breve acute grave tilde bar vec mathring left "
          "right langle rangle".split())
)


def _math_text(name: str) -> str:
    r"""The characters of a name inside ``\mathrm{...}``."""
    out = []
    for ch in name:
        if ch.isascii() and ch.isalnum():
            out.append(ch)
        elif ch == "_":
            out.append(r"\_")
        elif ch in _GREEK:
            out.append("{" + _GREEK[ch] + "}")
        else:
            out.append(r"\text{" + _text_char(ch) + "}")
    return "".join(out)


def symbol_tex(name: str) -> str | None:
    r"""Math-mode LaTeX for a symbol's name, or ``None`` where sympy's own printing is safe.

    SymPy prints names by its conventions (``theta1`` -> ``\theta_{1}``) but pastes others
    as they are: ``θ`` (no glyph in math mode), ``_`` and ``__class__`` (stray subscripts
    that do not compile).  Those are written upright, escaped, as ``\mathrm{...}``; a single
    Greek letter with a conventional suffix is spelled out for sympy (``θ1`` as ``theta1``);
    a name longer than :data:`SYMBOL_LIMIT` keeps its first 12 and last 8 characters.

    >>> symbol_tex("theta1") is None
    True
    >>> print(symbol_tex("__class__"), symbol_tex("θ_1"), symbol_tex("_"))
    \mathrm{\_\_class\_\_} \theta_{1} \mathrm{\_}
    """
    if len(name) <= SYMBOL_LIMIT:
        spelled = name
        if name[:1] in _GREEK and _GREEK[name[0]].startswith("\\"):
            spelled = _GREEK[name[0]][1:] + name[1:]
            if name[1:2].isalpha():  # θx: not one Greek letter with a suffix
                spelled = ""
        if _CONVENTIONAL.fullmatch(spelled):
            tex = sp.latex(sp.Symbol(spelled))
            if set(re.findall(r"\\([A-Za-z]+)", tex)) <= _SAFE_COMMANDS:
                return None if spelled == name else tex
        return r"\mathrm{" + _math_text(name) + "}"
    return r"\mathrm{" + _math_text(name[:12]) + r"\ldots " + _math_text(name[-8:]) + "}"


#: The letters the sketch uses for its own quantities, as sympy typesets them: the dimensions
#: ``n, m``, the weights ``r, s`` and ``tau``, the cost's degree ``d`` and ``ell``, the dilation
#: ``alpha, Lambda, Delta``, the bound (4) ``varrho, eta, M, K, R`` (and ``f, beta`` of its
#: argument), the controller's ``N, T, V`` and decrease ratio ``a``, the approximation ``h`` and
#: the model's ``G, D, X``.  A model's name typeset as one of them is set in sans serif
#: (:func:`sketch_letter`): the boat's mass ``m`` is not its number of inputs.
SKETCH_LETTERS = frozenset(
    r"n m r s d a f h M K R N T V G D X \alpha \beta \tau \eta \rho \varrho \ell \Lambda \Delta".split()
)


def sketch_letter(name: str) -> str | None:
    r"""Math-mode LaTeX of a model's name that would read as one of :data:`SKETCH_LETTERS`
    (with its subscript), in sans serif; ``None`` for every other name.

    >>> print(sketch_letter("m"), sketch_letter("alpha1"), sketch_letter("theta"))
    \mathsf{m} \mathsf{alpha}_{1} None
    """
    tex = symbol_tex(name) or sp.latex(sp.Symbol(name))
    found = re.fullmatch(r"(\\[A-Za-z]+|[A-Za-z])(_\{.*\})?", tex)
    if found is None or found.group(1) not in SKETCH_LETTERS:
        return None
    return r"\mathsf{" + found.group(1).lstrip("\\") + "}" + (found.group(2) or "")


def _symbol_names(expr: object) -> dict[sp.Symbol, str]:
    """``symbol_names`` for ``sp.latex``: the symbols of ``expr`` (an expression or a matrix,
    mutable ones included) that need :func:`symbol_tex` or :func:`sketch_letter`.  The
    sketch's own symbols are ``Dummy`` ones (the dilation's ``alpha``) and keep their letter."""
    atoms = getattr(expr, "atoms", None)
    names = {}
    for sym in atoms(sp.Symbol) if atoms is not None else ():
        tex = None if isinstance(sym, sp.Dummy) else sketch_letter(sym.name) or symbol_tex(sym.name)
        if tex is not None:
            names[sym] = tex
    return names


def _tex(expr: object) -> str:
    expr = sp.sympify(expr)
    return latex_powers_of_ten(sp.latex(expr, symbol_names=_symbol_names(expr)))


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
    tex = _tex(symbol)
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
    expr = sp.sympify(expr)
    return sp.latex(expr, symbol_names=_symbol_names(expr) | names)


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
