"""The rules of the model entry, shared by the loader's three entry points: the sections
and keys of a model file, names and identifiers, SymPy values, mechanics, setpoints,
bounds, the pose and the settings sections (:mod:`designer.model._loading` arranges
them)."""

from __future__ import annotations

import keyword
from typing import Any, Mapping, Sequence

import sympy as sp

from ..errors import ModelError, ParseError
from ._model import Actuation, Model, Pose
from ._parsing import RESERVED_NAMES, did_you_mean, exact_number, normalized, script_characters


#: Keys allowed at the top level of a model file (besides the sections).
TOP_LEVEL_KEYS: tuple[str, ...] = ("name", "description", "states", "inputs")

#: Sections of a model file and the keys each allows (``None``: any names, e.g. parameters).
SECTIONS: Mapping[str, tuple[str, ...] | None] = {
    "parameters": None,
    "kinematics": ("G",),
    "dynamics": ("f",),
    "mechanics": ("M", "G", "velocities"),
    "setpoint": None,
    "actuation": ("D", "inputs"),
    "bounds": None,
    "pose": ("position", "heading", "angles"),
    # design settings a model file may state (checked by designer.settings, which knows them)
    "cost": None,
    "controller": None,
    "closed_loop": None,
    "paper": None,
}

#: The sections that state design settings rather than the model itself.
SETTINGS_SECTIONS: tuple[str, ...] = ("cost", "controller", "closed_loop", "paper")

_REQUIRED: Mapping[str, tuple[str, ...]] = {
    "": ("name", "states", "inputs"),
    "kinematics": ("G",),
    "dynamics": ("f",),
    "mechanics": ("M", "G"),
    "actuation": ("D", "inputs"),
}

_FORMAT_HELP = "see docs/model-format.md"
_G_RULE = "G(q) may depend on the states and parameters only (the inputs multiply its columns)"
_MECHANICS_G_RULE = "G(q) may depend on the coordinates q and parameters only (not on velocities or inputs)"

SymbolLike = sp.Symbol | str


def _pose(pose: Pose | Mapping[str, Any] | None, states: tuple[sp.Symbol, ...]) -> Pose | None:
    """Check a ``[pose]`` table against the states (it names states, never creates them)."""
    if pose is None or isinstance(pose, Pose):
        return pose
    if not isinstance(pose, Mapping):
        raise ModelError(f"[pose] must be a table such as position = [\"x\", \"y\"], heading = \"theta\"; got {pose!r}.", field="pose")
    # pose names are compared as Python reads names (NFKC), and stored as the states spell them
    by_form = {normalized(s.name): s.name for s in states}
    names = [s.name for s in states]
    position = pose.get("position")
    heading = pose.get("heading")
    if position is not None:
        if not (isinstance(position, (list, tuple)) and len(position) == 2 and all(isinstance(p, str) for p in position)):
            raise ModelError(f"[pose] position must name two states, e.g. [\"x\", \"y\"]; got {position!r}.", field="pose")
    if heading is not None and not isinstance(heading, str):
        raise ModelError(f"[pose] heading must name one state, e.g. \"theta\"; got {heading!r}.", field="pose")
    angles = pose.get("angles", ())
    if not (isinstance(angles, (list, tuple)) and all(isinstance(a, str) for a in angles)):
        raise ModelError(f"[pose] angles must be a list of state names, e.g. [\"phi\"]; got {angles!r}.", field="pose")
    for name in [*(position or ()), *([heading] if heading else []), *angles]:
        if normalized(name) not in by_form:
            raise ModelError(f"[pose] names {name!r}, which is not a state; the states are {', '.join(names)}.", field="pose")
    return Pose(
        position=tuple(by_form[normalized(p)] for p in position) if position else None,
        heading=by_form[normalized(heading)] if heading else None,
        angles=tuple(by_form[normalized(a)] for a in angles),
    )


