"""Model entry: the whitelist parser, the three ways to build a model, the library, ``designer models``."""

from __future__ import annotations

import builtins
import dataclasses
import json
import re
from pathlib import Path

import pytest
import sympy as sp

from designer.cli import main
from designer.errors import DomainError, ModelError, ParseError
from designer.model._loading import (
    library_models,
    load_model,
    model_from_strings,
    model_from_sympy,
    model_from_toml,
)
from designer.model._model import Actuation, Model
from designer.model._parsing import parse_expression, parse_number, parse_value

x, y, theta, phi, l = sp.symbols("x y theta phi l")
NAMES = {"x": x, "y": y, "theta": theta, "phi": phi, "l": l}

CAR_TOML = """
name = "kinematic car"
description = "the paper's car"
states = ["x", "y", "theta", "phi"]
inputs = ["v1", "v2"]

[parameters]
l = 1.0
c_v = 0.1
c_theta = 10

[kinematics]
G = [["cos(theta)", "0"], ["sin(theta)", "0"], ["tan(phi)/l", "0"], ["0", "1"]]

[setpoint]
phi = "pi/6"

[actuation]
D = ["c_v", "c_theta"]
inputs = ["u1", "u2"]

[bounds]
phi = ["-pi/3", "pi/3"]
"""

BOAT_TOML = """
name = "boat"
states = ["x", "y", "theta"]
inputs = ["u1", "u2"]
[parameters]
m = 10
I = 2
[mechanics]
M = [["m", 0, 0], [0, "m", 0], [0, 0, "I"]]
G = [["cos(theta)", 0], ["sin(theta)", 0], [0, 1]]
"""

EXPECTED_LIBRARY = {
    "diffdrive", "car", "unicycle", "car-trailer-1", "car-trailer-2", "car-trailer-3",
    "chained-4", "chained-5", "chained-6", "chained-7", "chained-8", "brockett",
    "boat", "hovercraft", "diffdrive-dynamic", "chained-second-order",
}  # fmt: skip
DRIFT_MODELS = {"boat", "hovercraft", "diffdrive-dynamic", "chained-second-order"}


def assert_same_model(a: Model, b: Model) -> None:
    """Field-by-field equality, except where the model came from."""
    for field in dataclasses.fields(Model):
        if field.name != "source":
            assert getattr(a, field.name) == getattr(b, field.name), field.name


# -- the parser --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("0.1", sp.Rational(1, 10)),
        ("1e-3", sp.Rational(1, 1000)),
        ("2**-1", sp.Rational(1, 2)),
        ("pi/6", sp.pi / 6),
        ("tan(phi)/l", sp.tan(phi) / l),
        ("-x + (+y)", y - x),
        ("0.5*x**2", x**2 / 2),
        ("atan2(y, x)", sp.atan2(y, x)),
        ("abs(x) + Abs(y)", sp.Abs(x) + sp.Abs(y)),
        ("sqrt(x) * exp(y) - log(l)", sp.sqrt(x) * sp.exp(y) - sp.log(l)),
        ("sinh(x) + cosh(y) + tanh(theta) + atan(phi)", sp.sinh(x) + sp.cosh(y) + sp.tanh(theta) + sp.atan(phi)),
        ("  cos(theta)  ", sp.cos(theta)),
        ("+".join(["x"] * 150), 150 * x),
    ],
)
def test_parser_accepts_the_whitelist(text: str, expected: sp.Expr) -> None:
    result = parse_expression(text, NAMES, where="test")
    assert result == expected
    assert not result.atoms(sp.Float)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("__import__('os').system('x')", "only whitelisted functions may be called, by name"),
        ("__import__('os')", "unsupported function '__import__'"),
        ("().__class__", "attribute access is not allowed"),
        ("x.real", r"attribute access is not allowed in 'x.real'"),
        ("lambda: 1", "lambda expressions are not allowed"),
        ('eval("1")', "unsupported function 'eval' in 'eval\\(\"1\"\\)'; allowed functions are Abs, abs, atan"),
        ("exec('1')", "unsupported function 'exec'"),
        ("tan(thta)/l", r"unknown name 'thta' \(did you mean 'theta'\?\) in 'tan\(thta\)/l'; declared names are x, y"),
        ("x[0]", "subscripts"),
        ("x < 1", "comparisons are not allowed"),
        ("x and y", "'and'/'or' are not allowed"),
        ("x if y else 1", "conditional expressions"),
        ("(x := 1)", r"assignments \(:=\)"),
        ("'cos(x)'", "strings are not allowed"),
        ("1j", "complex numbers are not allowed"),
        ("True", "True is not a number"),
        ("[x]", "lists are not allowed"),
        ("sin(x=1)", "keyword arguments are not allowed"),
        ("sin(x, y)", r"sin\(\) takes 1 argument, got 2"),
        ("atan2(x)", r"atan2\(\) takes 2 arguments, got 1"),
        ("sin(*[x])", "starred arguments are not allowed"),
        ("sin", "function 'sin' used without arguments"),
        ("x ^ 2", "operator '\\^' is not supported .*; use \\*\\* for powers"),
        ("x // 2", "operator '//' is not supported"),
        ("x % 2", "operator '%' is not supported"),
        ("~x", "operator '~' is not supported"),
        ("not x", "operator 'not' is not supported"),
        ("sin(x", "syntax error"),
        ("x +", "syntax error"),
        ("", "empty expression"),
        ("1/0", "undefined value"),
        ("log(0)", "undefined value"),
        ("2**2**2**100", "number too large"),
        ("(10**100)**10000", "number too large"),
        ("1e999", "number too large"),
        ("-" * 300 + "x", "nested more than 200 levels"),
        ("x" * 10_001, "longer than 10000 characters"),
    ],
)
def test_parser_refuses_everything_else(text: str, match: str) -> None:
    with pytest.raises(ParseError, match=match) as info:
        parse_expression(text, NAMES, where="G[3][1]")
    assert str(info.value).startswith("G[3][1]: ")
    assert "\n" not in str(info.value)


