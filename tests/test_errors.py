"""The exception hierarchy: every error in ``designer.errors``, with its ``field`` and ``entry``.

The widget and the CLI read these two attributes to say where a mistake is, so the loader
must set them at every raise; the messages themselves are tested in test_model_entry.py.
"""

from __future__ import annotations

import ast
import builtins
import pickle
import re
from pathlib import Path

import pytest
import sympy as sp

import designer
from designer import errors
from designer.errors import (
    DesignerError,
    DomainError,
    FieldError,
    LatexError,
    LatexNotFound,
    ModelError,
    NotBracketGenerating,
    ParseError,
    SettingsError,
    VerificationError,
)
from designer.model._loading import model_from_strings, model_from_sympy, model_from_toml
from designer.model._parsing import parse_expression, parse_number, parse_value

CAR = """
name = "kinematic car"
states = ["x", "y", "theta", "phi"]
inputs = ["v1", "v2"]

[parameters]
l = 1.0

[kinematics]
G = [["cos(theta)", 0], ["sin(theta)", 0], ["tan(phi)/l", 0], [0, 1]]

[actuation]
D = ["1", "1/2"]
inputs = ["u1", "u2"]

[bounds]
phi = ["-pi/3", "pi/3"]
"""


def edited(old: str, new: str, text: str = CAR) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


# -- the classes ---------------------------------------------------------------------------------
def test_every_error_is_a_designer_error_and_a_builtin_exception():
    for name in errors.__all__:
        cls = getattr(errors, name)
        assert issubclass(cls, DesignerError), name
        builtin = [b for b in cls.__mro__ if b.__module__ == "builtins" and issubclass(b, Exception)]
        assert builtin and (cls is DesignerError or builtin[0] is not Exception), name


@pytest.mark.parametrize(
    "cls, builtin",
    [
        (ModelError, ValueError),
        (ParseError, ValueError),
        (DomainError, ArithmeticError),
        (NotBracketGenerating, ValueError),
        (VerificationError, RuntimeError),
        (SettingsError, ValueError),
        (FieldError, ValueError),
        (LatexNotFound, FileNotFoundError),
        (LatexError, RuntimeError),
    ],
)
def test_the_builtin_bases_are_kept(cls, builtin):
    assert issubclass(cls, builtin) and cls.__name__ in errors.__all__


def test_field_and_entry_are_optional_keywords():
    plain = ModelError("wrong")
    assert plain.field is None and plain.entry is None and str(plain) == "wrong"
    located = DomainError("outside the domain", field="setpoint", entry="phi")
    assert (located.field, located.entry, str(located)) == ("setpoint", "phi", "outside the domain")
    assert located.args == ("outside the domain",)
    assert ModelError("wrong", "G").field is None  # keyword-only: a second positional argument is no field
    copy = pickle.loads(pickle.dumps(located))
    assert (type(copy), copy.field, copy.entry, str(copy)) == (DomainError, "setpoint", "phi", "outside the domain")


def test_field_error_takes_its_field_first():
    exc = FieldError("dt", "must be positive, got '-0.1'.")
    assert exc.field == "dt" and exc.entry is None and str(exc) == "must be positive, got '-0.1'."
    assert FieldError("start", "psi is not a state", entry="psi").entry == "psi"
    with pytest.raises(TypeError):
        FieldError("no field given")  # a form always knows which field it was reading
    copy = pickle.loads(pickle.dumps(FieldError("G", "line 2: never closed", entry="line 2")))
    assert (type(copy), copy.field, copy.entry, str(copy)) == (FieldError, "G", "line 2", "line 2: never closed")


def test_field_error_is_still_importable_from_the_widgets():
    pytest.importorskip("ipywidgets")
    from designer.widgets import FieldError as FromWidgets, split_top_level

    assert FromWidgets is FieldError
    with pytest.raises(FieldError, match="never closed") as info:
        split_top_level("cos(theta, 0", field="G")
    assert info.value.field == "G"


def test_latex_errors_live_in_errors_and_are_importable_from_proof():
    from designer.products import proof

    assert proof.LatexNotFound is LatexNotFound and proof.LatexError is LatexError
    exc = LatexNotFound("pdflatex was not found", tex=Path("proof.tex"))
    assert exc.tex == Path("proof.tex") and exc.field is None and str(exc) == "pdflatex was not found"
    assert LatexNotFound("pdflatex was not found").tex is None


# -- no exception classes elsewhere -----------------------------------------------------------------
def _exception_classes_outside_errors() -> list[str]:
    """``path:line Class`` of every public class under designer/ (but errors.py) that derives
    from an exception, found by reading the source (base names resolved within the package)."""
    known = {name for name in dir(builtins) if isinstance(getattr(builtins, name), type)
             and issubclass(getattr(builtins, name), BaseException)} | set(errors.__all__)
    root = Path(designer.__file__).parent
    classes = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, ast.ClassDef):
                bases = [b.attr if isinstance(b, ast.Attribute) else getattr(b, "id", "") for b in node.bases]
                classes.append((path, node, bases))
    # a class deriving from an exception class defined in the package is an exception too
    changed = True
    while changed:
        changed = False
        for _, node, bases in classes:
            if node.name not in known and any(b in known for b in bases):
                known.add(node.name)
                changed = True
    return [
        f"{path.relative_to(root.parent)}:{node.lineno} {node.name}"
        for path, node, bases in classes
        if path.name != "errors.py" or path.parent != root
        if any(b in known for b in bases) and not node.name.startswith("_")
    ]