def _settings_sections(settings: Mapping[str, Mapping[str, Any]] | None) -> tuple:
    """``{section: {key: value}}`` as sorted pairs (the values are checked where they are used).

    The keys, and the keys of tables inside (``start = {x = -1}``, ``input_bounds = {u1 = 1}``),
    are brought to NFKC form as the parser reads names, so that ``ｈｏｒｉｚｏｎ`` is ``horizon``
    and ``ℓ`` names the state ``l`` here as it does in ``[setpoint]`` and ``[bounds]``.
    """
    if not settings:
        return ()
    out = []
    for section, table in settings.items():
        if section not in SETTINGS_SECTIONS:
            raise ModelError(f"unknown settings section [{section}]; the model file may state {', '.join(SETTINGS_SECTIONS)}.")
        if table is None:
            continue
        if not isinstance(table, Mapping):
            raise ModelError(f"[{section}] must be a section of key = value lines, got {table!r}.")
        out.append((section, tuple(sorted(_normalized_keys(table, f"[{section}]", section).items()))))
    return tuple(sorted(out))


def _normalized_keys(table: Mapping[Any, Any], where: str, section: str) -> dict[str, Any]:
    """``table`` with its keys, and those of the tables among its values, in NFKC form.

    Refuses keys that are not strings, keys with superscript or subscript characters (NFKC
    would silently turn ``x²`` into ``x2``, as :func:`_check_identifier` refuses them in names),
    and two keys that read alike (``x`` and ``ｘ``).
    """
    out: dict[str, Any] = {}
    written: dict[str, str] = {}
    for key, value in table.items():
        if not isinstance(key, str):
            raise ModelError(f"{where}: keys must be names (strings), got {key!r}.", field=section, entry=str(key))
        scripts = script_characters(key)
        if scripts:
            raise ModelError(
                f"{where}: the key {key!r} contains the superscript or subscript {scripts[0]!r}, which would read as "
                f"{normalized(scripts[0])!r}; use plain letters, digits and underscores.",
                field=section,
                entry=key,
            )
        plain = normalized(key)
        if plain in written:
            raise ModelError(
                f"{where}: the keys {written[plain]!r} and {key!r} are the same name after Unicode normalization (NFKC, "
                f"as Python reads names: both read as {plain!r}); keep one.",
                field=section,
                entry=key,
            )
        written[plain] = key
        out[plain] = _normalized_keys(value, f"{where} {plain}", section) if isinstance(value, Mapping) else value
    return out


def _check_keys(
    table: Mapping[str, Any],
    allowed: Sequence[str],
    required: Sequence[str],
    what: str,
    sections: Sequence[str] = (),
    *,
    section: str,
) -> None:
    """Refuse unknown keys and missing required ones, naming what is allowed.

    ``section`` is the table's section (``""`` for the top level): an unknown key is an
    entry of it (of no field at the top level), a missing key is the field it would give.
    """
    unknown = [key for key in table if key not in allowed]
    if unknown:
        plain = [key for key in allowed if key not in sections]
        listed = ", ".join(plain) + ("".join(f", [{s}]" for s in sections) if sections else "")
        first = str(unknown[0])
        hint = (
            f" (it reads as {normalized(first)!r} only after Unicode normalization; write the key in plain letters)"
            if normalized(first) in allowed
            else did_you_mean(first, allowed)
        )
        raise ModelError(
            f"{what}: unknown key(s) {', '.join(map(repr, unknown))}{hint}; allowed are {listed}.",
            field=section or None,
            entry=str(unknown[0]),
        )
    missing = [key for key in required if key not in table]
    if missing:
        raise ModelError(
            f"{what}: missing required key(s) {', '.join(map(repr, missing))}; {_FORMAT_HELP}.",
            field=_key_field(section, missing[0]),
        )


def _key_field(section: str, key: str) -> str:
    """The field a key of a section gives: ``G`` of ``[kinematics]`` is ``"G"``, ``D`` of
    ``[actuation]`` is ``"actuation_D"``."""
    if not section:
        return key
    return {"kinematics": "G", "dynamics": "f"}.get(section, f"{section}_{key}")


def _label(field: str) -> str:
    """How messages name a field: ``"actuation_D"`` is ``actuation D``."""
    return field.replace("_", " ")


