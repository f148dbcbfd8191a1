"""Options of the command line that reach settings no option reached before: ``--max-length``
(the bracket search of the rank condition) and ``--solver-option`` (the solver's own options),
with the rule that a model file's solver options stay with the file's solver."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from designer import design, load_model
from designer.cli import build_parser, main
from designer.cli._common import changes_from_args
from designer.cli._solver_options import REMOVE, apply_solver_options, parse_solver_options, parse_value
from designer.errors import SettingsError
from designer.model import model_from_toml
from designer.proposal import IPOPT_ACCEPTABLE
from designer.settings import design_settings

GRUSHIN = Path(__file__).parent / "models" / "grushin-8.toml"
#: The Ipopt options car.toml states for the paper's run.
CAR_OPTIONS = {"acceptable_tol": 1e-6, "acceptable_iter": 15, "acceptable_dual_inf_tol": 1e10,
               "acceptable_constr_viol_tol": 1e-2, "acceptable_compl_inf_tol": 1e-2}


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _json(capsys, *argv):
    code, out, err = _run(capsys, "analyze", *argv, "--no-certificate", "--no-progress", "--json")
    assert code == 0, err
    return json.loads(out), err


# ------------------------------------------------------------------ --max-length
def test_max_length_below_the_degree_stops_with_up_to_length_k(capsys):
    """Grushin's X2 = x^8 d/dy needs a bracket of length 9 (degree of nonholonomy 9)."""
    code, out, err = _run(capsys, "analyze", str(GRUSHIN), "--max-length", "5", "--no-certificate", "--no-progress")
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert "not bracket generating at p = (x=0, y=0) up to length 5: rank 1 of 2" in lines[0]
    assert "growth so far (1, 1, 1, 1, 1)" in lines[0] and "raise max_length" in lines[0]


def test_max_length_at_the_degree_and_by_default_succeeds(capsys):
    for extra in ((), ("--max-length", "9")):
        doc, _ = _json(capsys, str(GRUSHIN), *extra)
        assert doc["growth_vector"] == [1, 1, 1, 1, 1, 1, 1, 1, 2]
        assert doc["weights"] == [1, 9]
    assert doc["settings"]["analysis"]["max_length"] == 9
    assert doc["settings"]["origins"]["max_length"]["origin"] == "command line"
    # one short of the degree is not enough
    code, _, err = _run(capsys, "analyze", str(GRUSHIN), "--max-length", "8", "--no-certificate", "--no-progress")
    assert code == 2 and "up to length 8" in err


@pytest.mark.parametrize("text", ["0", "-1", "2.5", "nine", "", "1e3"])
def test_max_length_must_be_a_positive_integer(capsys, text):
    code, out, err = _run(capsys, "simulate", str(GRUSHIN), "--max-length", text, "--no-progress")
    assert code == 2 and out == ""
    assert err.strip() == (f"designer: error: --max-length must be an integer >= 1 (the longest Lie bracket the rank "
                           f"condition tries), got {text!r}; leave it out to search up to the time budget.")


@pytest.mark.parametrize("command", ["analyze", "design", "simulate", "horizon", "controller", "proof"])
def test_every_command_that_analyses_takes_max_length(command):
    argv = [command, str(GRUSHIN), "--max-length", "7", "--out", "somewhere"]
    if command == "analyze":
        argv.remove("--out"), argv.remove("somewhere")
    args = build_parser().parse_args(argv)
    assert changes_from_args(args)["max_length"] == 7


# ------------------------------------------------------------------ the file's options stay with its solver
def test_a_change_of_solver_drops_the_options_of_the_other_solver():
    car = load_model("car")  # the Ipopt options of its [paper] section
    assert dict(design_settings(car, paper=True).controller.solver_options) == CAR_OPTIONS
    s = design_settings(car, {"solver": "fatrop"}, origin="command line", paper=True)
    assert s.controller.solver == "fatrop" and s.controller.solver_options == ()
    o = s.origin("solver_options")
    assert o.origin == "command line"
    assert o.why == ("the solver options acceptable_compl_inf_tol, acceptable_constr_viol_tol, acceptable_dual_inf_tol, "
                     "acceptable_iter, acceptable_tol (paper) are ipopt's; not passed to fatrop")
    # the same solver again, or options given with the new one: nothing dropped
    same = design_settings(car, {"solver": "ipopt"}, paper=True)
    assert dict(same.controller.solver_options) == CAR_OPTIONS and same.origin("solver_options").origin == "paper"
    given = design_settings(car, {"solver": "fatrop", "solver_options": {"max_iter": 50}}, paper=True)
    assert dict(given.controller.solver_options) == {"max_iter": 50}


