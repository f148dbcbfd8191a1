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

from dataclasses import dataclass, field
from typing import Mapping

import sympy as sp

from ..errors import DomainError, ModelError

__all__ = ["Actuation", "Model"]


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
    source: str = ""
    state_bounds: tuple[tuple[sp.Symbol, sp.Interval], ...] = field(default=())

    def __post_init__(self) -> None:
        n, m = len(self.states), len(self.inputs)
        if n == 0:
            raise ModelError(f"model {self.name!r}: no states declared; list them in 'states'.")
        if m == 0:
            raise ModelError(f"model {self.name!r}: no inputs declared; list them in 'inputs'.")
        names = [s.name for s in self.states] + [s.name for s in self.inputs]
        names += [p.name for p, _ in self.parameters]
        if self.actuation is not None:
            names += [u.name for u in self.actuation.inputs]
        seen: set[str] = set()
        for nm in names:
            if nm in seen:
                raise ModelError(
                    f"model {self.name!r}: the name {nm!r} is declared twice "
                    "(states, inputs, parameters and actuation inputs must all differ)."
                )
            seen.add(nm)
        if (self.G is None) == (self.f is None):
            raise ModelError(
                f"model {self.name!r}: give exactly one of [kinematics] G (driftless) "
                "and [dynamics] f / [mechanics] (with drift)."
            )
        if self.G is not None:
            G = sp.ImmutableMatrix(self.G)
            if G.shape != (n, m):
                raise ModelError(
                    f"model {self.name!r}: G must have one row per state and one column per "
                    f"input, i.e. shape {n} x {m}; got {G.shape[0]} x {G.shape[1]}."
                )
            object.__setattr__(self, "G", G)
            allowed = set(self.states) | {p for p, _ in self.parameters}
            self._check_symbols(G, allowed, "G")
        else:
            f = sp.ImmutableMatrix(self.f)
            if f.shape == (1, n):
                f = f.T
            if f.shape != (n, 1):
                raise ModelError(
                    f"model {self.name!r}: f must have one entry per state ({n}); got {f.shape[0] * f.shape[1]}."
                )
            object.__setattr__(self, "f", f)
            allowed = set(self.states) | set(self.inputs) | {p for p, _ in self.parameters}
            self._check_symbols(f, allowed, "f")
            if self.actuation is not None:
                raise ModelError(
                    f"model {self.name!r}: [actuation] extends driftless kinematics only; "
                    "a model with drift already contains its actuator dynamics."
                )
        for p, value in self.parameters:
            if not (sp.sympify(value).is_number and sp.sympify(value).is_finite):
                raise ModelError(
                    f"model {self.name!r}: parameter {p.name!r} must have a finite numeric value, got {value!r}."
                )
        if self.setpoint is None:
            object.__setattr__(self, "setpoint", tuple(sp.Integer(0) for _ in self.states))
        if len(self.setpoint) != n:
            raise ModelError(
                f"model {self.name!r}: the setpoint has {len(self.setpoint)} entries for {n} states."
            )
        for s, value in zip(self.states, self.setpoint):
            if not (sp.sympify(value).is_number and sp.sympify(value).is_finite):
                raise ModelError(f"model {self.name!r}: setpoint of {s.name!r} must be a finite number, got {value!r}.")
        if self.actuation is not None:
            if len(self.actuation.D) != m or len(self.actuation.inputs) != m:
                raise ModelError(
                    f"model {self.name!r}: [actuation] needs one entry of D and one input per "
                    f"kinematic input ({m}); got {len(self.actuation.D)} and {len(self.actuation.inputs)}."
                )
            params = {p for p, _ in self.parameters}
            for d in self.actuation.D:
                extra = sp.sympify(d).free_symbols - params
                if extra:
                    raise ModelError(
                        f"model {self.name!r}: actuation entry {d} uses {sorted(map(str, extra))}; "
                        "D must be constant (numbers and parameters only)."
                    )
                val = sp.sympify(d).subs(self.parameter_values)
                if not (val.is_number and val.is_finite and val != 0):
                    raise ModelError(
                        f"model {self.name!r}: actuation entry {d} evaluates to {val}; it must be a nonzero constant."
                    )
        self._check_domain()

    # -- validation helpers -------------------------------------------------
    def _check_symbols(self, M: sp.MatrixBase, allowed: set, what: str) -> None:
        extra = M.free_symbols - allowed
        if extra:
            raise ModelError(
                f"model {self.name!r}: {what} uses undeclared names {sorted(map(str, extra))}; "
                "declare them as states, inputs or parameters."
            )

    def _check_domain(self) -> None:
        at = dict(zip(self.states, self.setpoint))
        at.update(self.parameter_values)
        at.update({u: 0 for u in self.inputs})
        expr = self.G if self.G is not None else self.f
        for (i, j), e in sorted(expr.todok().items()):
            value = sp.sympify(e).subs(at)
            if value.has(sp.zoo, sp.oo, -sp.oo, sp.nan) or not value.is_finite:
                raise DomainError(
                    f"model {self.name!r}: entry ({i + 1}, {j + 1}) = {e} is not defined at the setpoint "
                    f"{self.setpoint_dict_str()}; choose a setpoint inside the model's domain."
                )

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
            raise ModelError(f"model {self.name!r} has drift; it has no driftless vector fields.")
        return tuple(sp.ImmutableMatrix(self.G[:, j]) for j in range(self.m))

    def dynamics(self) -> sp.ImmutableMatrix:
        """Right-hand side: ``G(q) v`` or ``f(x, u)``."""
        if self.G is not None:
            return sp.ImmutableMatrix(self.G * sp.Matrix(self.inputs))
        return self.f

    def second_order(self) -> "Model":
        """The second-order extension (5): ``x = [q; v]``, ``xdot = [G(q) v; D u]``."""
        if self.actuation is None:
            raise ModelError(
                f"model {self.name!r} has no [actuation] section; add one "
                '(e.g. D = ["1/m", "1/J"], inputs = ["u1", "u2"]) for the second-order extension (5).'
            )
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
            names = {s.name: i for i, s in enumerate(self.states)}
            new = list(self.setpoint)
            for k, v in setpoint.items():
                if k not in names:
                    raise ModelError(f"setpoint names unknown state {k!r}; states are {list(names)}.")
                new[names[k]] = sp.sympify(v)
            setpoint = tuple(new)
        return replace(self, setpoint=tuple(sp.sympify(v) for v in setpoint))