def test_no_exception_class_is_defined_outside_errors():
    assert _exception_classes_outside_errors() == []


# -- the parser ---------------------------------------------------------------------------------------
def test_the_parser_passes_field_and_entry_on():
    theta = sp.Symbol("theta")
    with pytest.raises(ParseError, match=r"^G\[3\]\[1\]: unknown name 'thta'") as info:
        parse_expression("tan(thta)", {"theta": theta}, where="G[3][1]", field="G", entry="row 3, column 1")
    assert (info.value.field, info.value.entry) == ("G", "row 3, column 1")
    with pytest.raises(ParseError, match="syntax error") as info:
        parse_value("x +", {}, where="f[2]", field="f", entry="entry 2")
    assert (info.value.field, info.value.entry) == ("f", "entry 2")
    for value in ("m/2", True, float("nan"), "sqrt(-1)"):
        with pytest.raises(ParseError) as info:
            parse_number(value, where="parameter 'J'", field="parameters", entry="J")
        assert (info.value.field, info.value.entry) == ("parameters", "J"), value
    with pytest.raises(ParseError) as info:
        parse_number("x", where="--tau")
    assert info.value.field is None and info.value.entry is None


# -- the model loader ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "old, new, error, field, entry",
    [
        ('["sin(theta)", 0]', '["sin(thta)", 0]', ParseError, "G", "row 2, column 1"),
        ('["sin(theta)", 0]', '["sin(theta)", "v1"]', ModelError, "G", "row 2, column 2"),
        ('["sin(theta)", 0]', '["sin(theta)"]', ModelError, "G", "row 2"),
        (', [0, 1]]', ']', ModelError, "G", None),
        ('"x", "y", "theta"', '"x", "2y", "theta"', ModelError, "states", "2y"),
        ('inputs = ["v1", "v2"]', 'inputs = ["v1", "x"]', ModelError, "states", "x"),
        ('inputs = ["v1", "v2"]', 'inputs = ["v1", "sin"]', ModelError, "inputs", "sin"),
        ('inputs = ["v1", "v2"]\n', "", ModelError, "inputs", None),
        ('name = "kinematic car"', 'name = ""', ModelError, "name", None),
        ("states = ", "stats = ", ModelError, None, "stats"),  # an unknown top-level key is in no field
        ("l = 1.0", 'l = "m/2"', ParseError, "parameters", "l"),
        ("l = 1.0", 'l = "1/0"', ParseError, "parameters", "l"),
        ('phi = ["-pi/3", "pi/3"]', "phi = -1", ModelError, "bounds", "phi"),
        ('phi = ["-pi/3", "pi/3"]', 'phi = ["pi/3", "-pi/3"]', ModelError, "bounds", "phi"),
        ('phi = ["-pi/3", "pi/3"]', 'psi = 1', ModelError, "bounds", "psi"),
        ('phi = ["-pi/3", "pi/3"]', 'phi = "q"', ParseError, "bounds", "phi"),
        ('D = ["1", "1/2"]', 'D = ["1"]', ModelError, "actuation_D", None),
        ('D = ["1", "1/2"]', 'D = ["1", "x"]', ModelError, "actuation_D", "entry 2"),
        ('D = ["1", "1/2"]', 'D = ["1", "0"]', ModelError, "actuation_D", "entry 2"),
        ('D = ["1", "1/2"]', 'D = ["1", "1/2"]\nmass = 1', ModelError, "actuation", "mass"),
        ('inputs = ["u1", "u2"]', 'inputs = ["u1", "u 2"]', ModelError, "actuation_inputs", "u 2"),
        ('inputs = ["u1", "u2"]', 'inputs = ["u1"]', ModelError, "actuation_inputs", None),
        ('inputs = ["u1", "u2"]\n', "", ModelError, "actuation_inputs", None),
        ("[kinematics]\nG", "[kinematics]\nH = 1\nG", ModelError, "kinematics", "H"),
    ],
)
def test_a_wrong_model_file_field_is_named(tmp_path, old, new, error, field, entry):
    path = tmp_path / "car.toml"
    path.write_text(edited(old, new), encoding="utf-8")
    with pytest.raises(error, match=rf"^{re.escape(str(path))}: ") as info:  # the file name prefix keeps the location
        model_from_toml(path)
    assert type(info.value) is error
    assert (info.value.field, info.value.entry) == (field, entry), str(info.value)


def test_an_unknown_name_in_the_setpoint_names_the_setpoint():
    with pytest.raises(ModelError, match="setpoint names unknown state 'psi'") as info:
        model_from_toml(CAR + '\n[setpoint]\npsi = "pi/6"\n')
    assert (info.value.field, info.value.entry) == ("setpoint", "psi")
    with pytest.raises(ParseError, match="setpoint 'phi': non-numeric value: 'q' is a name") as info:
        model_from_toml(CAR + '\n[setpoint]\nphi = "q/2"\n')
    assert (info.value.field, info.value.entry) == ("setpoint", "phi")