def test_parser_never_evaluates_user_text(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    marker = tmp_path / "pwned"
    payload = f"__import__('os').system('touch {marker}')"
    texts = (payload, "sin(x)**2", "tan(phi)/l")
    evaluated: list[str] = []

    def guard(original):  # eval/exec stay available to imports, but never see the user's text
        def guarded(source, *args, **kwargs):
            if isinstance(source, str) and any(text in source for text in texts):
                evaluated.append(source)
            return original(source, *args, **kwargs)

        return guarded

    def parse_expr(*args: object, **kwargs: object) -> None:
        evaluated.append(str(args[0]))

    monkeypatch.setattr(builtins, "eval", guard(builtins.eval))
    monkeypatch.setattr(builtins, "exec", guard(builtins.exec))
    monkeypatch.setattr("sympy.parsing.sympy_parser.parse_expr", parse_expr)
    with pytest.raises(ParseError):
        parse_expression(payload, NAMES, where="f[1]")
    assert parse_expression("sin(x)**2", NAMES, where="f[1]") == sp.sin(x) ** 2
    assert load_model("car").G[2, 0] == sp.tan(phi) / l
    assert evaluated == [] and not marker.exists()


def test_parse_value_accepts_numbers_and_refuses_other_types() -> None:
    assert parse_value(0.25, NAMES, where="G[1][1]") == sp.Rational(1, 4)
    assert parse_value(3, NAMES, where="G[1][1]") == 3
    with pytest.raises(ParseError, match=r"G\[1\]\[1\]: expected a number or an expression string, got \[1\]"):
        parse_value([1], NAMES, where="G[1][1]")
    with pytest.raises(ParseError, match="expected a number or an expression string, got True"):
        parse_value(True, NAMES, where="G[1][1]")


@pytest.mark.parametrize(
    ("value", "expected"),
    [("pi/6", sp.pi / 6), (0.1, sp.Rational(1, 10)), (2, sp.Integer(2)), ("-sqrt(2)/2", -sp.sqrt(2) / 2)],
)
def test_parse_number(value: object, expected: sp.Expr) -> None:
    assert parse_number(value, where="setpoint 'phi'") == expected


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("m/2", "parameter 'J': non-numeric value: 'm' is a name"),
        (True, "parameter 'J': non-numeric value True"),
        ([1, 2], "parameter 'J': non-numeric value"),
        ("sqrt(-1)", "not a finite real number"),
        (float("nan"), "not a finite number"),
        ("tan(pi/2)", "undefined value"),
    ],
)
def test_parse_number_refuses_non_numbers(value: object, match: str) -> None:
    with pytest.raises(ModelError, match=match):
        parse_number(value, where="parameter 'J'")


# -- three ways, one model -----------------------------------------------------------------------
def car_from_strings() -> Model:
    return model_from_strings(
        "kinematic car",
        ["x", "y", "theta", "phi"],
        ["v1", "v2"],
        G=[["cos(theta)", 0], ["sin(theta)", 0], ["tan(phi)/l", 0], [0, 1]],
        parameters={"l": "1", "c_v": 0.1, "c_theta": "10"},
        setpoint={"phi": "pi/6"},
        actuation={"D": ["c_v", "c_theta"], "inputs": ["u1", "u2"]},
        state_bounds={"phi": ["-pi/3", "pi/3"]},
        description="the paper's car",
    )


