"""Model entry: three ways to create a :class:`~designer.model._model.Model`, and the model library.

* :func:`model_from_toml` reads a model file (the format is in ``docs/model-format.md``);
* :func:`model_from_strings` takes the same pieces as Python lists and dicts of strings;
* :func:`model_from_sympy` takes SymPy symbols and expressions.

The first converts the file to the second, the second parses its strings with the
whitelist parser of :mod:`designer.model._parsing` and hands SymPy objects to the third,
so all three give equal models for equal input.  :func:`load_model` accepts a
library name (``"car"``) or a path; :func:`library_models` lists the library.

Examples
--------
>>> car = load_model("car")
>>> car.G[2, 0]
tan(phi)/l
>>> model = model_from_strings("unicycle", ["x", "y", "theta"], ["v1", "v2"],
...                            G=[["cos(theta)", 0], ["sin(theta)", 0], [0, 1]])
>>> model.kind
'driftless'
"""

from __future__ import annotations

import keyword
import os
import tomllib
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any, Mapping, Sequence

import sympy as sp

from ..errors import DesignerError, ModelError, ParseError
from ._model import Actuation, Model, Pose
from ._parsing import RESERVED_NAMES, did_you_mean, exact_number, parse_number, parse_value

__all__ = ["library_models", "load_model", "model_from_strings", "model_from_sympy", "model_from_toml"]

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
    "pose": ("position", "heading"),
    # design settings a model file may state (checked by designer.settings, which knows them)
    "cost": None,
    "controller": None,
    "closed_loop": None,
}

#: The sections that state design settings rather than the model itself.
SETTINGS_SECTIONS: tuple[str, ...] = ("cost", "controller", "closed_loop")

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


# -- the three entry points ----------------------------------------------------------------
def model_from_toml(path_or_text: str | os.PathLike[str], *, source: str | None = None) -> Model:
    """Create a model from a TOML model file, or from TOML text.

    Parameters
    ----------
    path_or_text:
        A path (``pathlib.Path``, or a one-line string naming an existing file or ending
        in ``.toml``), or the TOML text itself.
    source:
        Recorded as :attr:`Model.source` and used to prefix error messages; defaults to
        the path (empty for text).

    Returns
    -------
    Model

    Raises
    ------
    ModelError
        For unreadable files, TOML syntax errors (with line and column), missing or
        unknown keys, wrong types or shapes, non-numeric parameters, ...; the message
        starts with the file name.
    ParseError
        For expressions outside the whitelist of :mod:`designer.model._parsing`.
    DomainError
        If the setpoint lies outside the model's domain.

    Examples
    --------
    >>> text = '''
    ... name = "Brockett integrator"
    ... states = ["x1", "x2", "x3"]
    ... inputs = ["v1", "v2"]
    ... [kinematics]
    ... G = [[1, 0], [0, 1], ["-x2", "x1"]]
    ... '''
    >>> model_from_toml(text).G.shape
    (3, 2)
    """
    text, label = _read_toml_source(path_or_text)
    label = source if source is not None else label
    prefix = f"{label}: " if label else ""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"{prefix}invalid TOML: {exc}; {_FORMAT_HELP}.") from None
    try:
        return model_from_strings(**_table_to_arguments(data), source=label)
    except DesignerError as exc:
        if not prefix:
            raise
        raise type(exc)(f"{prefix}{exc}", field=exc.field, entry=exc.entry) from None