def _check_mapping(
    value: Mapping[str, Any] | None, what: str, allowed: Sequence[str], required: Sequence[str]
) -> dict[str, Any]:
    """A ``{key: ...}`` argument (actuation, mechanics) checked for its keys; ``{}`` if ``None``."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ModelError(f"{what} must be a table with keys {', '.join(allowed)}, got {value!r}.", field=what)
    _check_keys(value, allowed, required, f"[{what}]", section=what)
    return dict(value)


# -- names ------------------------------------------------------------------------------------
def _check_text(value: object, what: str, *, required: bool = False) -> None:
    if not isinstance(value, str) or (required and not value.strip()):
        raise ModelError(f"{what!r} must be a{' non-empty' if required else ''} string, got {value!r}.", field=what)


def _declare(names: object, field: str) -> tuple[sp.Symbol, ...]:
    """Symbols for a list of declared names, each a valid, unreserved identifier."""
    if isinstance(names, (str, bytes)) or not isinstance(names, Sequence):
        raise ModelError(f"{_label(field)} must be a list of names, e.g. [\"x\", \"y\"]; got {names!r}.", field=field)
    return tuple(sp.Symbol(_check_identifier(name, field)) for name in names)


def _check_identifier(name: object, field: str) -> str:
    """``name`` in NFKC form, checked: a valid identifier, no keyword, not reserved.

    Python's parser reads identifiers in NFKC form (``ℓ`` is ``l``), so a declared name is
    checked, and becomes a symbol, in the form in which expressions will use it.
    """
    what = _label(field)
    if not isinstance(name, str):
        raise ModelError(f"{what}: names must be strings, got {name!r}.", field=field)
    scripts = script_characters(name)
    if scripts:
        raise ModelError(
            f"{what}: {name!r} is not a valid name: the superscript or subscript {scripts[0]!r} would read as "
            f"{normalized(scripts[0])!r}; use plain letters, digits and underscores (e.g. x1, theta_2).",
            field=field,
            entry=name,
        )
    plain = normalized(name)
    if keyword.iskeyword(plain):
        raise ModelError(
            f"{what}: {name!r} is a Python keyword, which expressions cannot use as a name; choose another "
            f"(e.g. {plain}_ or {plain}1).",
            field=field,
            entry=name,
        )
    if not plain.isidentifier():
        raise ModelError(
            f"{what}: {name!r} is not a valid name; use letters, digits and underscores, "
            "not starting with a digit (e.g. theta1, x_dot).",
            field=field,
            entry=name,
        )
    if plain in RESERVED_NAMES:
        reads = "" if plain == name else f" (it reads as {plain!r} after Unicode normalization, as Python reads names)"
        raise ModelError(
            f"{what}: {name!r} is reserved{reads}: {plain!r} is a function or constant in expressions; "
            "choose another name.",
            field=field,
            entry=name,
        )
    return plain


def _check_look_alikes(groups: Mapping[str, object]) -> None:
    """Refuse two declared names that differ as written but read alike (``ℓ`` and ``l``).

    ``groups`` maps a field (``"states"``, ``"parameters"``, ...) to its names as written.
    Names equal as written are left to the model's own check ("declared twice").
    """
    seen: dict[str, tuple[str, str]] = {}  # NFKC form -> (name as written, field)
    for field, names in groups.items():
        if isinstance(names, (str, bytes)) or not isinstance(names, (Sequence, Mapping)):
            continue
        for name in names:
            if not isinstance(name, str):
                continue
            first = seen.setdefault(normalized(name), (name, field))
            if first[0] != name:
                raise ModelError(
                    f"{_label(field)}: {name!r} and {first[0]!r} ({_label(first[1])}) are the same name after "
                    f"Unicode normalization (NFKC, as Python reads names: both read as {normalized(name)!r}); "
                    "rename one of them.",
                    field=field,
                    entry=name,
                )


def _velocities(q: tuple[sp.Symbol, ...], given: tuple[sp.Symbol, ...] | None) -> tuple[sp.Symbol, ...]:
    """The velocity states of a mechanical model: as given, or ``<q>_dot``."""
    return given if given is not None else tuple(sp.Symbol(f"{s.name}_dot") for s in q)


def _namespace(*groups: tuple[sp.Symbol, ...]) -> dict[str, sp.Symbol]:
    """All declared names, for the parser; which part may use which names is checked afterwards."""
    return {s.name: s for group in groups for s in group}


def _symbols(values: object, field: str) -> tuple[sp.Symbol, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise ModelError(f"{_label(field)} must be a list of symbols or names; got {values!r}.", field=field)
    return tuple(_symbol(value, field) for value in values)


def _symbol(value: object, field: str) -> sp.Symbol:
    if isinstance(value, sp.Symbol):
        return value
    if isinstance(value, str) and value:
        return sp.Symbol(value)
    raise ModelError(f"{_label(field)}: expected a SymPy Symbol or a name, got {value!r}.", field=field)


def _items(mapping: object, what: str) -> list[tuple[Any, Any]]:
    if mapping is None:
        return []
    if isinstance(mapping, Mapping):
        return list(mapping.items())
    if isinstance(mapping, Sequence) and not isinstance(mapping, str) and all(
        isinstance(item, tuple) and len(item) == 2 for item in mapping
    ):
        return list(mapping)
    raise ModelError(f"{what} must map names to values, e.g. {{l = 1.0}}; got {mapping!r}.", field=what)


def _rows(value: object, field: str) -> list[list[Any]]:
    """A rectangular list of rows, or a clear error."""
    what = _label(field)
    if isinstance(value, sp.MatrixBase):
        return value.tolist()
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not all(
        isinstance(row, Sequence) and not isinstance(row, (str, bytes)) for row in value
    ):
        raise ModelError(
            f"{what} must be a list of rows, one per state, each a list with one entry per input, "
            f"e.g. [[\"cos(theta)\", 0], ...]; got {value!r}.",
            field=field,
        )
    lengths = [len(row) for row in value]
    for i, length in enumerate(lengths[1:], start=2):
        if length != lengths[0]:
            raise ModelError(
                f"{what}: row {i} has {length} entries but row 1 has {lengths[0]}; "
                "every row needs one entry per input.",
                field=field,
                entry=f"row {i}",
            )
    return [list(row) for row in value]


def _entries(value: object, field: str) -> list[Any]:
    what = _label(field)
    if isinstance(value, sp.MatrixBase):
        if min(value.shape) > 1:
            raise ModelError(
                f"{what} must be a vector, got a {value.shape[0]} x {value.shape[1]} matrix.", field=field
            )
        return list(value)
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise ModelError(f"{what} must be a list with one entry per state, got {value!r}.", field=field)
    return list(value)


# -- SymPy objects (model_from_sympy) ----------------------------------------------------------
def _sympy_parameters(parameters: Mapping[SymbolLike, Any] | None) -> tuple[tuple[sp.Symbol, sp.Expr], ...]:
    pairs = _items(parameters, "parameters")
    return tuple(
        (_symbol(p, "parameters"), _sympy_value(v, f"parameter {str(p)!r}", field="parameters", entry=str(p)))
        for p, v in pairs
    )


def _sympy_value(value: object, where: str, *, field: str, entry: str | None) -> sp.Expr:
    """An exact SymPy expression (floats become rationals); strings are refused."""
    if isinstance(value, str):
        raise ModelError(
            f"{where}: got the string {value!r}; model_from_sympy takes SymPy expressions "
            "(use model_from_strings or a model file for text).",
            field=field,
            entry=entry,
        )
    if isinstance(value, bool):
        raise ModelError(f"{where}: {value!r} is not a number.", field=field, entry=entry)
    if isinstance(value, (int, float)):
        try:
            return exact_number(value)
        except ParseError as exc:
            raise ParseError(str(exc), field=field, entry=entry) from None
    try:
        expr = sp.sympify(value, strict=True)
    except (sp.SympifyError, TypeError) as exc:
        raise ModelError(
            f"{where}: cannot convert {value!r} to a SymPy expression ({exc}).", field=field, entry=entry
        ) from None
    return expr.xreplace({x: sp.Rational(str(x)) for x in expr.atoms(sp.Float)})


def _sympy_matrix(value: object, field: str) -> sp.ImmutableMatrix:
    rows, what = _rows(value, field), _label(field)
    return sp.ImmutableMatrix(
        len(rows),
        len(rows[0]) if rows else 0,
        [
            _sympy_value(e, f"{what}[{i}][{j}]", field=field, entry=f"row {i}, column {j}")
            for i, row in enumerate(rows, 1)
            for j, e in enumerate(row, 1)
        ],
    )


def _sympy_vector(value: object, field: str) -> list[sp.Expr]:
    what = _label(field)
    return [
        _sympy_value(e, f"{what}[{i}]", field=field, entry=f"entry {i}")
        for i, e in enumerate(_entries(value, field), start=1)
    ]


def _actuation_symbols(actuation: Actuation | Mapping[str, Any] | None) -> tuple[sp.Symbol, ...]:
    if actuation is None:
        return ()
    inputs = actuation.inputs if isinstance(actuation, Actuation) else actuation.get("inputs", ())
    return _symbols(inputs, "actuation_inputs")


def _sympy_actuation(actuation: Actuation | Mapping[str, Any] | None) -> Actuation | None:
    if actuation is None:
        return None
    if isinstance(actuation, Actuation):
        D, inputs = actuation.D, actuation.inputs
    else:
        act = _check_mapping(actuation, "actuation", SECTIONS["actuation"], _REQUIRED["actuation"])
        D, inputs = act["D"], act["inputs"]
    return Actuation(tuple(_sympy_vector(D, "actuation_D")), _symbols(inputs, "actuation_inputs"))


def _check_excluded(G: sp.MatrixBase, excluded: tuple[sp.Symbol, ...], field: str, rule: str) -> None:
    """Refuse entries of ``G`` that use any of the ``excluded`` symbols, quoting ``rule``."""
    for (i, j), entry in sorted(G.todok().items()):
        used = sorted(map(str, entry.free_symbols & set(excluded)))
        if used:
            raise ModelError(
                f"{_label(field)}[{i + 1}][{j + 1}] = {entry} uses {', '.join(used)}; {rule}.",
                field=field,
                entry=f"row {i + 1}, column {j + 1}",
            )


def _mechanics_to_drift(
    q: tuple[sp.Symbol, ...],
    u: tuple[sp.Symbol, ...],
    mechanics: Mapping[str, Any],
    params: Mapping[sp.Symbol, sp.Expr],
) -> tuple[tuple[sp.Symbol, ...], list[sp.Expr]]:
    """``M qddot = G(q) u`` as ``x = [q; qdot]``, ``f = [qdot; M^-1 G(q) u]``."""
    mech = _check_mapping(mechanics, "mechanics", SECTIONS["mechanics"], _REQUIRED["mechanics"])
    n = len(q)
    given = _symbols(mech["velocities"], "mechanics_velocities") if "velocities" in mech else None
    velocities = _velocities(q, given)
    if len(velocities) != n:
        raise ModelError(
            f"[mechanics] velocities: give one name per coordinate ({n}), got {len(velocities)}.",
            field="mechanics_velocities",
        )
    M, G = _sympy_matrix(mech["M"], "mechanics_M"), _sympy_matrix(mech["G"], "mechanics_G")
    if M.shape != (n, n):
        raise ModelError(
            f"[mechanics] M must be {n} x {n} (one row and column per coordinate), got {M.shape[0]} x {M.shape[1]}.",
            field="mechanics_M",
        )
    if G.shape != (n, len(u)):
        raise ModelError(
            f"[mechanics] G must be {n} x {len(u)} (one row per coordinate, one column per input), "
            f"got {G.shape[0]} x {G.shape[1]}.",
            field="mechanics_G",
        )
    _check_constant_mass(M, params)
    _check_excluded(G, u + velocities, "mechanics_G", _MECHANICS_G_RULE)
    acceleration = M.inv().applyfunc(sp.cancel) * G * sp.Matrix(u)
    return q + velocities, list(velocities) + list(acceleration)


def _check_constant_mass(M: sp.MatrixBase, params: Mapping[sp.Symbol, sp.Expr]) -> None:
    """``M`` must be constant and invertible at the parameters' values."""
    varying = sorted(map(str, M.free_symbols - set(params)))
    if varying:
        raise ModelError(
            f"[mechanics] M uses {varying}; M must be constant (numbers and parameters only).", field="mechanics_M"
        )
    determinant = sp.simplify(M.subs(params).det())
    if determinant == 0:
        raise ModelError(
            "[mechanics] M is singular (det M = 0 with the parameter values); the mass matrix must be invertible.",
            field="mechanics_M",
        )