def car_from_sympy() -> Model:
    c_v, c_theta, v1, v2, u1, u2 = sp.symbols("c_v c_theta v1 v2 u1 u2")
    G = sp.Matrix([[sp.cos(theta), 0], [sp.sin(theta), 0], [sp.tan(phi) / l, 0], [0, 1]])
    return model_from_sympy(
        "kinematic car",
        [x, y, theta, phi],
        [v1, v2],
        G=G,
        parameters={l: 1.0, c_v: sp.Float(0.1), c_theta: 10},
        setpoint={phi: sp.pi / 6},
        actuation=Actuation((c_v, c_theta), (u1, u2)),
        state_bounds={phi: (-sp.pi / 3, sp.pi / 3)},
        description="the paper's car",
    )


def test_three_ways_give_equal_car_models() -> None:
    from_toml, from_strings, from_sympy = model_from_toml(CAR_TOML), car_from_strings(), car_from_sympy()
    assert_same_model(from_toml, from_strings)
    assert_same_model(from_toml, from_sympy)
    assert from_toml == from_strings == from_sympy  # same source (empty) too
    # ... and the common content is the paper's car, not an empty model:
    assert from_toml.G == sp.ImmutableMatrix([[sp.cos(theta), 0], [sp.sin(theta), 0], [sp.tan(phi) / l, 0], [0, 1]])
    assert dict((p.name, v) for p, v in from_toml.parameters) == {"l": 1, "c_v": sp.Rational(1, 10), "c_theta": 10}
    assert from_toml.setpoint == (0, 0, 0, sp.pi / 6)
    assert from_toml.actuation.D == (sp.Symbol("c_v"), sp.Symbol("c_theta"))
    assert from_toml.state_bounds == ((phi, sp.Interval(-sp.pi / 3, sp.pi / 3)),)
    assert model_from_toml(CAR_TOML.replace('["-pi/3", "pi/3"]', '"pi/3"')).state_bounds == from_toml.state_bounds


def test_three_ways_give_equal_boat_models_via_mechanics() -> None:
    m, I, u1, u2 = sp.symbols("m I u1 u2")
    from_sympy = model_from_sympy(
        "boat",
        [x, y, theta],
        [u1, u2],
        parameters={m: 10, I: 2},
        mechanics={"M": sp.diag(m, m, I), "G": [[sp.cos(theta), 0], [sp.sin(theta), 0], [0, 1]]},
    )
    from_strings = model_from_strings(
        "boat",
        ["x", "y", "theta"],
        ["u1", "u2"],
        parameters={"m": 10, "I": 2},
        mechanics={"M": [["m", 0, 0], [0, "m", 0], [0, 0, "I"]], "G": [["cos(theta)", 0], ["sin(theta)", 0], [0, 1]]},
    )
    from_toml = model_from_toml(BOAT_TOML)
    assert from_toml == from_strings == from_sympy
    dots = sp.symbols("x_dot y_dot theta_dot")
    assert from_toml.states == (x, y, theta, *dots)
    # the paper's (16): f = (xdot, ydot, thetadot, u1 cos(theta)/m, u1 sin(theta)/m, u2/I)
    assert from_toml.f == sp.ImmutableMatrix([*dots, u1 * sp.cos(theta) / m, u1 * sp.sin(theta) / m, u2 / I])


def test_drift_models_from_strings_and_sympy_agree() -> None:
    v1, v2, u1, u2, m, J = sp.symbols("v1 v2 u1 u2 m J")
    f = [v1 * sp.cos(theta), v1 * sp.sin(theta), v2, u1 / m, u2 / J]
    from_sympy = model_from_sympy("dd", [x, y, theta, v1, v2], [u1, u2], f=sp.Matrix(f), parameters={m: 2, J: 1})
    from_strings = model_from_strings(
        "dd",
        ["x", "y", "theta", "v1", "v2"],
        ["u1", "u2"],
        f=["v1*cos(theta)", "v1*sin(theta)", "v2", "u1/m", "u2/J"],
        parameters={"m": 2, "J": 1},
    )
    assert from_sympy == from_strings
    assert from_sympy.kind == "drift" and from_sympy.f[3] == u1 / m


def test_model_from_toml_reads_paths_and_records_the_source(tmp_path: Path) -> None:
    path = tmp_path / "car.toml"
    path.write_text(CAR_TOML, encoding="utf-8")
    from_path, from_name = model_from_toml(path), model_from_toml(str(path))
    assert from_path.source == from_name.source == str(path)
    assert_same_model(from_path, model_from_toml(CAR_TOML))
    assert load_model(str(path)) == from_path
    assert model_from_toml(CAR_TOML, source="mine").source == "mine"


