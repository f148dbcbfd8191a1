"""The model: what the user enters, validated once, immutable afterwards.

Two kinds share one class:

* driftless kinematics ``qdot = G(q) v`` (the paper's (3)), optionally with the
  actuator dynamics ``vdot = diag(D) u`` of the second-order extension (5);
* systems with drift ``xdot = f(x, u)`` (Section 4 of the paper, e.g. the boat (16)).

Parameters stay symbolic in every expression (so formulas read ``tan(phi)/l``) and
carry exact numeric values used wherever a number is needed (ranks, bounds,
controllers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import sympy as sp

from ..errors import DomainError, MissingActuation, ModelError, SettingsError
from ._parsing import did_you_mean, normalized

__all__ = ["Actuation", "Model", "PARAMETER_RANGE", "Pose"]

#: Magnitudes a nonzero parameter may have: the controller and the closed loop compute in
#: doubles, where products of such parameters with the states' powers still fit.
PARAMETER_RANGE = (1e-100, 1e100)


@dataclass(frozen=True)
class Actuation:
    """Actuator dynamics ``vdot = diag(D) u`` of the second-order extension (5).

    Attributes
    ----------
    D:
        Diagonal of the constant actuation matrix, one entry per kinematic input
        (may use parameters, e.g. ``1/m``).
    inputs:
        Names of the new inputs ``u`` (forces, torques).
    """

    D: tuple[sp.Expr, ...]
    inputs: tuple[sp.Symbol, ...]


@dataclass(frozen=True)
class Pose:
    """Which states are the vehicle's planar position and heading (a model file's ``[pose]``).

    Declared, never guessed from names: the start pose of a closed loop, the paper's
    sub-millimetre, sub-degree accuracy and the path plot read it.

    Attributes
    ----------
    position: names of the two position states ``(x, y)``, or ``None``.
    heading: name of the heading angle, or ``None``.
    angles: names of further states that are angles although they appear in no trigonometric
        function of the model (a wheel's rolling angle): judged in degrees when parked.
    """

    position: tuple[str, str] | None = None
    heading: str | None = None
    angles: tuple[str, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return (*(self.position or ()), *((self.heading,) if self.heading else ()))


def g_shape_error(name: str, states, inputs, shape: tuple[int, int]) -> ModelError:
    """The error of a ``G`` whose shape is not one row per state and one column per input,
    with the likely mistake where it has more rows or columns than names."""
    n, m = len(states), len(inputs)
    hint = ""
    if shape[0] > n:
        hint = f" It has more rows than `states` ({', '.join(map(str, states))}) has names: is a state missing there?"
    elif shape[1] > m:
        hint = f" It has more columns than `inputs` ({', '.join(map(str, inputs))}) has names: is an input missing there?"
    return ModelError(f"model {name!r}: G must have one row per state and one column per input, i.e. shape "
                      f"{n} x {m}; got {shape[0]} x {shape[1]}.{hint}", field="G")


@dataclass(frozen=True)
class Model:
    """A validated control model.

    Exactly one of ``G`` (driftless, ``qdot = G(q) v``) and ``f`` (with drift,
    ``xdot = f(x, u)``) is given.

    Attributes
    ----------
    name: human-readable name.
    states: state symbols ``q`` (or ``x``), in the user's order.
    inputs: input symbols ``v`` (or ``u``).
    parameters: ``(symbol, exact value)`` pairs; symbols stay symbolic in expressions.
    setpoint: exact setpoint ``p``, one entry per state.
    G: ``n x m`` matrix of vector fields (columns), or ``None``.
    f: ``n x 1`` drift dynamics, or ``None``.
    actuation: second-order extension data, or ``None``.
    description: free text.
    source: where the model came from (a path or ``library:<name>``).
    state_bounds: ``(state, interval)`` pairs for controllers (e.g. the car's ``abs(phi) <= pi/3``).
    pose: which states are position and heading (:class:`Pose`), or ``None``.
    settings: design settings the model file states, ``((section, ((key, value), ...)), ...)``
        for the sections ``cost``, ``controller``, ``closed_loop`` (read by
        :func:`designer.settings.design_settings`; not part of the model's identity).
    """

    name: str
    states: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    parameters: tuple[tuple[sp.Symbol, sp.Expr], ...] = ()
    setpoint: tuple[sp.Expr, ...] | None = None
    G: sp.ImmutableMatrix | None = None
    f: sp.ImmutableMatrix | None = None
    actuation: Actuation | None = None
    description: str = ""
    source: str = field(default="", compare=False)  # where it came from, not what it is
    state_bounds: tuple[tuple[sp.Symbol, sp.Interval], ...] = field(default=())
    pose: Pose | None = None
    settings: tuple = field(default=(), compare=False)

    def __post_init__(self) -> None:
        n, m = len(self.states), len(self.inputs)
        if n == 0:
            raise ModelError(f"model {self.name!r}: no states declared; list them in 'states'.", field="states")
        if m == 0:
            raise ModelError(f"model {self.name!r}: no inputs declared; list them in 'inputs'.", field="inputs")
        groups = {
            "states": self.states,
            "inputs": self.inputs,
            "parameters": [p for p, _ in self.parameters],
            "actuation_inputs": self.actuation.inputs if self.actuation is not None else (),
        }
        seen: dict[str, tuple[str, str]] = {}  # NFKC form -> (name as declared, group)
        for group, symbols in groups.items():
            for nm in (s.name for s in symbols):
                # names are compared as Python's parser reads them: 'ℓ' and 'l' are one name
                first = seen.get(normalized(nm))
                if first is not None and first[0] == nm:
                    # marked where the name was declared first: states before inputs, as the form always showed it
                    raise ModelError(
                        f"model {self.name!r}: the name {nm!r} is declared twice "
                        "(states, inputs, parameters and actuation inputs must all differ).",
                        field=first[1],
                        entry=nm,
                    )
                if first is not None:
                    raise ModelError(
                        f"model {self.name!r}: the names {first[0]!r} ({first[1].replace('_', ' ')}) and {nm!r} "
                        f"({group.replace('_', ' ')}) are the same name after Unicode normalization (NFKC, as Python "
                        f"reads identifiers: both read as {normalized(nm)!r}); rename one of them.",
                        field=group,
                        entry=nm,
                    )
                seen[normalized(nm)] = (nm, group)
        if (self.G is None) == (self.f is None):
            raise ModelError(
                f"model {self.name!r}: give exactly one of [kinematics] G (driftless) "
                "and [dynamics] f / [mechanics] (with drift)."
            )
        if self.G is not None:
            G = sp.ImmutableMatrix(self.G)
            if G.shape != (n, m):
                raise g_shape_error(self.name, self.states, self.inputs, G.shape)
            object.__setattr__(self, "G", G)
            allowed = set(self.states) | {p for p, _ in self.parameters}
            self._check_symbols(G, allowed, "G")
        else:
            f = sp.ImmutableMatrix(self.f)
            if f.shape == (1, n):
                f = f.T
            if f.shape != (n, 1):
                raise ModelError(
                    f"model {self.name!r}: f must have one entry per state ({n}); got {f.shape[0] * f.shape[1]}.",
                    field="f",
                )
            object.__setattr__(self, "f", f)
            allowed = set(self.states) | set(self.inputs) | {p for p, _ in self.parameters}
            self._check_symbols(f, allowed, "f")
            if self.actuation is not None:
                raise ModelError(
                    f"model {self.name!r}: [actuation] extends driftless kinematics only; "
                    "a model with drift already contains its actuator dynamics.",
                    field="actuation",
                )
        for p, value in self.parameters:
            if not (sp.sympify(value).is_number and sp.sympify(value).is_finite):
                raise ModelError(
                    f"model {self.name!r}: parameter {p.name!r} must have a finite numeric value, got {value!r}.",
                    field="parameters",
                    entry=p.name,
                )
            magnitude = abs(sp.sympify(value))
            if magnitude != 0 and not (PARAMETER_RANGE[0] <= magnitude <= PARAMETER_RANGE[1]):
                # exact here, but the controller computes in doubles: 1/l with l = 1e-300 overflows
                raise ModelError(
                    f"model {self.name!r}: parameter {p.name!r} = {sp.sstr(value)} is outside the range "
                    f"{PARAMETER_RANGE[0]:g} to {PARAMETER_RANGE[1]:g} (in magnitude) that floating point can work "
                    "with; choose other units.",
                    field="parameters",
                    entry=p.name,
                )
        if self.setpoint is None:
            object.__setattr__(self, "setpoint", tuple(sp.Integer(0) for _ in self.states))
        if len(self.setpoint) != n:
            raise ModelError(
                f"model {self.name!r}: the setpoint has {len(self.setpoint)} entries for {n} states.", field="setpoint"
            )
        for s, value in zip(self.states, self.setpoint):
            if not (sp.sympify(value).is_number and sp.sympify(value).is_finite):
                raise ModelError(
                    f"model {self.name!r}: setpoint of {s.name!r} must be a finite number, got {value!r}.",
                    field="setpoint",
                    entry=s.name,
                )
        if self.actuation is not None:
            if len(self.actuation.D) != m or len(self.actuation.inputs) != m:
                raise ModelError(
                    f"model {self.name!r}: [actuation] needs one entry of D and one input per "
                    f"kinematic input ({m}); got {len(self.actuation.D)} and {len(self.actuation.inputs)}.",
                    field="actuation_D" if len(self.actuation.D) != m else "actuation_inputs",
                )
            params = {p for p, _ in self.parameters}
            for k, d in enumerate(self.actuation.D, start=1):
                extra = sp.sympify(d).free_symbols - params
                if extra:
                    raise ModelError(
                        f"model {self.name!r}: [actuation] D entry {k} of {m} ({d}) uses {sorted(map(str, extra))}; "
                        "D must be constant (numbers and parameters only).",
                        field="actuation_D",
                        entry=f"entry {k}",
                    )
                val = sp.sympify(d).subs(self.parameter_values)
                if not (val.is_number and val.is_finite and val != 0):
                    raise ModelError(
                        f"model {self.name!r}: [actuation] D entry {k} of {m} ({d}) evaluates to {val}; each entry "
                        "must be a nonzero constant, the gain from an actuator input to its velocity's rate.",
                        field="actuation_D",
                        entry=f"entry {k}",
                    )
        self._check_domain()

    # -- validation helpers -------------------------------------------------
    def _check_symbols(self, M: sp.MatrixBase, allowed: set, what: str) -> None:
        extra = M.free_symbols - allowed
        if extra:
            first = next((i, j) for (i, j), e in sorted(M.todok().items()) if e.free_symbols & extra)
            raise ModelError(
                f"model {self.name!r}: {what} uses undeclared names {sorted(map(str, extra))}; "
                "declare them as states, inputs or parameters.",
                field=what,
                entry=_position(what, *first),
            )

    def _check_domain(self) -> None:
        """Every entry, and every function and power inside it, must be a finite real number at
        the setpoint: the symbolic stages expand them there, and a complex or infinite value
        would surface as an obscure failure deep inside them."""
        at = dict(zip(self.states, self.setpoint))
        at.update(self.parameter_values)
        at.update({u: sp.Integer(0) for u in self.inputs})
        expr = self.G if self.G is not None else self.f
        for (i, j), e in sorted(expr.todok().items()):
            problem = _problem_at(sp.sympify(e), at)
            if problem is None:
                continue
            kind, part, value = problem
            where = f"model {self.name!r}: entry ({i + 1}, {j + 1}) = {e}"
            inside = "" if part == e else f"{part} "
            if kind == "imaginary":  # a SymPy entry with I (the parser refuses it): wrong everywhere
                what = _field(self)
                raise DomainError(
                    f"{where} contains the imaginary unit I; model entries must be real.",
                    field=what,
                    entry=_position(what, i, j),
                )
            # the entry is fine elsewhere: it is the setpoint that has to move (or the entry is wrong)
            symbols = sp.sympify(part).free_symbols
            params = sorted((p for p, _ in self.parameters if p in symbols), key=str)
            if kind == "undefined" and params and not set(self.states) & symbols:
                # no state in it: the parameters' values are at fault, wherever the setpoint
                values = ", ".join(f"{p} = {v}" for p, v in self.parameters if p in params)
                message = (
                    f"{where} is not defined with the parameter values {values}: {inside or 'it '}is "
                    f"{_undefined_text(value)}; give {', '.join(map(str, params))} a value where the model is "
                    "defined ([parameters])."
                )
            elif kind == "undefined":
                message = (
                    f"{where} is not defined at the setpoint {self.setpoint_dict_str()}: {inside or 'it '}is "
                    f"{_undefined_text(value)} there; choose a setpoint inside the model's domain."
                )
            elif kind == "complex":
                message = (
                    f"{where} is complex at the setpoint {self.setpoint_dict_str()}: {inside or 'it '}is {value}, "
                    "not a real number; choose a setpoint where the model is real (a root or a log needs a "
                    "positive argument), or correct the entry."
                )
            else:
                message = (
                    f"{where} is too large to evaluate at the setpoint {self.setpoint_dict_str()}: {inside or 'it '}"
                    f"is {_short_text(value)}, beyond floating point; choose another setpoint or smaller numbers."
                )
            raise DomainError(message, field="setpoint")

    # -- views ----------------------------------------------------------------
    @property
    def kind(self) -> str:
        """``"driftless"`` or ``"drift"``."""
        return "driftless" if self.G is not None else "drift"

    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def m(self) -> int:
        return len(self.inputs)

    @property
    def parameter_values(self) -> dict[sp.Symbol, sp.Expr]:
        return {p: sp.sympify(v) for p, v in self.parameters}

    def setpoint_dict_str(self) -> str:
        return "(" + ", ".join(f"{s}={v}" for s, v in zip(self.states, self.setpoint)) + ")"

    @property
    def vector_fields(self) -> tuple[sp.ImmutableMatrix, ...]:
        """The columns ``X_1, ..., X_m`` of ``G`` (driftless models only)."""
        if self.G is None:
            raise ModelError(f"model {self.name!r} has drift; it has no driftless vector fields.", field="G")
        return tuple(sp.ImmutableMatrix(self.G[:, j]) for j in range(self.m))

    def dynamics(self) -> sp.ImmutableMatrix:
        """Right-hand side: ``G(q) v`` or ``f(x, u)``."""
        if self.G is not None:
            return sp.ImmutableMatrix(self.G * sp.Matrix(self.inputs))
        return self.f

    @property
    def angle_states(self) -> tuple[sp.Symbol, ...]:
        """The states that are angles: the declared heading and ``[pose] angles``, and every
        state that appears inside a trigonometric function of the model (a heading, a
        steering or a trailer angle); the others are read as lengths (or, in an extension,
        velocities)."""
        expr = self.G if self.G is not None else self.f
        inside: set[sp.Symbol] = set()
        for trig in sp.ImmutableMatrix(expr).atoms(sp.sin, sp.cos, sp.tan, sp.cot, sp.sec, sp.csc):
            inside |= trig.free_symbols
        declared = {self.pose.heading, *self.pose.angles} if self.pose else set()
        return tuple(s for s in self.states if s in inside or s.name in declared)

    def with_unit_actuation(self) -> "Model":
        """A copy with the actuator dynamics ``vdot = u`` (unit gains): what the second-order
        extension (5) is built from when the model states no ``[actuation]``."""
        from dataclasses import replace

        if self.G is None:
            raise ModelError(f"model {self.name!r} has drift; actuator dynamics extend driftless kinematics only.")
        taken = {s.name for s in self.states} | {u.name for u in self.inputs} | {p.name for p, _ in self.parameters}
        names, k = [], 1
        while len(names) < self.m:
            if f"u{k}" not in taken:
                names.append(f"u{k}")
            k += 1
        return replace(self, actuation=Actuation(D=tuple(sp.Integer(1) for _ in self.inputs), inputs=tuple(sp.Symbol(n) for n in names)))

    def second_order(self) -> "Model":
        """The second-order extension (5): ``x = [q; v]``, ``xdot = [G(q) v; D u]``."""
        if self.actuation is None:
            raise MissingActuation(self.name, self.m)
        D = self.actuation.D
        u = self.actuation.inputs
        f = list(self.G * sp.Matrix(self.inputs)) + [d * ui for d, ui in zip(D, u)]
        bounds = self.state_bounds
        return Model(
            name=f"{self.name} (second-order extension)",
            states=self.states + self.inputs,
            inputs=u,
            parameters=self.parameters,
            setpoint=tuple(self.setpoint) + tuple(sp.Integer(0) for _ in self.inputs),
            f=sp.ImmutableMatrix(f),
            description=self.description,
            source=self.source,
            state_bounds=bounds,
            pose=self.pose,
            settings=self.settings,
        )

    def header(self) -> dict:
        """``name``, ``kind``, ``states``, ``inputs``, ``parameters`` and ``setpoint`` as
        JSON-able values: the keys every JSON document about the model starts with."""
        return {
            "name": self.name,
            "kind": self.kind,
            "states": [s.name for s in self.states],
            "inputs": [u.name for u in self.inputs],
            "parameters": {p.name: str(v) for p, v in self.parameters},
            "setpoint": {s.name: str(v) for s, v in zip(self.states, self.setpoint)},
        }

    def numeric(self, expr: sp.Basic) -> sp.Basic:
        """Substitute the parameters' values."""
        return sp.sympify(expr).subs(self.parameter_values)

    def with_setpoint(self, setpoint: Mapping[str, object] | tuple) -> "Model":
        """A copy with another setpoint (by state name or as a full tuple)."""
        from dataclasses import replace

        if isinstance(setpoint, Mapping):
            # keys as Python reads names (NFKC), like the names of the model itself
            names = {normalized(s.name): i for i, s in enumerate(self.states)}
            new = list(self.setpoint)
            for k, v in setpoint.items():
                if normalized(str(k)) not in names:
                    raise ModelError(
                        f"setpoint names unknown state {k!r}{did_you_mean(str(k), [s.name for s in self.states])}; "
                        f"states are {', '.join(s.name for s in self.states)}.",
                        field="setpoint",
                        entry=str(k),
                    )
                new[names[normalized(str(k))]] = sp.sympify(v)
            setpoint = tuple(new)
        setpoint = tuple(sp.sympify(v) for v in setpoint)
        if len(setpoint) == self.n:
            self._check_setpoint_in_bounds(setpoint)
        # the new model checks the setpoint against the domain (_check_domain) before any analysis
        return replace(self, setpoint=setpoint)

    def _check_setpoint_in_bounds(self, setpoint: tuple[sp.Expr, ...]) -> None:
        """A new setpoint must be a finite real number inside the model's state bounds."""
        for s, value in zip(self.states, setpoint):
            if not (value.is_number and value.is_finite and value.is_extended_real is not False):
                raise ModelError(
                    f"model {self.name!r}: setpoint of {s.name!r} must be a finite real number, got {value}.",
                    field="setpoint",
                    entry=s.name,
                )
        for state, interval in self.state_bounds:
            value = setpoint[self.states.index(state)]
            if not bool(interval.contains(value)):
                raise ModelError(
                    f"model {self.name!r}: the setpoint {state.name} = {value} lies outside its bounds "
                    f"[{interval.start}, {interval.end}]; choose a setpoint inside them, or widen [bounds] in the "
                    "model file.",
                    field="setpoint",
                    entry=state.name,
                )


def _field(model: Model) -> str:
    return "G" if model.G is not None else "f"


def _problem_at(expr: sp.Expr, at: Mapping[sp.Symbol, sp.Expr]) -> tuple[str, sp.Expr, sp.Expr] | None:
    """``(kind, part, value)`` for the innermost function or power of ``expr`` (or ``expr``
    itself) that is not a finite real number at ``at``, or ``None``.

    ``kind`` is ``"imaginary"`` (``expr`` contains ``I``), ``"undefined"`` (a pole),
    ``"complex"`` or ``"large"`` (beyond floating point, or too large to evaluate).
    """
    if expr.has(sp.I):
        return "imaginary", expr, expr
    parts = [node for node in sp.postorder_traversal(expr) if node.is_Pow or isinstance(node, sp.Function)]
    seen: set = set()
    for part in [*parts, expr]:  # postorder: the innermost part first, the cause rather than its effect
        if part in seen:
            continue
        seen.add(part)
        value = sp.sympify(part.xreplace(at))  # a bare symbol is replaced by the plain value given
        kind = _value_kind(value)
        if kind is not None:
            return kind, part, value
    return None


def _value_kind(value: sp.Expr) -> str | None:
    """``None`` for a finite real number; else what it is (see :func:`_problem_at`)."""
    if value.has(sp.zoo, sp.oo, -sp.oo, sp.nan):
        return "undefined"
    if value.is_Rational or not value.is_number:
        return None
    if value.is_extended_real is False:
        return "complex"
    try:
        real, imag = (float(part) for part in sp.N(value, 15).as_real_imag())
    except (ArithmeticError, ValueError, TypeError, MemoryError, RecursionError):
        return "large"  # OverflowError is an ArithmeticError: exp(exp(exp(1000)))
    if not (math.isfinite(real) and math.isfinite(imag)):
        return "large"
    # evalf settles "real?" where the assumptions cannot (tan(sin(1)) is None for is_finite)
    return "complex" if abs(imag) > 1e-12 * max(1.0, abs(real)) else None


def _undefined_text(value: sp.Expr) -> str:
    """``zoo`` and friends in words: messages never show SymPy's internal names."""
    if value.has(sp.nan):
        return "undefined"
    return "infinite (complex infinity)" if value.has(sp.zoo) else "infinite"


def _short_text(value: object, limit: int = 60) -> str:
    text = str(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _position(what: str, i: int, j: int) -> str:
    """An entry of ``G`` (``"row 2, column 1"``) or of the vector ``f`` (``"entry 2"``), from 0-based indices."""
    return f"entry {i + 1}" if what == "f" else f"row {i + 1}, column {j + 1}"


def require_model(model: object, caller: str) -> "Model":
    """``model`` if it is a :class:`Model`, else the one clear error an entry point gives for,
    say, a file name passed where the loaded model belongs."""
    if isinstance(model, Model):
        return model
    hint = f" (load_model({model!r}) reads it)" if isinstance(model, str) else ""
    raise SettingsError(f"{caller} needs a designer Model (see designer.load_model){hint}, got {type(model).__name__}.")