def _setpoint(
    setpoint: Mapping[SymbolLike, Any] | Sequence[Any] | None, states: tuple[sp.Symbol, ...]
) -> tuple[sp.Expr, ...] | None:
    """One exact value per state: a full sequence, or a mapping with zeros for the others."""
    if setpoint is None:
        return None
    if not isinstance(setpoint, Mapping):
        return tuple(
            _sympy_value(v, f"setpoint[{i}]", field="setpoint", entry=f"entry {i}")
            for i, v in enumerate(_entries(setpoint, "setpoint"), 1)
        )
    index = _state_index(setpoint, states, "setpoint")
    values = [sp.Integer(0)] * len(states)
    for key, value in setpoint.items():
        values[index[normalized(str(key))]] = _sympy_value(
            value, f"setpoint {str(key)!r}", field="setpoint", entry=str(key)
        )
    return tuple(values)


def _state_index(keys: Mapping[SymbolLike, Any], states: tuple[sp.Symbol, ...], what: str) -> dict[str, int]:
    """Positions of the states by name; refuses keys that name no state."""
    # keyed by the NFKC form, as Python reads names: a key 'ℓ' names the state 'l'
    index = {normalized(s.name): i for i, s in enumerate(states)}
    given: dict[str, str] = {}
    for key in keys:
        plain = normalized(str(key))
        if plain not in index:
            raise ModelError(
                f"{what} names unknown state {str(key)!r}{did_you_mean(str(key), index)}; "
                f"states are {', '.join(index)}.",
                field=what,
                entry=str(key),
            )
        if plain in given:
            raise ModelError(
                f"{what} gives the state {plain!r} twice, as {given[plain]!r} and {str(key)!r} (they read alike "
                "after Unicode normalization, as Python reads names); keep one.",
                field=what,
                entry=str(key),
            )
        given[plain] = str(key)
    return index