def model_from_strings(
    name: str,
    states: Sequence[str],
    inputs: Sequence[str],
    G: Sequence[Sequence[str | int | float]] | None = None,
    f: Sequence[str | int | float] | None = None,
    parameters: Mapping[str, str | int | float] | None = None,
    setpoint: Mapping[str, str | int | float] | None = None,
    actuation: Mapping[str, Sequence[str | int | float]] | None = None,
    mechanics: Mapping[str, Any] | None = None,
    state_bounds: Mapping[str, Sequence[str | int | float] | str | int | float] | None = None,
    description: str = "",
    source: str = "",
    pose: Mapping[str, Any] | None = None,
    settings: Mapping[str, Mapping[str, Any]] | None = None,
) -> Model:
    """Create a model from names and expression strings (the content of a model file).

    Parameters
    ----------
    name:
        Human-readable name.
    states, inputs:
        Names of the states ``q`` and inputs ``v`` (or ``x`` and ``u``).
    G:
        Driftless kinematics ``qdot = G(q) v``: one row per state, one entry per input.
    f:
        Dynamics with drift ``xdot = f(x, u)``: one entry per state.
    parameters:
        Parameter names and numeric values (numbers or strings such as ``"pi/6"``).
    setpoint:
        Values of some states at the setpoint (the others are zero).
    actuation:
        ``{"D": [...], "inputs": [...]}``: actuator dynamics ``vdot = diag(D) u`` of the
        second-order extension (5).
    mechanics:
        ``{"M": [[...]], "G": [[...]], "velocities": [...]}`` for ``M qddot = G(q) u``
        with constant invertible ``M``; ``states`` are then the coordinates ``q``, the
        model's states ``[q; qdot]`` (velocities named ``<q>_dot`` unless given).
    state_bounds:
        ``{state: [lower, upper]}``, or ``{state: b}`` for ``[-b, b]``.
    description, source:
        Free text and origin, stored on the model.
    pose:
        ``{"position": [x, y], "heading": theta}``: which states are the planar position
        and the heading (for start poses, the parking accuracy and the path plot).
    settings:
        ``{section: {key: value}}`` for the sections ``cost``, ``controller`` and
        ``closed_loop``: design settings the model states (read by
        :func:`designer.settings.design_settings`).

    Returns
    -------
    Model

    Raises
    ------
    ModelError, ParseError, DomainError
        As for :func:`model_from_toml`.

    Notes
    -----
    Exactly one of ``G``, ``f`` and ``mechanics`` is given.  Numbers become exact
    rationals (``0.1`` -> ``1/10``).
    """
    q = _declare(states, "states")
    u = _declare(inputs, "inputs")
    params = _parse_parameters(parameters)
    mech = _check_mapping(mechanics, "mechanics", SECTIONS["mechanics"], _REQUIRED["mechanics"])
    act = _check_mapping(actuation, "actuation", SECTIONS["actuation"], _REQUIRED["actuation"])
    velocities = _declare(mech["velocities"], "mechanics_velocities") if "velocities" in mech else None
    act_inputs = _declare(act["inputs"], "actuation_inputs") if act else ()
    names = _namespace(q, u, tuple(params), _velocities(q, velocities) if mech else (), act_inputs)
    return model_from_sympy(
        name,
        q,
        u,
        G=_parse_matrix(G, names, "G"),
        f=_parse_vector(f, names, "f"),
        parameters=params,
        setpoint=_parse_numbers(setpoint, "setpoint"),
        actuation=Actuation(_parse_vector(act["D"], names, "actuation_D"), act_inputs) if act else None,
        mechanics=_parse_mechanics(mech, names, velocities),
        state_bounds=_parse_bounds(state_bounds),
        description=description,
        source=source,
        pose=pose,
        settings=settings,
    )