def _car_file(tmp_path, controller_lines: str) -> Path:
    """The library's car with ``controller_lines`` in place of its ``solver_options = {}``."""
    import designer.model.library as library

    text = (Path(library.__file__).parent / "car.toml").read_text()
    assert text.count("solver_options = {}") == 1
    path = tmp_path / "car-options.toml"
    path.write_text(text.replace("solver_options = {}", controller_lines))
    return path


def test_a_file_that_names_its_solver_keeps_its_options(tmp_path):
    path = _car_file(tmp_path, 'solver = "fatrop"\nsolver_options = { max_iter = 40 }')
    s = design_settings(model_from_toml(path))
    assert s.controller.solver == "fatrop" and dict(s.controller.solver_options) == {"max_iter": 40}
    assert dict(design_settings(model_from_toml(path), {"solver": "ipopt"}).controller.solver_options) == {}


def test_the_car_solves_with_fatrop_without_a_copy_of_its_file():
    """Before, the file's Ipopt options reached fatrop, which refused them (a SettingsError)."""
    d = design(load_model("car"), {"solver": "fatrop", "horizon": 20, "jit": False, "certify": False})
    step = d.controller.solve(np.array([-1.5, 0.75, 0, 0, 0, 0]))
    assert step.success and np.all(np.isfinite(step.u))


@pytest.fixture
def ipopt_car(tmp_path) -> str:
    """The car with the Ipopt options of its [paper] section in its [controller]."""
    levels = ", ".join(f"{k} = {v!r}" for k, v in CAR_OPTIONS.items())
    return str(_car_file(tmp_path, f"solver_options = {{ {levels} }}"))


def test_the_change_of_solver_is_said_on_the_command_line(capsys, ipopt_car):
    path = ipopt_car
    doc, err = _json(capsys, path, "--solver", "fatrop")
    assert doc["settings"]["controller"]["solver_options"] == []
    assert err.strip() == ("note: the solver options acceptable_compl_inf_tol, acceptable_constr_viol_tol, "
                           "acceptable_dual_inf_tol, acceptable_iter, acceptable_tol (model file) are ipopt's; not "
                           "passed to fatrop; give fatrop's own with --solver-option KEY=VALUE")
    # and the report lists them as cleared, with the reason
    code, out, _ = _run(capsys, "analyze", path, "--solver", "fatrop", "--no-certificate", "--no-progress")
    line = next(ln for ln in out.splitlines() if ln.lstrip().startswith("solver_options"))
    assert line.split()[1] == "none" and "[command line" in line


# ------------------------------------------------------------------ --solver-option
def test_values_are_read_without_eval():
    assert [parse_value(t, "x") for t in ("5", "-3", "1e-6", "2.", ".5", "true", "False", "yes", "'5'", '"true"')] == [
        5, -3, 1e-6, 2.0, 0.5, True, False, "yes", "5", "true"]
    # what would run as code stays text
    assert parse_value("__import__('os').system('true')", "x") == "__import__('os').system('true')"
    with pytest.raises(SettingsError, match=r"1e999 is too large for a floating-point number"):
        parse_value("1e999", "--solver-option tol=1e999")


@pytest.mark.parametrize("items, match", [
    (["print_level"], r"--solver-option print_level: expected KEY=VALUE \(e.g. print_level=5\), or KEY= to remove"),
    (["=5"], r"'' is not an option name"),
    (["a b=1"], r"'a b' is not an option name"),
    (["tol=1", "tol="], r"'tol' is given twice; give each option once"),
])
def test_bad_solver_option_items(items, match):
    with pytest.raises(SettingsError, match=match):
        parse_solver_options(items)


def test_options_are_added_replaced_and_removed():
    edits = parse_solver_options(["print_level=3", "acceptable_tol=", "acceptable_iter=5"])
    assert edits == {"print_level": 3, "acceptable_tol": REMOVE, "acceptable_iter": 5}
    out = apply_solver_options(CAR_OPTIONS, edits)
    assert out == {**{k: v for k, v in CAR_OPTIONS.items() if k != "acceptable_tol"}, "print_level": 3,
                   "acceptable_iter": 5}
    with pytest.raises(SettingsError, match=r"--solver-option mu_init=: 'mu_init' is not among the solver options"):
        apply_solver_options(CAR_OPTIONS, {"mu_init": REMOVE})


def test_the_command_line_edits_the_file_s_options(capsys, ipopt_car):
    doc, err = _json(capsys, ipopt_car, "--solver-option", "print_level=0", "--solver-option", "acceptable_tol=",
                     "--solver-option", "acceptable_iter=5")
    options = dict(doc["settings"]["controller"]["solver_options"])
    assert options == {**{k: v for k, v in CAR_OPTIONS.items() if k != "acceptable_tol"}, "print_level": 0,
                       "acceptable_iter": 5}
    assert doc["settings"]["origins"]["solver_options"] == {
        "origin": "command line", "why": "--solver-option print_level=0 acceptable_tol= acceptable_iter=5"}
    assert err == ""


