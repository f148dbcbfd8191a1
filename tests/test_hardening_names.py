"""Hardening of names (issue 12): SymPy's own names (``E``, ``I``, ``S``, ``oo``, ...) are
ordinary names in a model, and the keys of the settings sections ``[cost]``, ``[controller]``
and ``[closed_loop]`` are read in NFKC form as the parser reads names."""

from __future__ import annotations

import json

import pytest
import sympy as sp

from designer import analyze, design_settings
from designer.analysis import Analysis
from designer.cli import main
from designer.errors import ModelError, ParseError
from designer.model._loading import load_model, model_from_strings, model_from_toml
from designer.model._parsing import RESERVED_NAMES, parse_expression

#: Names SymPy gives a meaning of its own: ``sympify`` would read them as Euler's number, the
#: imaginary unit, infinities, ``S``ingleton and ``N`` (numeric evaluation), assumptions ``Q`` ...
SYMPY_NAMES = ("E", "I", "S", "N", "O", "Q", "oo", "zoo", "nan", "beta", "gamma", "Symbol", "Integer")


def test_sympy_names_in_an_expression_are_the_declared_symbols() -> None:
    names = {name: sp.Symbol(name) for name in SYMPY_NAMES}
    expr = parse_expression("E*I + S - N*O + Q*oo + zoo*nan + beta*gamma + Symbol*Integer", names, where="f[1]")
    E, I, S, N, O, Q, oo, zoo, nan, beta, gamma, Symbol, Integer = names.values()
    assert expr == E * I + S - N * O + Q * oo + zoo * nan + beta * gamma + Symbol * Integer
    assert expr.free_symbols == set(names.values())
    # none of SymPy's own objects came in
    assert not expr.has(sp.E, sp.I, sp.oo, sp.zoo, sp.nan, sp.S.NaN) and not expr.atoms(sp.Function)
    # undeclared, they are unknown names: E is not Euler's number, I not the imaginary unit
    for name in ("E", "I", "oo", "S"):
        with pytest.raises(ParseError, match=rf"unknown name '{name}' in 'x\*{name}'; declared names are x"):
            parse_expression(f"x*{name}", {"x": sp.Symbol("x")}, where="G[1][1]")
    assert not RESERVED_NAMES & set(SYMPY_NAMES)


def test_a_unicycle_in_sympys_names_is_the_unicycle() -> None:
    # states E, I, S; inputs N, O; a parameter Q: the unicycle with a gain on its speed
    model = model_from_strings(
        "unicycle in SymPy's names", ["E", "I", "S"], ["N", "O"],
        G=[["Q*cos(S)", 0], ["Q*sin(S)", 0], [0, 1]], parameters={"Q": 2},
    )
    E, I, S = model.states
    N, O = model.inputs
    Q = sp.Symbol("Q")
    assert model.G == sp.ImmutableMatrix([[Q * sp.cos(S), 0], [Q * sp.sin(S), 0], [0, 1]])
    assert [s.name for s in model.states + model.inputs] == ["E", "I", "S", "N", "O"]
    a = analyze(model)
    plain = analyze(load_model("unicycle"))
    assert isinstance(a, Analysis)
    assert a.lie_algebra.growth_vector == plain.lie_algebra.growth_vector == (2, 3)
    assert a.homogeneity.r == plain.homogeneity.r == (1, 2, 1)
    assert a.residual.eta == plain.residual.eta
    # the approximation: dz2/dt = Q N z3 (the unicycle's v1 z3, times the gain)
    # the unicycle's approximation (v1, v1 z3, v2) with the gain on the speed
    z1, z2, z3 = a.coordinates.symbols
    assert tuple(a.approximation.h) == (Q * N, Q * N * z3, O)


def test_the_boat_with_its_names_replaced_by_sympys_analyses_alike() -> None:
    # the boat already has an inertia parameter I; here the states and inputs take SymPy's names too
    boat = load_model("boat")
    text = """
name = "boat in SymPy's names"
states = ["E", "S", "Q"]
inputs = ["beta", "gamma"]
[parameters]
N = 10
I = 2
[mechanics]
velocities = ["oo", "zoo", "nan"]
M = [["N", 0, 0], [0, "N", 0], [0, 0, "I"]]
G = [["cos(Q)", 0], ["sin(Q)", 0], [0, 1]]
[controller]
input_bounds = { beta = 1.5, gamma = 0.5 }
[closed_loop]
start = { E = -1.5, S = 0.75 }
"""
    model = model_from_toml(text)
    renamed = analyze(model)
    original = analyze(boat)
    assert renamed.homogeneity.r == original.homogeneity.r == (1, 2, 1, 1, 2, 1)
    assert renamed.residual.eta == original.residual.eta == 2
    # h in the boat's names, after the renaming: equal term by term
    names = dict(zip(model.states + model.inputs, boat.states + boat.inputs))
    names.update({sp.Symbol("N"): sp.Symbol("m"), sp.Symbol("I"): sp.Symbol("I")})
    assert [sp.expand(e.xreplace(names)) for e in renamed.homogeneity.h] == [sp.expand(e) for e in original.homogeneity.h]
    settings = design_settings(model)
    assert dict(settings.closed_loop.start) == {"E": -1.5, "S": 0.75}
    assert dict(settings.controller.input_bounds_dict) == {"beta": (-1.5, 1.5), "gamma": (-0.5, 0.5)}