def model_from_sympy(
    name: str,
    states: Sequence[SymbolLike],
    inputs: Sequence[SymbolLike],
    G: sp.MatrixBase | Sequence[Sequence[Any]] | None = None,
    f: sp.MatrixBase | Sequence[Any] | None = None,
    parameters: Mapping[SymbolLike, Any] | None = None,
    setpoint: Mapping[SymbolLike, Any] | Sequence[Any] | None = None,
    actuation: Actuation | Mapping[str, Sequence[Any]] | None = None,
    mechanics: Mapping[str, Any] | None = None,
    state_bounds: Mapping[SymbolLike, Sequence[Any] | Any] | None = None,
    description: str = "",
    source: str = "",
    pose: Pose | Mapping[str, Any] | None = None,
    settings: Mapping[str, Mapping[str, Any]] | None = None,
) -> Model:
    """Create a model from SymPy symbols and expressions.

    Parameters
    ----------
    name:
        Human-readable name.
    states, inputs:
        Symbols (or names) of the states and inputs.
    G, f, mechanics:
        Exactly one: ``G`` (a matrix or nested lists) for driftless kinematics, ``f``
        (a vector) for dynamics with drift, or ``{"M": ..., "G": ..., "velocities": ...}``
        for ``M qddot = G(q) u`` (see :func:`model_from_strings`).
    parameters:
        ``{symbol: value}`` with numeric values; floats become exact rationals.
    setpoint:
        ``{state: value}`` (others zero) or one value per state.
    actuation:
        An :class:`~designer.model._model.Actuation` or ``{"D": [...], "inputs": [...]}``.
    state_bounds:
        ``{state: (lower, upper)}``, or ``{state: b}`` for ``[-b, b]``.
    description, source:
        Free text and origin, stored on the model.
    pose, settings:
        As for :func:`model_from_strings`.

    Returns
    -------
    Model

    Raises
    ------
    ModelError
        For strings where SymPy objects are expected (use :func:`model_from_strings`),
        inconsistent shapes or names, a singular mass matrix, bounds that exclude the
        setpoint, ...
    DomainError
        If the setpoint lies outside the model's domain.

    Examples
    --------
    >>> x, y, theta, v1, v2 = sp.symbols("x y theta v1 v2")
    >>> G = sp.Matrix([[sp.cos(theta), 0], [sp.sin(theta), 0], [0, 1]])
    >>> model_from_sympy("unicycle", [x, y, theta], [v1, v2], G=G).n
    3
    """
    _check_text(name, "name", required=True)
    _check_text(description, "description")
    q = _symbols(states, "states")
    u = _symbols(inputs, "inputs")
    params = _sympy_parameters(parameters)
    if mechanics is not None:
        if G is not None or f is not None:
            raise ModelError(
                f"model {name!r}: give exactly one of [kinematics] G, [dynamics] f and [mechanics]; "
                "got [mechanics] and another."
            )
        q, f = _mechanics_to_drift(q, u, mechanics, dict(params))
    G_matrix = None if G is None else _sympy_matrix(G, "G")
    if G_matrix is not None:
        _check_excluded(G_matrix, u + _actuation_symbols(actuation), "G", _G_RULE)
    model = Model(
        name=name,
        states=q,
        inputs=u,
        parameters=params,
        setpoint=_setpoint(setpoint, q),
        G=G_matrix,
        f=None if f is None else sp.ImmutableMatrix(_sympy_vector(f, "f")),
        actuation=_sympy_actuation(actuation),
        description=description,
        source=source,
        state_bounds=_bounds(state_bounds, q),
        pose=_pose(pose, q),
        settings=_settings_sections(settings),
    )
    _check_bounds_contain_setpoint(model)
    return model


def _pose(pose: Pose | Mapping[str, Any] | None, states: tuple[sp.Symbol, ...]) -> Pose | None:
    """Check a ``[pose]`` table against the states (it names states, never creates them)."""
    if pose is None or isinstance(pose, Pose):
        return pose
    if not isinstance(pose, Mapping):
        raise ModelError(f"[pose] must be a table such as position = [\"x\", \"y\"], heading = \"theta\"; got {pose!r}.")
    names = [s.name for s in states]
    position = pose.get("position")
    heading = pose.get("heading")
    if position is not None:
        if not (isinstance(position, (list, tuple)) and len(position) == 2 and all(isinstance(p, str) for p in position)):
            raise ModelError(f"[pose] position must name two states, e.g. [\"x\", \"y\"]; got {position!r}.")
    if heading is not None and not isinstance(heading, str):
        raise ModelError(f"[pose] heading must name one state, e.g. \"theta\"; got {heading!r}.")
    for name in [*(position or ()), *([heading] if heading else [])]:
        if name not in names:
            raise ModelError(f"[pose] names {name!r}, which is not a state; the states are {', '.join(names)}.")
    return Pose(position=tuple(position) if position else None, heading=heading)


def _settings_sections(settings: Mapping[str, Mapping[str, Any]] | None) -> tuple:
    """``{section: {key: value}}`` as sorted pairs (the values are checked where they are used)."""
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
        out.append((section, tuple(sorted(table.items()))))
    return tuple(sorted(out))


# -- the library and load_model --------------------------------------------------------------
def library_models() -> dict[str, str]:
    """The built-in model library: name -> first line of its description.

    Returns
    -------
    dict
        Sorted by name, e.g. ``{"boat": "Boat-like vehicle ...", "car": ..., ...}``.

    Examples
    --------
    >>> "car" in library_models()
    True
    """
    result = {}
    for name, file in _library_files().items():
        description = tomllib.loads(file.read_text(encoding="utf-8")).get("description", "")
        result[name] = description.strip().splitlines()[0] if description.strip() else ""
    return result