def test_model_from_sympy_refuses_strings() -> None:
    v1, v2 = sp.symbols("v1 v2")
    with pytest.raises(ModelError, match=r"G\[1\]\[1\]: got the string 'cos\(theta\)'; model_from_sympy takes SymPy"):
        model_from_sympy("u", [x, y, theta], [v1, v2], G=[["cos(theta)", 0], [0, 0], [0, 1]])


def test_a_setpoint_may_be_a_full_tuple() -> None:
    v1, v2 = sp.symbols("v1 v2")
    G = [[sp.cos(theta), 0], [sp.sin(theta), 0], [0, 1]]
    model = model_from_sympy("u", [x, y, theta], [v1, v2], G=G, setpoint=(1, 0.5, 0))
    assert model.setpoint == (1, sp.Rational(1, 2), 0)


# -- the library ------------------------------------------------------------------------------------
def test_library_lists_the_shipped_models() -> None:
    models = library_models()
    assert EXPECTED_LIBRARY <= set(models)
    assert list(models) == sorted(models)
    for name, description in models.items():
        assert description and "\n" not in description, name


SHIPPED = sorted(EXPECTED_LIBRARY | set(library_models()))  # a model added later is tested too


@pytest.mark.parametrize("name", SHIPPED)
def test_every_library_model_loads(name: str) -> None:
    model = load_model(name)
    assert model.source == f"library:{name}"
    if name in EXPECTED_LIBRARY:
        assert model.kind == ("drift" if name in DRIFT_MODELS else "driftless")
    assert model.description.strip() and model.name
    assert all(v == 0 for v in model.setpoint)


def _bracket(X: sp.Matrix, Y: sp.Matrix, q: sp.Matrix) -> sp.Matrix:
    return Y.jacobian(q) * X - X.jacobian(q) * Y


def lie_algebra_rank(model: Model) -> int:
    """Rank at the setpoint of the brackets of length <= n (accessibility algebra for drift)."""
    q = sp.Matrix(model.states)
    if model.kind == "driftless":
        fields = [sp.Matrix(X) for X in model.vector_fields]
    else:
        f = model.f
        fields = [sp.Matrix(f.subs({u: 0 for u in model.inputs}))] + [sp.Matrix(f.diff(u)) for u in model.inputs]
    fields = [X.subs(model.parameter_values) for X in fields]
    at = dict(zip(model.states, model.setpoint))
    values, layer = [X.subs(at) for X in fields], fields
    for _ in range(model.n - 1):
        if sp.Matrix.hstack(*values).rank() == model.n:
            break
        layer = [Z for X in fields for Y in layer if X != Y for Z in [_bracket(X, Y, q)] if not Z.is_zero_matrix]
        values += [Z.subs(at) for Z in layer]
    return sp.Matrix.hstack(*values).rank()


@pytest.mark.parametrize("name", [name for name in SHIPPED if name != "car-trailer-3"])
def test_library_models_are_bracket_generating_or_accessible(name: str) -> None:
    model = load_model(name)
    assert lie_algebra_rank(model) == model.n


@pytest.mark.slow
def test_car_with_three_trailers_is_bracket_generating() -> None:
    model = load_model("car-trailer-3")
    assert lie_algebra_rank(model) == model.n == 7


def test_library_models_match_the_paper() -> None:
    diffdrive, dynamic = load_model("diffdrive"), load_model("diffdrive-dynamic")
    extension = diffdrive.second_order()
    assert (extension.states, extension.inputs, extension.f) == (dynamic.states, dynamic.inputs, dynamic.f)
    assert dict((p.name, v) for p, v in diffdrive.parameters) == {"m": 2, "J": 1}
    car = load_model("car")
    assert car.state_bounds == ((phi, sp.Interval(-sp.pi / 3, sp.pi / 3)),)
    assert dict((p.name, v) for p, v in car.parameters) == {"l": 1, "c_v": sp.Rational(1, 10), "c_theta": 10}
    assert load_model("unicycle").G == diffdrive.G and load_model("unicycle").actuation is None
    boat = load_model("boat")
    assert dict((p.name, v) for p, v in boat.parameters) == {"m": 10, "I": 2}
    assert load_model("chained-5").G[4, 0] == sp.Symbol("x4")
    assert load_model("chained-4").G[2, 0] == sp.Symbol("x2") and load_model("chained-8").n == 8
    assert load_model("car-trailer-2").n == 6 and load_model("car-trailer-3").n == 7


def test_load_model_names_the_library_when_spec_is_unknown() -> None:
    with pytest.raises(ModelError, match=r"'carr' is neither a library model nor a model file \(did you mean 'car'\?\); "
                       r"library models are boat, brockett, car, .*unicycle"):
        load_model("carr")