def _bounds(
    bounds: Mapping[SymbolLike, Any] | None, states: tuple[sp.Symbol, ...]
) -> tuple[tuple[sp.Symbol, sp.Interval], ...]:
    """``(state, Interval)`` pairs in the order of the states."""
    if bounds is None:
        return ()
    bounds = dict(_items(bounds, "bounds"))
    index = _state_index(bounds, states, "bounds")
    intervals = {index[normalized(str(key))]: _interval(value, str(key)) for key, value in bounds.items()}
    return tuple((states[i], intervals[i]) for i in sorted(intervals))


def _interval(value: object, state: str) -> sp.Interval:
    """``[lower, upper]``, or ``[-b, b]`` for a single number ``b``, as an exact interval (the bounds of ``state``)."""
    where, located = f"bounds {state!r}", {"field": "bounds", "entry": state}
    if isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != 2:
            raise ModelError(f"{where}: give [lower, upper], got {value!r}.", **located)
        lower, upper = (_sympy_value(v, where, **located) for v in value)
    else:
        upper = _sympy_value(value, where, **located)
        lower = -upper
    for v in (lower, upper):
        if not (v.is_number and v.is_real and v.is_finite):
            raise ModelError(f"{where}: bounds must be finite real numbers, got {v}.", **located)
    if not isinstance(value, Sequence) and not bool(upper > 0):
        raise ModelError(f"{where}: a single number b means [-b, b] and must be positive, got {upper}.", **located)
    if not bool(lower < upper):
        raise ModelError(f"{where}: the lower bound {lower} must be below the upper bound {upper}.", **located)
    return sp.Interval(lower, upper)


def _check_bounds_contain_setpoint(model: Model) -> None:
    for (state, interval) in model.state_bounds:
        value = model.setpoint[model.states.index(state)]
        if not bool(interval.contains(value)):
            raise ModelError(
                f"model {model.name!r}: the setpoint {state.name} = {value} lies outside its bounds "
                f"[{interval.start}, {interval.end}]; move the setpoint or widen the bounds.",
                field="bounds",
                entry=state.name,
            )