def test_a_setpoint_outside_the_bounds_names_the_bounds():
    with pytest.raises(ModelError, match="the setpoint phi = 11/10 lies outside its bounds") as info:
        model_from_toml(CAR + "\n[setpoint]\nphi = 1.1\n")
    assert (info.value.field, info.value.entry) == ("bounds", "phi")


def test_a_setpoint_outside_the_domain_names_the_setpoint():
    text = edited('phi = ["-pi/3", "pi/3"]', 'phi = ["-2", "2"]') + '\n[setpoint]\nphi = "pi/2"\n'
    with pytest.raises(DomainError, match="is not defined at the setpoint") as info:
        model_from_toml(text)
    assert info.value.field == "setpoint"


def test_drift_and_mechanics_fields_are_named():
    common = dict(name="m", states=["x1", "x2"], inputs=["u1"])
    with pytest.raises(ParseError, match=r"^f\[2\]: syntax error") as info:
        model_from_strings(**common, f=["x2", "u1 +"])
    assert (info.value.field, info.value.entry) == ("f", "entry 2")
    with pytest.raises(ModelError, match="f uses undeclared names") as info:
        model_from_sympy(**common, f=[sp.Symbol("x2"), sp.Symbol("w")])
    assert (info.value.field, info.value.entry) == ("f", "entry 2")
    mechanics = {"M": [[1, 0], [0, 0]], "G": [[1], [0]]}
    with pytest.raises(ModelError, match="M is singular") as info:
        model_from_strings(**common, mechanics=mechanics)
    assert info.value.field == "mechanics_M"
    with pytest.raises(ModelError, match=r"mechanics G\[1\]\[1\] = x1_dot uses x1_dot") as info:
        model_from_strings(**common, mechanics={"M": [[1, 0], [0, 1]], "G": [["x1_dot"], [0]]})
    assert (info.value.field, info.value.entry) == ("mechanics_G", "row 1, column 1")


def test_model_from_sympy_names_its_fields_too():
    x, y, theta, v1, v2 = sp.symbols("x y theta v1 v2")
    with pytest.raises(ModelError, match=r"G\[1\]\[1\]: got the string") as info:
        model_from_sympy("m", [x, y, theta], [v1, v2], G=[["cos(theta)", 0], [0, 0], [0, 1]])
    assert (info.value.field, info.value.entry) == ("G", "row 1, column 1")
    unicycle = model_from_sympy("m", [x, y, theta], [v1, v2], G=[[sp.cos(theta), 0], [sp.sin(theta), 0], [0, 1]])
    with pytest.raises(ModelError, match="setpoint names unknown state 'psi'") as info:
        unicycle.with_setpoint({"psi": 1})
    assert (info.value.field, info.value.entry) == ("setpoint", "psi")
    with pytest.raises(ModelError, match="declared twice") as info:
        model_from_sympy("m", [x, y, theta], [v1, v2], parameters={v2: 1}, G=unicycle.G)
    assert (info.value.field, info.value.entry) == ("inputs", "v2")


def test_library_mistakes_are_settings_errors_that_say_the_fix():
    """A new user's trial from Python: these were a TypeError and two AttributeErrors from deep
    inside, and a setpoint among the settings got the list of some 50 setting names."""
    from designer import SettingsError, design, load_model

    m = load_model("unicycle")
    with pytest.raises(SettingsError, match=r"a mapping of setting names to values, e\.g\. \{'horizon': 40\}; got int 5"):
        design(m, 5)
    with pytest.raises(SettingsError, match="a setting's name is a string such as 'horizon', got None"):
        design(m, {None: 1})
    with pytest.raises(SettingsError, match=r"the setpoint is the model's: load_model\(\.\.\.\)\.with_setpoint"):
        design(m, {"setpoint": {"x": 1}})
    d = design(m, {"certify": False})
    for duration in ("1", float("nan"), True, -1.0):
        with pytest.raises(SettingsError, match="the duration must be a positive number of seconds"):
            d.simulate(duration=duration)


def test_the_results_print_in_one_line_at_the_end_of_a_notebook_cell(tmp_path):
    """A trial's Analysis, Design and SimulationResult printed as 10, 16 and 50 KB of fields."""
    from designer import analyze, design, load_model

    a = analyze(load_model("unicycle"))
    assert repr(a) == "<Analysis of unicycle: growth vector (2, 3), weights (1, 2, 1), r = (1, 2, 1), cost degree d = 4>"
    assert repr(analyze(load_model("boat"))).startswith("<DriftAnalysis of ")
    d = design(load_model("unicycle"), {"certify": False})
    assert repr(d).startswith("<Design of unicycle: dt = ") and "\n" not in repr(d)
    r = d.simulate(duration=0.4, progress=False)
    assert repr(r) == f"<SimulationResult of {r.metadata['model']}: {r}>" and len(repr(r)) < 400