def test_an_option_adds_to_the_proposed_ones(capsys):
    """The unicycle's file states no options: the proposal gives Ipopt's acceptable levels, and
    an option from the command line comes on top of them (not instead of them)."""
    doc, _ = _json(capsys, "unicycle")
    assert dict(doc["settings"]["controller"]["solver_options"]) == IPOPT_ACCEPTABLE
    doc, _ = _json(capsys, "unicycle", "--solver-option", "acceptable_iter=4", "--solver-option", "acceptable_tol=")
    expected = {**{k: v for k, v in IPOPT_ACCEPTABLE.items() if k != "acceptable_tol"}, "acceptable_iter": 4}
    assert dict(doc["settings"]["controller"]["solver_options"]) == expected


def test_options_of_the_new_solver_with_the_new_solver(capsys, ipopt_car):
    doc, err = _json(capsys, ipopt_car, "--solver", "fatrop", "--solver-option", "max_iter=50")
    assert doc["settings"]["controller"]["solver_options"] == [["max_iter", 50]]
    assert "not passed to fatrop" in err


@pytest.mark.parametrize("argv, message", [
    (["--solver-option", "tol=abc"],
     "--solver-option tol='abc': ipopt's option 'tol' takes a number, not text; write e.g. tol=1e-6."),
    (["--solver-option", "print_level=yes"],
     "--solver-option print_level='yes': ipopt's option 'print_level' takes an integer, not text; write e.g. print_level=5."),
    (["--solver-option", "sb=true"],
     "--solver-option sb=True: ipopt's option 'sb' takes text, not true/false; write e.g. sb=yes."),
    (["--solver", "fatrop", "--solver-option", "max_iter=many"],
     "--solver-option max_iter='many': fatrop's option 'max_iter' takes an integer, not text; write e.g. max_iter=5."),
    (["--solver", "sqpmethod", "--solver-option", "tol_pr=small"],
     "--solver-option tol_pr='small': sqpmethod's option 'tol_pr' takes a number, not text; write e.g. tol_pr=1e-6."),
    (["--solver-option", "mu_strategy=fast"],
     "--solver-option mu_strategy='fast': ipopt refuses it (Invalid options were detected by Ipopt.); see the "
     "solver's documentation of 'mu_strategy' for the values it takes."),
    (["--solver-option", "mu_init="],
     "--solver-option mu_init=: 'mu_init' is not among the solver options to remove (the settings state none)."),
    (["--solver", "sqpmethod", "--solver-option", "no_such_option=1"],
     "the solver option 'no_such_option' is not an option of sqpmethod; the solver options given are "
     "['no_such_option']. Remove it (on the command line --solver-option no_such_option=) or give sqpmethod's "
     "own options; a change of solver drops the options the model file states for its own."),
])
def test_a_bad_option_is_one_line_before_any_work(capsys, argv, message):
    code, out, err = _run(capsys, "simulate", "car", *argv, "--no-progress")  # the car states no options
    assert code == 2 and out == ""
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("note:")]
    assert lines == [f"designer: error: {message}"]


def test_the_options_to_remove_are_listed(capsys, ipopt_car):
    code, _, err = _run(capsys, "simulate", ipopt_car, "--solver-option", "mu_init=", "--no-progress")
    assert code == 2 and err.strip() == (
        "designer: error: --solver-option mu_init=: 'mu_init' is not among the solver options to remove (they are: "
        "acceptable_compl_inf_tol, acceptable_constr_viol_tol, acceptable_dual_inf_tol, acceptable_iter, acceptable_tol).")


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_an_unknown_option_keeps_the_controller_s_error(capsys, solver):
    code, out, err = _run(capsys, "simulate", "car", "--solver", solver, "--solver-option", "no_such_option=1",
                          "--no-progress")
    assert code == 2 and out == ""
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("note:")]
    assert len(lines) == 1
    assert lines[0].startswith(f"designer: error: the solver option 'no_such_option' is not an option of {solver}; "
                               "the solver options given are [")


@pytest.mark.parametrize("solver, key", [("sqpmethod", "foo_bar"), ("ipopt", "foo_bar")])
def test_a_solver_refusing_an_option_is_a_settings_error(solver, key):
    d = design(load_model("unicycle"), {"certify": False, "solver": solver, "solver_options": {key: 1}, "horizon": 5})
    with pytest.raises(SettingsError, match=f"'{key}' is not an option of {solver}.*--solver-option {key}="):
        d.controller.solve([-0.5, 0.2, 0.0, 0.0, 0.0])