def load_model(spec: str | os.PathLike[str]) -> Model:
    """Load a library model by name (``"car"``) or a model file by path.

    Parameters
    ----------
    spec:
        A name from :func:`library_models` or a path to a ``.toml`` model file.

    Returns
    -------
    Model
        With :attr:`Model.source` ``"library:<name>"`` or the path.

    Raises
    ------
    ModelError
        If ``spec`` is neither (the message lists the library), or the file is invalid.

    Examples
    --------
    >>> load_model("diffdrive").source
    'library:diffdrive'
    """
    files = _library_files()
    key = os.fspath(spec)
    if key in files:
        return model_from_toml(files[key].read_text(encoding="utf-8"), source=f"library:{key}")
    if Path(key).is_file():
        return model_from_toml(Path(key))
    raise ModelError(
        f"{key!r} is neither a library model nor a model file{did_you_mean(key, files)}; library models are "
        f"{', '.join(files)}; or give the path of a .toml model file ({_FORMAT_HELP})."
    )


def _library_files() -> dict[str, Traversable]:
    folder = resources.files("designer.model") / "library"
    files = {entry.name[: -len(".toml")]: entry for entry in folder.iterdir() if entry.name.endswith(".toml")}
    return dict(sorted(files.items()))


# -- TOML -------------------------------------------------------------------------------------
def _read_toml_source(path_or_text: str | os.PathLike[str]) -> tuple[str, str]:
    """Return ``(text, label)``; the label is the path, or empty for text."""
    if isinstance(path_or_text, str) and ("\n" in path_or_text or not _looks_like_path(path_or_text)):
        if "\n" not in path_or_text and "=" not in path_or_text:
            raise ModelError(
                f"{path_or_text!r} is neither TOML text nor an existing file; give a .toml path or TOML text "
                "(for a library model use load_model)."
            )
        return path_or_text, ""
    path = Path(path_or_text)
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except FileNotFoundError:
        raise ModelError(f"model file {str(path)!r} not found; check the path.") from None
    except IsADirectoryError:
        raise ModelError(f"{str(path)!r} is a directory; give the path of a .toml model file.") from None
    except UnicodeDecodeError as exc:
        message = f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start}); save the file as UTF-8."
        raise ModelError(message) from None
    except OSError as exc:
        raise ModelError(f"cannot read model file {str(path)!r}: {exc.strerror}.") from None


def _looks_like_path(text: str) -> bool:
    return text.endswith(".toml") or Path(text).is_file()


def _table_to_arguments(data: Mapping[str, Any]) -> dict[str, Any]:
    """Check a parsed model file's keys and sections; return ``model_from_strings`` arguments."""
    allowed = TOP_LEVEL_KEYS + tuple(SECTIONS)
    _check_keys(data, allowed, _REQUIRED[""], "the model file", sections=tuple(SECTIONS), section="")
    tables = {section: _section(data, section) for section in SECTIONS}
    return {
        "name": data["name"],
        "description": data.get("description", ""),
        "states": data["states"],
        "inputs": data["inputs"],
        "G": tables["kinematics"]["G"] if tables["kinematics"] else None,
        "f": tables["dynamics"]["f"] if tables["dynamics"] else None,
        "parameters": tables["parameters"],
        "setpoint": tables["setpoint"],
        "actuation": tables["actuation"],
        "mechanics": tables["mechanics"],
        "state_bounds": tables["bounds"],
        "pose": tables["pose"],
        "settings": {s: tables[s] for s in SETTINGS_SECTIONS if tables[s] is not None} or None,
    }