def test_a_path_that_is_not_there_is_said_to_be_missing(tmp_path: Path) -> None:
    """A trial's `models/nonexistent.toml` got "neither a library model nor a model file"."""
    with pytest.raises(ModelError, match=r"no such model file: 'models/nonexistent.toml' \(there is no folder "
                       r"'models'\); check the path, or give a library model \(boat, brockett, car"):
        load_model("models/nonexistent.toml")
    with pytest.raises(ModelError, match=r"no such model file: '[^']*car.toml'; check the path"):
        load_model(str(tmp_path / "car.toml"))
    with pytest.raises(ModelError, match=r"is a folder, not a model file"):
        load_model(str(tmp_path))


# -- bad input, as a model file -----------------------------------------------------------------------
BASE = """
name = "car"
states = ["x", "y", "theta", "phi"]
inputs = ["v1", "v2"]
[parameters]
l = 1.0
[kinematics]
G = [["cos(theta)", 0], ["sin(theta)", 0], ["tan(phi)/l", 0], [0, 1]]
"""
HEADER = 'name = "car"\nstates = ["x", "y", "theta", "phi"]\ninputs = ["v1", "v2"]\n'
CAR_G = '[kinematics]\nG = [["cos(theta)", 0], ["sin(theta)", 0], ["tan(phi)/l", 0], [0, 1]]\n'

