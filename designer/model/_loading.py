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

import os
import tomllib
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any, Mapping, Sequence

import sympy as sp

from ..errors import DesignerError, ModelError
from ._checks import (
    SECTIONS,
    SETTINGS_SECTIONS,
    SymbolLike,
    TOP_LEVEL_KEYS,
    _FORMAT_HELP,
    _G_RULE,
    _REQUIRED,
    _actuation_symbols,
    _bounds,
    _check_bounds_contain_setpoint,
    _check_excluded,
    _check_identifier,
    _check_keys,
    _check_look_alikes,
    _check_mapping,
    _check_text,
    _declare,
    _entries,
    _items,
    _label,
    _mechanics_to_drift,
    _namespace,
    _pose,
    _rows,
    _setpoint,
    _settings_sections,
    _symbols,
    _sympy_actuation,
    _sympy_matrix,
    _sympy_parameters,
    _sympy_vector,
    _velocities,
)
from ._model import Actuation, Model, Pose, g_shape_error
from ._parsing import did_you_mean, parse_number, parse_value

__all__ = ["library_models", "load_model", "model_from_strings", "model_from_sympy", "model_from_toml"]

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
    # a byte-order mark, as some Windows editors write it, is no part of the TOML text
    text = text.removeprefix("\ufeff")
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
    # names become symbols in NFKC form: two that read alike must be told apart while they differ
    _check_look_alikes({
        "states": states,
        "inputs": inputs,
        "parameters": [key for key, _ in _items(parameters, "parameters")],
        "mechanics_velocities": mech.get("velocities", ()),
        "actuation_inputs": act.get("inputs", ()),
    })
    names = _namespace(q, u, tuple(params), _velocities(q, velocities) if mech else (), act_inputs)
    return model_from_sympy(
        name,
        q,
        u,
        G=_parse_matrix(_G_shaped(name, G, q, u), names, "G"),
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
    if not key.endswith(".toml") and Path(key + ".toml").is_file():
        raise ModelError(f"{key!r} is neither a library model nor a model file; did you mean the file {key + '.toml'!r}?")
    path = Path(key)
    if key.endswith(".toml") or len(path.parts) > 1:  # meant as a path: say what is wrong with it
        if path.is_dir():
            raise ModelError(f"{key!r} is a folder, not a model file; give the path of a .toml model file in it.")
        missing = next((p for p in reversed(path.parents) if str(p) not in ("", ".") and not p.exists()), None)
        where = f" (there is no folder {str(missing)!r})" if missing is not None else ""
        raise ModelError(f"no such model file: {key!r}{where}; check the path, or give a library model "
                         f"({', '.join(files)}).")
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


# -- parsing strings (model_from_strings) ----------------------------------------------------------
def _parse_parameters(parameters: Mapping[str, Any] | None) -> dict[sp.Symbol, sp.Expr]:
    result = {}
    for name, value in _items(parameters, "parameters"):
        plain = _check_identifier(name, "parameters")
        result[sp.Symbol(plain)] = parse_number(value, where=f"parameter {name!r}", field="parameters", entry=name)
    return result


def _parse_numbers(values: Mapping[str, Any] | None, what: str) -> dict[str, sp.Expr] | None:
    if values is None:
        return None
    return {
        str(key): parse_number(value, where=f"{what} {key!r}", field=what, entry=str(key))
        for key, value in _items(values, what)
    }


def _G_shaped(name: str, G: object, q: tuple[sp.Symbol, ...], u: tuple[sp.Symbol, ...]) -> object:
    """``G`` once its shape matches the declared states and inputs (checked before its entries:
    a row too many names a state that ``states`` lacks, and that is the mistake to report, not
    the row's unknown name).  Names declared twice are left to the model's own check."""
    if G is None or len(set(q + u)) < len(q + u):
        return G
    rows = _rows(G, "G")
    shape = (len(rows), len(rows[0]) if rows else 0)
    if shape != (len(q), len(u)):
        raise g_shape_error(name, q, u, shape)
    return G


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