def _section(data: Mapping[str, Any], section: str) -> dict[str, Any] | None:
    if section not in data:
        return None
    table = data[section]
    if not isinstance(table, dict):
        raise ModelError(
            f"[{section}] must be a section (a [{section}] line followed by key = value lines), got {table!r}.",
            field=section,
        )
    keys = SECTIONS[section]
    if keys is not None:
        _check_keys(table, keys, _REQUIRED.get(section, ()), f"[{section}]", section=section)
    return table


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
        raise ModelError(
            f"{what}: unknown key(s) {', '.join(map(repr, unknown))}{did_you_mean(unknown[0], allowed)}; "
            f"allowed are {listed}.",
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
    for name in names:
        _check_identifier(name, field)
    return tuple(sp.Symbol(name) for name in names)


def _check_identifier(name: object, field: str) -> None:
    what = _label(field)
    if not isinstance(name, str):
        raise ModelError(f"{what}: names must be strings, got {name!r}.", field=field)
    if not name.isidentifier() or keyword.iskeyword(name):
        raise ModelError(
            f"{what}: {name!r} is not a valid name; use letters, digits and underscores, "
            "not starting with a digit (e.g. theta1, x_dot).",
            field=field,
            entry=name,
        )
    if name in RESERVED_NAMES:
        raise ModelError(
            f"{what}: {name!r} is reserved (a function or constant in expressions); choose another name.",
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


# -- parsing strings (model_from_strings) ----------------------------------------------------------
def _parse_parameters(parameters: Mapping[str, Any] | None) -> dict[sp.Symbol, sp.Expr]:
    result = {}
    for name, value in _items(parameters, "parameters"):
        _check_identifier(name, "parameters")
        result[sp.Symbol(name)] = parse_number(value, where=f"parameter {name!r}", field="parameters", entry=name)
    return result


def _parse_numbers(values: Mapping[str, Any] | None, what: str) -> dict[str, sp.Expr] | None:
    if values is None:
        return None
    return {
        str(key): parse_number(value, where=f"{what} {key!r}", field=what, entry=str(key))
        for key, value in _items(values, what)
    }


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


def _parse_matrix(rows: object, names: Mapping[str, sp.Symbol], field: str) -> list[list[sp.Expr]] | None:
    if rows is None:
        return None
    what = _label(field)
    return [
        [
            parse_value(entry, names, where=f"{what}[{i}][{j}]", field=field, entry=f"row {i}, column {j}")
            for j, entry in enumerate(row, start=1)
        ]
        for i, row in enumerate(_rows(rows, field), start=1)
    ]


def _parse_vector(values: object, names: Mapping[str, sp.Symbol], field: str) -> list[sp.Expr] | None:
    if values is None:
        return None
    what = _label(field)
    return [
        parse_value(entry, names, where=f"{what}[{i}]", field=field, entry=f"entry {i}")
        for i, entry in enumerate(_entries(values, field), start=1)
    ]


def _parse_mechanics(
    mech: Mapping[str, Any], names: Mapping[str, sp.Symbol], velocities: tuple[sp.Symbol, ...] | None
) -> dict[str, Any] | None:
    if not mech:
        return None
    parsed = {"M": _parse_matrix(mech["M"], names, "mechanics_M"), "G": _parse_matrix(mech["G"], names, "mechanics_G")}
    if velocities is not None:
        parsed["velocities"] = velocities
    return parsed


def _parse_bounds(bounds: Mapping[str, Any] | None) -> dict[str, sp.Expr | list[sp.Expr]] | None:
    """Parse the numbers of ``{state: [lower, upper] or b}``; :func:`_interval` checks the shape."""
    if bounds is None:
        return None
    result: dict[str, sp.Expr | list[sp.Expr]] = {}
    for name, value in _items(bounds, "bounds"):
        where = f"bounds {name!r}"
        if isinstance(value, Sequence) and not isinstance(value, str):
            result[str(name)] = [parse_number(v, where=where, field="bounds", entry=str(name)) for v in value]
        else:
            result[str(name)] = parse_number(value, where=where, field="bounds", entry=str(name))
    return result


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
        values[index[str(key)]] = _sympy_value(value, f"setpoint {str(key)!r}", field="setpoint", entry=str(key))
    return tuple(values)


def _state_index(keys: Mapping[SymbolLike, Any], states: tuple[sp.Symbol, ...], what: str) -> dict[str, int]:
    """Positions of the states by name; refuses keys that name no state."""
    index = {s.name: i for i, s in enumerate(states)}
    for key in keys:
        if str(key) not in index:
            raise ModelError(
                f"{what} names unknown state {str(key)!r}{did_you_mean(str(key), index)}; "
                f"states are {', '.join(index)}.",
                field=what,
                entry=str(key),
            )
    return index


def _bounds(
    bounds: Mapping[SymbolLike, Any] | None, states: tuple[sp.Symbol, ...]
) -> tuple[tuple[sp.Symbol, sp.Interval], ...]:
    """``(state, Interval)`` pairs in the order of the states."""
    if bounds is None:
        return ()
    bounds = dict(_items(bounds, "bounds"))
    index = _state_index(bounds, states, "bounds")
    intervals = {index[str(key)]: _interval(value, str(key)) for key, value in bounds.items()}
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