BAD_FILES = [
    # TOML syntax, with the position
    ('name = "car"\nstates = x\n', ModelError, r"invalid TOML: Invalid value \(at line 2, column 10\)"),
    (HEADER + 'name = "again"\n', ModelError, r"invalid TOML: Cannot overwrite a value \(at line 4"),
    # missing keys
    (BASE.replace('name = "car"\n', ""), ModelError, r"the model file: missing required key\(s\) 'name'"),
    (BASE.replace('inputs = ["v1", "v2"]\n', ""), ModelError, r"missing required key\(s\) 'inputs'"),
    (HEADER + "[kinematics]\n", ModelError, r"\[kinematics\]: missing required key\(s\) 'G'"),
    (HEADER + "[parameters]\nl = 1\n", ModelError, r"give exactly one of \[kinematics\] G .* and \[dynamics\] f"),
    (HEADER + "[actuation]\nD = [1, 1]\n" + CAR_G.replace("tan(phi)/l", "1"), ModelError,
     r"\[actuation\]: missing required key\(s\) 'inputs'"),
    (HEADER.replace("x\", \"y\", \"theta\", \"phi", "x\", \"y\", \"theta") + "[mechanics]\nG = [[1, 0], [0, 0], [0, 1]]\n",
     ModelError, r"\[mechanics\]: missing required key\(s\) 'M'"),
    # unknown keys and sections
    (BASE.replace("states =", "stats ="), ModelError,
     r"unknown key\(s\) 'stats' \(did you mean 'states'\?\); allowed are name, description, states, inputs, "
     r"\[parameters\], \[kinematics\], \[dynamics\], \[mechanics\], \[setpoint\], \[actuation\], \[bounds\]"),
    (BASE.replace("[kinematics]", "[kinematic]"), ModelError, r"unknown key\(s\) 'kinematic' \(did you mean 'kinematics'\?\)"),
    (BASE + "[limits]\nphi = 1\n", ModelError, r"unknown key\(s\) 'limits'"),
    (BASE.replace("G = [[", "g = [["), ModelError, r"\[kinematics\]: unknown key\(s\) 'g' \(did you mean 'G'\?\); allowed are G"),
    (BASE + "[actuation]\nD = [1, 1]\ninputs = ['u1', 'u2']\nfoo = 1\n", ModelError, r"\[actuation\]: unknown key\(s\) 'foo'"),
    # wrong types
    (BASE.replace('name = "car"', "name = 3"), ModelError, r"'name' must be a non-empty string, got 3"),
    (BASE.replace('name = "car"', 'name = ""'), ModelError, r"'name' must be a non-empty string"),
    ("description = 5\n" + BASE, ModelError, r"'description' must be a string, got 5"),
    (BASE + "[setpoint]\nx = [1]\n", ModelError, r"setpoint 'x': non-numeric value \[1\]"),
    (BASE.replace('states = ["x", "y", "theta", "phi"]', 'states = "x y theta phi"'), ModelError,
     r"states must be a list of names, e.g. \[\"x\", \"y\"\]; got 'x y theta phi'"),
    (BASE.replace('"phi"]', '4]', 1), ModelError, r"states: names must be strings, got 4"),
    (BASE.replace('"phi"]', '"p hi"]', 1), ModelError, r"states: 'p hi' is not a valid name"),
    (BASE.replace('"phi"]', '"lambda"]', 1), ModelError, r"states: 'lambda' is a Python keyword, which expressions cannot use as a name; choose another \(e\.g\. lambda_ or lambda1\)"),
    (BASE.replace('"phi"]', '"pi"]', 1), ModelError, r"states: 'pi' is reserved"),
    (BASE.replace('inputs = ["v1", "v2"]', 'inputs = ["v1", "sin"]'), ModelError, r"inputs: 'sin' is reserved"),
    (BASE.replace("[parameters]\nl = 1.0", "parameters = 1\n"), ModelError, r"\[parameters\] must be a section"),
    (HEADER + 'kinematics = "G"\n', ModelError, r"\[kinematics\] must be a section"),
    # shapes
    (HEADER + '[kinematics]\nG = ["cos(theta)", "sin(theta)"]\n', ModelError, r"G must be a list of rows, one per state"),
    (BASE.replace('["tan(phi)/l", 0]', '["tan(phi)/l"]'), ModelError,
     r"G: row 3 has 1 entries but row 1 has 2; every row needs one entry per input"),
    (BASE.replace(', [0, 1]]', ']'), ModelError, r"G must have one row per state .* shape 4 x 2; got 3 x 2"),
    (BASE.replace('inputs = ["v1", "v2"]', 'inputs = ["v1"]'), ModelError,
     r"shape 4 x 1; got 4 x 2. It has more columns than `inputs` \(v1\) has names: is an input missing"),
    # a state missing from `states` whose name G uses: the shape is the mistake, not the name
    (BASE.replace('"phi"]', ']', 1).replace(', "phi"]', ']'), ModelError,
     r"shape 3 x 2; got 4 x 2. It has more rows than `states` \(x, y, theta\) has names: is a state missing"),
    (HEADER + '[dynamics]\nf = ["v1", "v2"]\n', ModelError, r"f must have one entry per state \(4\); got 2"),
    (HEADER + '[dynamics]\nf = "v1"\n', ModelError, r"f must be a list with one entry per state"),
    # duplicate names (the model's own check)
    (BASE.replace('"phi"]', '"phi", "x"]', 1), ModelError, r"the name 'x' is declared twice"),
    (BASE.replace("l = 1.0", "l = 1.0\ntheta = 1.0"), ModelError, r"the name 'theta' is declared twice"),
    # expressions
    (BASE.replace("tan(phi)/l", "tan(thta)/l"), ParseError,
     r"G\[3\]\[1\]: unknown name 'thta' \(did you mean 'theta'\?\) in 'tan\(thta\)/l'; declared names are x, y, theta, phi"),
    (BASE.replace("cos(theta)", "__import__('os').system('x')"), ParseError, r"G\[1\]\[1\]: only whitelisted functions may be called"),
    (BASE.replace("cos(theta)", "v1*cos(theta)"), ModelError, r"G\[1\]\[1\] = v1\*cos\(theta\) uses v1; G\(q\) may depend"),
    (BASE.replace('["sin(theta)", 0]', '["sin(theta)", true]'), ParseError,
     r"G\[2\]\[2\]: expected a number or an expression string, got True"),
    # parameters
    (BASE.replace("l = 1.0", 'l = "m/2"'), ParseError, r"parameter 'l': non-numeric value: 'm' is a name"),
    (BASE.replace("l = 1.0", "l = true"), ParseError, r"parameter 'l': non-numeric value True"),
    (BASE.replace("l = 1.0", "l = [1, 2]"), ParseError, r"parameter 'l': non-numeric value \[1, 2\]"),
    (BASE.replace("l = 1.0", 'l = "1/0"'), ParseError, r"parameter 'l': undefined value"),
    (BASE.replace("l = 1.0", "l = 1.0\n2l = 1"), ModelError, r"parameters: '2l' is not a valid name"),
    (BASE.replace("l = 1.0", "l = 1.0\nsqrt = 1"), ModelError, r"parameters: 'sqrt' is reserved"),
    # setpoint
    (BASE + "[setpoint]\npsi = 0\n", ModelError, r"setpoint names unknown state 'psi' \(did you mean 'phi'\?\); states are x, y, theta, phi"),
    (BASE + '[setpoint]\nphi = "x"\n', ParseError, r"setpoint 'phi': non-numeric value: 'x' is a name"),
    (BASE + '[setpoint]\nphi = "pi/2"\n', DomainError, r"entry \(3, 1\) = tan\(phi\)/l is not defined at the setpoint"),
    (HEADER.replace('"theta", "phi"', '"theta"') + '[kinematics]\nG = [[1, 0], ["1/x", 0], [0, 1]]\n', DomainError,
     r"entry \(2, 1\) = 1/x is not defined at the setpoint \(x=0, y=0, theta=0\)"),
    (BASE.replace("l = 1.0", "l = 0"), DomainError,
     r"tan\(phi\)/l is not defined with the parameter values l = 0: 1/l is infinite .*give l a value where the model "
     r"is defined \(\[parameters\]\)"),
    # actuation
    (BASE + '[actuation]\nD = ["1"]\ninputs = ["u1", "u2"]\n', ModelError, r"\[actuation\] needs one entry of D and one input"),
    (BASE + '[actuation]\nD = ["theta", 1]\ninputs = ["u1", "u2"]\n', ModelError, r"D must be constant"),
    (BASE + '[actuation]\nD = [0, 1]\ninputs = ["u1", "u2"]\n', ModelError,
     r"\[actuation\] D entry 1 of 2 \(0\) evaluates to 0; each entry must be a nonzero constant"),
    (BASE + '[actuation]\nD = [1, "0*l"]\ninputs = ["u1", "u2"]\n', ModelError, r"D entry 2 of 2 \(0\) evaluates to 0"),
    (BASE + '[actuation]\nD = [1, 1]\ninputs = ["u1", "v1"]\n', ModelError, r"the name 'v1' is declared twice"),
    # bounds
    (BASE + '[bounds]\npsi = [-1, 1]\n', ModelError, r"bounds names unknown state 'psi'"),
    (BASE + '[bounds]\nphi = [1, -1]\n', ModelError, r"bounds 'phi': the lower bound 1 must be below the upper bound -1"),
    (BASE + '[bounds]\nphi = [-1, 0, 1]\n', ModelError, r"bounds 'phi': give \[lower, upper\]"),
    (BASE + '[bounds]\nphi = "-pi/3"\n', ModelError, r"bounds 'phi': a single number b means \[-b, b\] and must be positive"),
    (BASE + '[bounds]\nphi = [0.5, 1]\n', ModelError, r"the setpoint phi = 0 lies outside its bounds \[1/2, 1\]"),
    (BASE + '[bounds]\nphi = ["a", 1]\n', ParseError, r"bounds 'phi': non-numeric value: 'a' is a name"),
    # mechanics
    (BOAT_TOML.replace('[0, 0, "I"]', "[0, 0, 0]"), ModelError,
     r"\[mechanics\] M is singular \(det M = 0 with the parameter values\); the mass matrix must be invertible"),
    (BOAT_TOML.replace("I = 2", "I = 0"), ModelError, r"M is singular"),
    (BOAT_TOML.replace('[0, "m", 0]', '[0, "m", "theta"]'), ModelError, r"M uses \['theta'\]; M must be constant"),
    (BOAT_TOML.replace('[0, 0, "I"]]', "]"), ModelError, r"\[mechanics\] M must be 3 x 3 .* got 2 x 3"),
    (BOAT_TOML.replace(', [0, 1]]', "]"), ModelError, r"\[mechanics\] G must be 3 x 2 .* got 2 x 2"),
    (BOAT_TOML.replace('["sin(theta)", 0]', '["sin(theta)", "x_dot"]'), ModelError,
     r"mechanics G\[2\]\[2\] = x_dot uses x_dot; G\(q\) may depend on the coordinates q"),
    (BOAT_TOML + 'velocities = ["vx", "vy"]\n', ModelError, r"velocities: give one name per coordinate \(3\), got 2"),
    (BOAT_TOML + 'velocities = ["vx", "vy", "x"]\n', ModelError, r"the name 'x' is declared twice"),
    (BOAT_TOML + '[kinematics]\nG = [[1, 0], [0, 0], [0, 1]]\n', ModelError, r"give exactly one of .*got \[mechanics\] and another"),
    (BOAT_TOML + "[setpoint]\nomega = 1\n", ModelError, r"setpoint names unknown state 'omega'; states are x, y, theta, x_dot"),
]


