"""What the form of :mod:`designer.widgets` reads and shows, without ipywidgets: its entries
split and checked (raising :class:`~designer.errors.FieldError` for the field at fault), the
analysis of a design as HTML lines with LaTeX, a figure as an ``Output`` widget's image, and
whether the kernel is handling a click in the browser or a cell's code."""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import sympy as sp

from .errors import DesignerError, DomainError, FieldError, NotBracketGenerating


@dataclass(frozen=True)
class Entries:
    """What the form holds, read and checked: the model and the settings of its design."""

    model: Any
    settings: Any


#: The form's fields: key -> (label, placeholder, multi-line).
FIELDS: Mapping[str, tuple[str, str, bool]] = {
    "name": ("Name", "my vehicle", False),
    "states": ("States", "x, y, theta", False),
    "inputs": ("Inputs", "v1, v2", False),
    "parameters": ("Parameters", "l = 1, m = 2", False),
    "kind": ("Model kind", "", False),
    "G": ("G(q)", "one line per state, entries separated by commas:\ncos(theta), 0\nsin(theta), 0\n0, 1", True),
    "f": ("f(x, u)", "one entry per line:\nx4\nu1*cos(x3)/m", True),
    "setpoint": ("Setpoint", "phi = pi/6   (states not named are 0)", False),
    "bounds": ("State bounds", "phi = pi/3   or   phi = -1 : 2", False),
    "actuation_D": ("Actuation D", "1/m, 1/J   (vdot = diag(D) u; empty: kinematics only)", False),
    "actuation_inputs": ("Actuation inputs", "u1, u2", False),
    "dt": ("Sampling time dt (s)", "empty: proposed by the designer", False),
    "horizon": ("Horizon N", "empty: proposed by the designer", False),
    "input_bounds": ("Input bounds", "u1 = 0.2, u2 = pi/5   (empty: none)", False),
    "start": ("Start state", "x = -1.5, y = 0.75   (absolute; empty: the default start)", False),
    "duration": ("Duration (s)", "empty: proposed by the designer", False),
}


# -- reading the entries -----------------------------------------------------------------
def split_top_level(text: str, separators: str = ",", *, field: str = "", what: str = "entry") -> list[str]:
    """Split ``text`` at ``separators`` outside parentheses; stripped, empty pieces dropped.

    Raises :class:`FieldError` (for ``field``) on unbalanced parentheses, so that
    ``cos(theta, 0`` is reported as such and not as a wrong number of entries.

    >>> split_top_level("atan2(y, x), 0")
    ['atan2(y, x)', '0']
    """
    pieces, depth, current = [], 0, []
    for ch in text:
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
            if depth < 0:
                raise FieldError(field, f"{what}: {text.strip()!r} closes a parenthesis that was never opened.")
        if ch in separators and depth == 0:
            pieces.append("".join(current))
            current = []
        else:
            current.append(ch)
    if depth > 0:
        unclosed = "a parenthesis that is" if depth == 1 else f"{depth} parentheses that are"
        raise FieldError(field, f"{what}: {text.strip()!r} opens {unclosed} never closed.")
    pieces.append("".join(current))
    return [p.strip() for p in pieces if p.strip()]


def _names(text: str, field: str) -> list[str]:
    return split_top_level(text, ",", field=field, what="list")


def _assignments(text: str, field: str) -> dict[str, str]:
    """``a = 1, b = pi/2`` (commas or new lines) as ``{"a": "1", "b": "pi/2"}``."""
    out: dict[str, str] = {}
    for piece in split_top_level(text, ",\n;", field=field, what="entry"):
        name, sep, value = piece.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not name or not value:
            raise FieldError(field, f"{piece!r} is not an assignment; write name = value, e.g. l = 1.", entry=piece)
        if name in out:
            raise FieldError(field, f"{name!r} is given twice.", entry=name)
        out[name] = value
    return out


def _rows(text: str, field: str) -> list[list[str]]:
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines:
        raise FieldError(field, "empty; give one line per state, entries separated by commas, e.g. cos(theta), 0.")
    return [split_top_level(line, ",", field=field, what=f"line {i}") for i, line in enumerate(lines, start=1)]