def test_the_command_line_takes_sympys_names(tmp_path, capsys) -> None:
    path = tmp_path / "names.toml"
    path.write_text(
        'name = "unicycle"\nstates = ["E", "I", "S"]\ninputs = ["N", "O"]\n'
        '[kinematics]\nG = [["cos(S)", 0], ["sin(S)", 0], [0, 1]]\n[bounds]\nS = 3\n',
        encoding="utf-8",
    )
    code = main(["analyze", str(path), "--no-certificate", "--no-progress", "--json",
                 "--start", "E=0.5,I=pi/20", "--state-bounds", "S=2"])
    out, err = capsys.readouterr()
    assert code == 0, err
    data = json.loads(out)
    start = dict(data["settings"]["closed_loop"]["start"])
    assert start["E"] == 0.5 and start["I"] == pytest.approx(float(sp.pi / 20), abs=1e-15)


@pytest.mark.parametrize("name", ["lambda", "None", "True", "pi", "sin", "Abs"])
def test_keywords_and_the_parsers_own_names_stay_refused(name) -> None:
    with pytest.raises(ModelError, match=rf"states: '{name}' is (a Python keyword|reserved)") as info:
        model_from_strings("m", ["x", name], ["v"], G=[[1], [0]])
    assert (info.value.field, info.value.entry) == ("states", name)


# -- the settings sections' keys ------------------------------------------------------------------
UNICYCLE = """
name = "unicycle"
states = ["x", "y", "l"]
inputs = ["v1", "v2"]
[kinematics]
G = [["cos(l)", 0], ["sin(l)", 0], [0, 1]]
"""


def test_settings_keys_are_read_in_nfkc_form() -> None:
    # full-width keys and look-alike state names, as the parser reads them
    text = UNICYCLE + (
        '[controller]\n"ｈｏｒｉｚｏｎ" = 20\ninput_bounds = { "ｕ1" = 1, u2 = 0.5 }\nstate_bounds = { "ℓ" = 1 }\n'
        '[closed_loop]\nstart = { "ｘ" = -0.5, "ℓ" = 0.25 }\nstate_tolerances = { "ｙ" = 0.01 }\n'
    )
    model = model_from_toml(text)
    settings = design_settings(model)
    assert settings.controller.horizon == 20 and settings.origin("horizon").origin == "model file"
    assert dict(settings.controller.input_bounds_dict) == {"u1": (-1.0, 1.0), "u2": (-0.5, 0.5)}
    assert dict(settings.controller.state_bounds_dict) == {"l": (-1.0, 1.0)}
    assert dict(settings.closed_loop.start) == {"x": -0.5, "l": 0.25}
    assert dict(settings.closed_loop.state_tolerances) == {"y": 0.01}


@pytest.mark.parametrize(
    ("section", "match", "entry"),
    [
        ('[closed_loop]\nstart = { x = 0.1, "ｘ" = 0.2 }\n',
         r"\[closed_loop\] start: the keys 'x' and 'ｘ' are the same name after Unicode normalization .*both read "
         r"as 'x'\); keep one", "ｘ"),
        ('[controller]\nhorizon = 20\n"ｈｏｒｉｚｏｎ" = 30\n', r"\[controller\]: the keys 'horizon' and 'ｈｏｒｉｚｏｎ'",
         "ｈｏｒｉｚｏｎ"),
        ('[closed_loop]\nstart = { "x²" = 0.1 }\n',
         r"\[closed_loop\] start: the key 'x²' contains the superscript or subscript '²', which would read as '2'",
         "x²"),
    ],
)
def test_settings_keys_that_read_alike_or_hide_digits_are_refused(section, match, entry) -> None:
    with pytest.raises(ModelError, match=match) as info:
        model_from_toml(UNICYCLE + section)
    assert info.value.entry == entry and info.value.field in ("controller", "closed_loop")


def test_settings_keys_must_be_names() -> None:
    with pytest.raises(ModelError, match=r"\[controller\]: keys must be names \(strings\), got 1"):
        model_from_strings("m", ["x"], ["v"], G=[[1]], settings={"controller": {1: 2, "horizon": 3}})


def test_a_full_width_key_of_a_fixed_section_is_refused_saying_why() -> None:
    text = UNICYCLE.replace("[kinematics]\nG =", '[kinematics]\n"Ｇ" =')
    with pytest.raises(ModelError, match=r"\[kinematics\]: unknown key\(s\) 'Ｇ' \(it reads as 'G' only after Unicode "
                                         r"normalization; write the key in plain letters\)"):
        model_from_toml(text)