@pytest.mark.parametrize(("text", "error", "match"), BAD_FILES)
def test_bad_model_files_are_refused_with_a_clear_message(text: str, error: type, match: str) -> None:
    with pytest.raises(error, match=match) as info:
        model_from_toml(text)
    assert "\n" not in str(info.value)


def test_bad_files_report_the_file_name(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(BASE.replace("tan(phi)/l", "tan(thta)/l"), encoding="utf-8")
    with pytest.raises(ParseError, match=rf"^{re.escape(str(path))}: G\[3\]\[1\]: unknown name 'thta'"):
        load_model(str(path))
    path.write_text(BASE + '[setpoint]\nphi = "pi/2"\n', encoding="utf-8")
    with pytest.raises(DomainError, match=rf"^{re.escape(str(path))}: model 'car': entry \(3, 1\)"):
        model_from_toml(path)


def test_unreadable_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"model file '.*missing.toml' not found"):
        model_from_toml(tmp_path / "missing.toml")
    with pytest.raises(ModelError, match=r"is a directory"):
        model_from_toml(tmp_path)
    with pytest.raises(ModelError, match=r"'car' is neither TOML text nor an existing file; .*use load_model"):
        model_from_toml("car")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"name = \"\xff\"\n")
    with pytest.raises(ModelError, match=r"not UTF-8 text"):
        model_from_toml(binary)