def _bounds(text: str, field: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, value in _assignments(text, field).items():
        if ":" in value:
            lo, _, hi = value.partition(":")
            out[name] = [lo.strip(), hi.strip()]
        else:
            out[name] = value
    return out


def _number(text: str, field: str, *, integer: bool = False, positive: bool = True) -> float | int:
    from .model._parsing import parse_number

    try:
        value = parse_number(text.strip(), where=FIELDS[field][0])
    except DesignerError as exc:
        raise FieldError(field, str(exc)) from None
    number = float(value)
    if integer:
        if number != int(number):
            raise FieldError(field, f"must be a whole number, got {text.strip()!r}.")
        number = int(number)
    if positive and not number > 0:
        raise FieldError(field, f"must be positive, got {text.strip()!r}.")
    return number


def _strings(exprs) -> str:
    return ", ".join(sp.sstr(e) for e in exprs)


def _tuple(items) -> str:
    return "(" + ", ".join(sp.latex(sp.sympify(x)) for x in items) + ")"


def dot(state) -> str:
    r"""A state's time derivative in LaTeX, the dot over the letter and not over its index.

    >>> dot(sp.Symbol("theta0")), dot(sp.Symbol("x"))
    ('\\dot{\\theta}_{0}', '\\dot{x}')
    """
    text = sp.latex(state)
    match = re.fullmatch(r"(.+?)_\{(.+)\}", text)
    return f"\\dot{{{match[1]}}}_{{{match[2]}}}" if match else f"\\dot{{{text}}}"


def dotted(states) -> str:
    """The column of the states' time derivatives, one dot over each state (a dot over the
    whole vector would sit on its bracket)."""
    return "\\left[\\begin{matrix}" + " \\\\ ".join(dot(x) for x in states) + "\\end{matrix}\\right]"


#: The model-file fields (an error's ``field``) that the form names differently; the
#: others (``"G"``, ``"states"``, ``"setpoint"``, ``"actuation_D"``, ...) are the same.
_FORM_FIELDS: Mapping[str, str] = {"kinematics": "G", "dynamics": "f", "actuation": "actuation_D"}


def form_field(exc: DesignerError, kind: str) -> str | None:
    """The field of the form that ``exc`` concerns (``kind``: the form's model kind), or ``None``."""
    field = _FORM_FIELDS.get(exc.field, exc.field)
    if field is None:
        # Both fail at the setpoint without a wrong entry: the rank condition is a
        # property of the dynamics, a point outside the domain one of the setpoint.
        if isinstance(exc, NotBracketGenerating):
            field = "G"
        elif isinstance(exc, DomainError):
            field = "setpoint"
    if field == "G" and kind == "drift":
        field = "f"  # a drift model's form has no G; its f plays G's part
    return field if field in FIELDS else None


def accuracy_text(result) -> str:
    t = result.first_accuracy_time
    return "accuracy not reached" if t is None else f"first sub-mm, sub-degree accuracy at t = {t:.2f} s"


def slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", name).strip("-").lower() or "model"


def download_link(path: Path) -> str:
    """An HTML download link carrying the file's content (works without a file server), and its path."""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    mime = "text/x-python" if path.suffix == ".py" else "application/x-tex"
    return (f'<a download="{html.escape(path.name)}" href="data:{mime};base64,{data}" target="_blank" '
            f'style="color:#0b57d0; text-decoration:underline; cursor:pointer">'
            f"{html.escape(path.name)}</a> <small>({html.escape(str(path))})</small>")



def analysis_lines(d) -> list[str]:
    """The analysis of a design as lines of HTML with inline (``$...$``) and display LaTeX."""
    a = d.analysis
    model = d.model
    # the name is text, not LaTeX: MathJax must not typeset a "$" in it (HTMLMath typesets every $...$)
    lines = [f'<b><span class="tex2jax_ignore mathjax_ignore">{html.escape(model.name)}</span></b> ({model.kind}), setpoint '
             f"${_tuple(model.setpoint)}$ in ${_tuple(model.states)}$"]
    if model.kind == "driftless":
        la = a.lie_algebra
        lines.append(f"$${dotted(model.states)} = {sp.latex(model.G)} {sp.latex(sp.Matrix(model.inputs))}$$")
        lines.append(f"growth vector $(n_1, \\dots, n_r) = {_tuple(la.growth_vector)}$, degree of nonholonomy "
                     f"$r = {la.degree_of_nonholonomy}$" + ("" if la.regular else " (the setpoint is singular)"))
        lines.append(f"adapted frame ${', '.join(html.escape(label) for label in la.frame_labels)}$")
        pc = a.coordinates
        lines.append(f"weights $w = {_tuple(pc.weights)}$")
        rows = " \\\\ ".join(f"{sp.latex(s)} &= {sp.latex(e)} && (w = {w})"
                             for s, e, w in zip(pc.symbols, pc.z_of_q, pc.weights))
        lines.append("privileged coordinates at the setpoint" + ("" if pc.aligned else
                     " (not the model's own coordinates: linear and polynomial corrections needed)") +
                     f"$$\\begin{{aligned}}{rows}\\end{{aligned}}$$")
        h = a.approximation.h
        lines.append("homogeneous approximation $$\\dot z = " + sp.latex(sp.Matrix(h)) + "$$")
    hp = a.homogeneity
    lines.append(f"homogeneity $r = {_tuple(hp.r)}$, $s = {_tuple(hp.s)}$, $\\tau = {sp.latex(hp.tau)}$")
    if model.kind == "drift":
        rows = " \\\\ ".join(f"{dot(x)} &= {sp.latex(e)}" for x, e in zip(hp.states, hp.h))
        lines.append(f"homogeneous approximation $$\\begin{{aligned}}{rows}\\end{{aligned}}$$")
    ext = getattr(a, "extension", None)
    if ext is not None:
        lines.append(f"second-order extension (Proposition 3.1): $\\bar r = {_tuple(ext.homogeneity.r)}$, "
                     f"$\\bar s = {_tuple(ext.homogeneity.s)}$")
    eta = a.residual.eta
    components = tuple(getattr(a.residual, "components", ()) or ())
    exact = eta is None or (bool(components) and all(sp.sympify(c) == 0 for c in components))
    if exact:
        lines.append("residual (4): the residual is zero: the approximation is exact")
    else:
        lines.append(f"residual (4): $\\eta = {sp.latex(eta)}$")
    cert = None if exact else d.certificate
    if cert is not None:
        from .certificate import format_constant

        lines.append(f"certified constants: $\\rho = {sp.latex(sp.sympify(cert.rho))}$, "
                     f"$M = {format_constant(cert.M)}$, $\\eta = {sp.latex(sp.sympify(cert.eta))}$")
    cost = a.stage_cost
    lines.append(f"stage cost (7), $d = {sp.latex(cost.d)}$: $$\\ell = {sp.latex(cost.expression)}$$")
    if ext is not None:
        lines.append(f"stage cost of the extension (controller): $$\\ell = {sp.latex(ext.stage_cost.in_states)}$$")
    for note in d.notes:
        lines.append(f"<i>{html.escape(note)}</i>")
    s = d.settings.controller
    origin = {name: d.settings.origin(name).origin for name in ("dt", "horizon", "duration")}
    lines.append(f"controller (6): $\\Delta t = {s.dt:g}$ s ({origin['dt']}), $N = {s.horizon}$ ({origin['horizon']}), "
                 f"solver {s.solver}; closed loop of {d.duration:g} s ({origin['duration']})")
    return lines


def from_front_end() -> bool:
    """Whether the kernel is handling a widget's message from the browser (a click there),
    rather than a cell's code (``form.simulate_button.click()`` in a cell)."""
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover
        return False
    kernel = getattr(get_ipython(), "kernel", None)
    get_parent = getattr(kernel, "get_parent", None)
    if get_parent is None:
        return False
    return (get_parent() or {}).get("header", {}).get("msg_type") == "comm_msg"


def figure_output(fig) -> dict:
    """A figure as an output of an ``Output`` widget (a PNG image, as the inline backend shows it)."""
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", bbox_inches="tight")
    width, height = fig.get_size_inches() * fig.dpi
    return {"output_type": "display_data", "metadata": {},
            "data": {"image/png": base64.b64encode(buffer.getvalue()).decode("ascii"),
                     "text/plain": f"<Figure size {width:.0f}x{height:.0f}>"}}