def test_string_and_sympy_entry_refuse_bad_arguments() -> None:
    G = [["cos(theta)", 0], ["sin(theta)", 0], [0, 1]]
    with pytest.raises(ModelError, match=r"\[mechanics\]: unknown key\(s\) 'mass'"):
        model_from_strings("b", ["x", "y", "theta"], ["u1", "u2"], mechanics={"mass": [[1]], "M": [[1]], "G": [[1]]})
    with pytest.raises(ModelError, match=r"actuation must be a table with keys D, inputs"):
        model_from_strings("u", ["x", "y", "theta"], ["v1", "v2"], G=G, actuation=["1", "1"])
    with pytest.raises(ModelError, match=r"parameters must map names to values"):
        model_from_strings("u", ["x", "y", "theta"], ["v1", "v2"], G=G, parameters=[1, 2])
    with pytest.raises(ModelError, match=r"states: expected a SymPy Symbol or a name, got 1"):
        model_from_sympy("u", [1, 2, 3], ["v1", "v2"], G=sp.eye(3)[:, :2])
    with pytest.raises(ModelError, match=r"f must be a vector, got a 2 x 2 matrix"):
        model_from_sympy("u", ["a", "b"], ["v1", "v2"], f=sp.eye(2))


# -- the ``designer models`` command ------------------------------------------------------------------
def test_models_command_lists_the_library(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["models"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in lines]
    assert names == sorted(library_models()) and EXPECTED_LIBRARY <= set(names)
    assert any(line.startswith("car ") and "(10)" in line for line in lines)


def test_models_command_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["models", "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    assert {entry["name"]: entry["description"] for entry in listing} == library_models()
    assert main(["models", "car", "--json"]) == 0
    car = json.loads(capsys.readouterr().out)
    assert car["G"][2] == ["tan(phi)/l", "0"] and car["bounds"] == {"phi": ["-pi/3", "pi/3"]}
    assert car["actuation"] == {"D": ["c_v", "c_theta"], "inputs": ["u1", "u2"]}
    assert car["pose"] == {"position": ["x", "y"], "heading": "theta", "angles": []}
    assert main(["models", "brockett", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["pose"] is None
    assert main(["models", "boat", "--json"]) == 0
    boat = json.loads(capsys.readouterr().out)
    assert boat["kind"] == "drift" and boat["f"][3] == "u1*cos(x3)/m" and "G" not in boat


def test_models_command_shows_one_model(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["models", "car"]) == 0
    out = capsys.readouterr().out
    assert "kinematic car  (library:car)" in out and "tan(phi)/l" in out and "phi in [-pi/3, pi/3]" in out
    assert "pose:        position (x, y), heading theta" in out
    path = tmp_path / "boat.toml"
    path.write_text(BOAT_TOML, encoding="utf-8")
    assert main(["models", str(path)]) == 0
    shown = capsys.readouterr().out
    assert f"({path})" in shown and "x' = x_dot" in shown and "theta_dot' = u2/I" in shown


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (None, "'no-such-model' is neither a library model nor a model file"),
        ('name = "car"\nstates = x\n', "invalid TOML"),
        (BASE.replace("tan(phi)/l", "eval('1')"), "unsupported function 'eval'"),
        (BASE.replace("tan(phi)/l", "().__class__"), "attribute access is not allowed"),
        (BASE.replace("tan(phi)/l", "lambda: 1"), "lambda expressions are not allowed"),
        (BASE.replace("tan(phi)/l", "x.real"), "attribute access is not allowed"),
        (BASE + '[setpoint]\nphi = "pi/2"\n', "is not defined at the setpoint"),
        (BOAT_TOML.replace('[0, 0, "I"]', "[0, 0, 0]"), "M is singular"),
    ],
)
def test_models_command_reports_bad_models_on_one_line(
    content: str | None, match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = "no-such-model"
    if content is not None:
        spec = str(tmp_path / "bad.toml")
        Path(spec).write_text(content, encoding="utf-8")
    assert main(["models", spec]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("designer: error: ")
    assert match in lines[0] and "Traceback" not in captured.err


def test_a_file_and_its_text_give_equal_models() -> None:
    """model-format.md: for equal input the entry points give equal models; only where the
    model came from differs, and == leaves that out (a new-user trial found them unequal)."""
    from designer.model import load_model, model_from_toml

    path = Path(__file__).parent / "models" / "north-unicycle.toml"
    from_file, from_text = load_model(str(path)), model_from_toml(path.read_text())
    assert from_file.source != from_text.source
    assert from_file == from_text
    assert from_file != model_from_toml(path.read_text().replace("m = 4", "m = 5"))
