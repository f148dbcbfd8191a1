"""Hardening of the model entry and the symbolic stages (issue 12): look-alike Unicode names,
one-line errors instead of tracebacks, size limits at parse time, and the time budget."""

from __future__ import annotations

import argparse
import contextlib
import io
import pickle
import re
import signal
import threading
import time
from pathlib import Path

import pytest
import sympy as sp
from sympy.polys.polyerrors import CoercionFailed

from designer.cli import main
from designer.cli._common import load_model_from_args, parse_assignments
from designer.errors import BudgetExceeded, DomainError, ModelError, ParseError, SettingsError
from designer.model._loading import library_models, load_model, model_from_strings, model_from_sympy, model_from_toml
from designer.model._parsing import (
    MAX_DEGREE,
    MAX_FUNCTION_DEPTH,
    MAX_TERMS,
    _Size,
    normalized,
    parse_expression,
    parse_number,
)
from designer.symbolic import _budget
from designer.symbolic._budget import check_budget, default_budget, remaining, symbolic_stage, time_budget
from designer.symbolic._jets import _derivatives_at
from designer.symbolic.lie_algebra import lie_algebra
from designer.symbolic.privileged import privileged_coordinates

x, y, theta, phi, l = sp.symbols("x y theta phi l")
NAMES = {"x": x, "y": y, "theta": theta, "phi": phi, "l": l}

CAR = """
name = "car"
states = ["x", "y", "theta", "phi"]
inputs = ["v1", "v2"]
[parameters]
l = 1.0
[kinematics]
G = [["cos(theta)", 0], ["sin(theta)", 0], ["tan(phi)/l", 0], [0, 1]]
"""

UNICYCLE = """
name = "unicycle"
states = ["x", "y", "theta"]
inputs = ["v1", "v2"]
[kinematics]
G = [["ENTRY", 0], ["sin(theta)", 0], [0, 1]]
"""


def unicycle(entry: str) -> str:
    return UNICYCLE.replace("ENTRY", entry)


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:  # argparse
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def assert_one_line_error(code: int, err: str, match: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert re.search(match, err), err


# -- 1. look-alike Unicode names ----------------------------------------------------------------
def test_expressions_are_read_in_nfkc_form_like_python_reads_them() -> None:
    assert normalized("ℓ") == "l" and normalized("ｐｉ") == "pi" and normalized("θ") == "θ"
    # a name declared with a look-alike is found under the name the parser reads
    assert parse_expression("tan(phi)/ℓ", {"ℓ": l, "phi": phi}, where="G") == sp.tan(phi) / l
    assert parse_expression("ｐｉ*x", NAMES, where="G") == sp.pi * x
    assert parse_expression("ｘ＋ｙ", NAMES, where="G") == x + y  # full-width letters and plus


def test_a_look_alike_parameter_is_the_parameter_the_expressions_use() -> None:
    # before: the declared 'ℓ = 100' was never used, the expression's 'ℓ' read as an undeclared 'l'
    model = model_from_toml(CAR.replace("l = 1.0", '"ℓ" = 100').replace("tan(phi)/l", "tan(phi)/ℓ"))
    assert dict((p.name, v) for p, v in model.parameters) == {"l": 100}
    assert model.numeric(model.G[2, 0]) == sp.tan(sp.Symbol("phi")) / 100


@pytest.mark.parametrize(
    ("old", "new", "field", "entry", "match"),
    [
        ('"phi"]', '"ｐｉ"]', "states", "ｐｉ", r"states: 'ｐｉ' is reserved \(it reads as 'pi' after Unicode normalization"),
        ("l = 1.0", '"ｓｉｎ" = 1', "parameters", "ｓｉｎ", r"parameters: 'ｓｉｎ' is reserved .*'sin' is a function"),
        ('"phi"]', '"phi", "ｐｈｉ"]', "states", "ｐｈｉ",
         r"states: 'ｐｈｉ' and 'phi' \(states\) are the same name after Unicode normalization .*both read as 'phi'"),
        ("l = 1.0", 'l = 1.0\n"ℓ" = 2', "parameters", "ℓ", r"parameters: 'ℓ' and 'l' \(parameters\) are the same name"),
        ('inputs = ["v1", "v2"]', 'inputs = ["v1", "ｙ"]', "inputs", "ｙ", r"inputs: 'ｙ' and 'y' \(states\)"),
        ('"phi"]', '"φ₁"]', "states", "φ₁", r"states: 'φ₁' is not a valid name: the superscript or subscript '₁'"),
        ('"phi"]', '"ｉｆ"]', "states", "ｉｆ", r"states: 'ｉｆ' is a Python keyword, .* \(e\.g\. if_ or if1\)"),
    ],
)
def test_names_that_read_alike_or_as_reserved_names_are_refused(old, new, field, entry, match) -> None:
    with pytest.raises(ModelError, match=match) as info:
        model_from_toml(CAR.replace(old, new, 1))
    assert (info.value.field, info.value.entry) == (field, entry)


def test_model_from_sympy_refuses_symbols_that_read_alike() -> None:
    ell = sp.Symbol("ℓ")
    with pytest.raises(ModelError, match=r"the names 'l' \(parameters\) and 'ℓ' \(parameters\) are the same name") as info:
        model_from_sympy("m", [x, y, theta], ["v1", "v2"], parameters={l: 1, ell: 2},
                         G=[[sp.cos(theta), 0], [sp.sin(theta), 0], [0, 1]])
    assert (info.value.field, info.value.entry) == ("parameters", "ℓ")


def test_superscripts_in_expressions_are_refused_not_read_as_digits() -> None:
    with pytest.raises(ParseError, match=r"superscript or subscript character '²' \(it would read as '2'\)"):
        parse_expression("x²", {"x": x, "x2": sp.Symbol("x2")}, where="G[1][1]")
    with pytest.raises(ParseError, match="after Unicode normalization"):
        parse_expression("x+" + "\ufdfa" * 600, NAMES, where="G[1][1]")  # one character, 18 once normalized


def test_setpoint_bounds_and_pose_keys_are_normalized_too() -> None:
    text = CAR + '[setpoint]\n"ｐｈｉ" = "pi/6"\n[bounds]\n"ｐｈｉ" = 1\n[pose]\nheading = "ｔｈｅｔａ"\n'
    model = model_from_toml(text)
    assert model.setpoint[3] == sp.pi / 6 and model.state_bounds[0][0].name == "phi"
    assert model.pose.heading == "theta"
    assert model.with_setpoint({"ｐｈｉ": 0}).setpoint[3] == 0
    with pytest.raises(ModelError, match=r"setpoint gives the state 'phi' twice, as 'phi' and 'ｐｈｉ'") as info:
        model_from_toml(CAR + '[setpoint]\nphi = 0\n"ｐｈｉ" = 0.1\n')
    assert (info.value.field, info.value.entry) == ("setpoint", "ｐｈｉ")


def test_command_line_names_are_normalized_and_given_once() -> None:
    assert parse_assignments("ｐｈｉ=pi/6", "--setpoint") == {"phi": "pi/6"}
    with pytest.raises(SettingsError, match=r"--setpoint: 'x' is given twice; give each name once"):
        parse_assignments("x=1,x=2", "--setpoint")
    with pytest.raises(SettingsError, match=r"--setpoint: 'ｘ' is given twice \(it reads as 'x'\)"):
        parse_assignments("x=1,ｘ=2", "--setpoint")
    with pytest.raises(SettingsError, match=r"--start: '=1' has no name; write NAME=VALUE"):
        parse_assignments("=1", "--start")
    code, _, err = run_cli("analyze", "car", "--setpoint", "x=1,x=2", "--no-certificate", "--no-progress")
    assert_one_line_error(code, err, r"--setpoint: 'x' is given twice")


# -- 2. user mistakes are one line, never a traceback -------------------------------------------------
@pytest.mark.parametrize(
    ("entry", "error", "match"),
    [
        ("sqrt(-1)*theta", ParseError, r"G\[1\]\[1\]: complex value 'I', not a finite real number \('sqrt\(-1\)'\)"),
        ("(-8)**(1/3)*cos(theta)", ParseError, r"complex value '2\*\(-1\)\*\*\(1/3\)'.*write -8\*\*\(1/3\)"),
        ("cos(2)**pi*cos(theta)", ParseError, r"complex value 'cos\(2\)\*\*pi' \(about -0.05745\d*-0.02739\d*i\)"),
        ("log(-1)*theta", ParseError, r"complex value 'I\*pi'"),
        ("exp(exp(exp(exp(1000))))*cos(theta)", ParseError, r"number too large \(beyond floating point\) \('exp\(1000\)'\)"),
        ("log(theta - 1)*cos(theta)", DomainError,
         r"entry \(1, 1\) = log\(theta - 1\)\*cos\(theta\) is complex at the setpoint \(x=0, y=0, theta=0\): "
         r"log\(theta - 1\) is I\*pi, not a real number"),
        ("sqrt(theta - 1)", DomainError, r"= sqrt\(theta - 1\) is complex at the setpoint .*: it is I, not a real number"),
        ("1/theta", DomainError, r"is not defined at the setpoint \(x=0, y=0, theta=0\): it is infinite \(complex infinity\)"),
        ("cos(theta)*log(theta)", DomainError, r"log\(theta\) is infinite \(complex infinity\) there"),
    ],
)
def test_complex_and_huge_entries_are_refused_naming_the_entry(tmp_path: Path, entry, error, match) -> None:
    with pytest.raises(error, match=match) as info:
        model_from_toml(unicycle(entry))
    assert "zoo" not in str(info.value)
    assert info.value.field in ("G", "setpoint")
    path = tmp_path / "m.toml"
    path.write_text(unicycle(entry), encoding="utf-8")
    code, _, err = run_cli("analyze", str(path), "--no-certificate", "--no-progress")
    assert_one_line_error(code, err, match)


def test_sympy_entries_are_checked_at_the_setpoint_too() -> None:
    fields = lambda e: [[e, 0], [sp.sin(theta), 0], [0, 1]]  # noqa: E731
    with pytest.raises(DomainError, match=r"contains the imaginary unit I; model entries must be real") as info:
        model_from_sympy("m", [x, y, theta], ["v1", "v2"], G=fields(sp.I * theta))
    assert (info.value.field, info.value.entry) == ("G", "row 1, column 1")
    with pytest.raises(DomainError, match=r"= cos\(theta \+ 2\)\*\*pi is complex at the setpoint .*: it is cos\(2\)\*\*pi"):
        model_from_sympy("m", [x, y, theta], ["v1", "v2"], G=fields(sp.cos(theta + 2) ** sp.pi))
    with pytest.raises(DomainError, match=r"is too large to evaluate at the setpoint .*beyond floating point"):
        model_from_sympy("m", [x, y, theta], ["v1", "v2"], G=fields(sp.exp(sp.exp(1000) * (theta + 1))))


def test_values_the_assumptions_cannot_decide_are_evaluated_not_refused() -> None:
    # is_finite of tan(sin(1)) is None: this used to be "not defined at the setpoint"
    assert sp.tan(sp.sin(1)).is_finite is None
    model = model_from_toml(unicycle("tan(sin(cos(theta)))"))
    assert model.G[0, 0] == sp.tan(sp.sin(sp.cos(sp.Symbol("theta"))))


def test_a_setpoint_outside_the_bounds_is_refused_before_any_work() -> None:
    code, _, err = run_cli("analyze", "car", "--setpoint", "phi=2", "--no-certificate", "--no-progress")
    assert_one_line_error(code, err, r"the setpoint phi = 2 lies outside its bounds \[-pi/3, pi/3\]; choose a setpoint")
    car = load_model("car")
    with pytest.raises(ModelError, match="lies outside its bounds") as info:
        car.with_setpoint({"phi": 2})
    assert (info.value.field, info.value.entry) == ("setpoint", "phi")
    with pytest.raises(ModelError, match=r"setpoint of 'x' must be a finite real number, got oo") as info:
        car.with_setpoint({"x": sp.oo})
    assert (info.value.field, info.value.entry) == ("setpoint", "x")
    with pytest.raises(ParseError, match=r"--setpoint phi: non-numeric value: 'q' is a name") as info:
        load_model_from_args(argparse.Namespace(model="car", setpoint="phi=q"))
    assert (info.value.field, info.value.entry) == ("setpoint", "phi")
    with pytest.raises(DomainError, match=r"is not defined at the setpoint"):
        model_from_toml(unicycle("1/(theta - 1)")).with_setpoint({"theta": 1})


def test_a_setpoint_where_simplify_leaves_the_jets_domain_is_analysed() -> None:
    # phi = 2 (no bounds): simplify wrote the frame's inverse with cos(2), outside QQ(l, tan(2))
    model = model_from_toml(CAR).with_setpoint({"phi": 2})
    pc = privileged_coordinates(model)
    assert pc.orders == pc.weights and sorted(pc.weights) == [1, 1, 2, 3]


def test_a_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    assert model_from_toml("\ufeff" + CAR).n == 4
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + CAR.encode("utf-8"))
    code, out, err = run_cli("models", str(path))
    assert code == 0 and "car" in out, err


def test_singularities_are_described_in_words_not_sympy_names() -> None:
    with pytest.raises(DomainError, match=r"^log\(0\) is infinite \(complex infinity\), so the model is not analytic"):
        _derivatives_at(sp.log, sp.Integer(0), 3, {})
    with pytest.raises(DomainError, match=r"theta\*\*\(theta\*\*theta\) is not analytic .* needs a positive base, "
                                          r"and theta is 0 there") as info:
        lie_algebra(model_from_toml(unicycle("theta**theta**theta")))
    assert "zoo" not in str(info.value) and info.value.field == "setpoint"


# -- 3. limits ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("theta**99999999", rf"the power 'theta\*\*99999999' has the exponent 99999999; exponents of variables are "
                            rf"limited to {MAX_DEGREE}"),
        ("(theta**50)**50", r"the power 'theta\*\*2500' has the exponent 2500"),
        ("x**(1/1000)", r"has the exponent 1/1000; exponents of variables are limited"),
        ("x**60*y**60", rf"polynomial degree 120, above the limit of {MAX_DEGREE}"),
        ("(x+y+theta+1)**60", rf"about 39711 terms once expanded, above the limit of {MAX_TERMS}"),
        ("cos(" * 9 + "theta" + ")" * 9, rf"functions nested 9 deep \(roots count as functions\), above the limit of "
                                         rf"{MAX_FUNCTION_DEPTH}"),
        ("sqrt(1+sqrt(2+sqrt(3+sqrt(4+x))))", r"functions nested 4 deep"),
    ],
)
def test_expressions_beyond_the_size_limits_are_refused_at_parse_time(text: str, match: str) -> None:
    with pytest.raises(ParseError, match=match) as info:
        parse_expression(text, NAMES, where="G[1][1]", field="G", entry="row 1, column 1")
    assert "write the entry in a simpler form" in str(info.value)
    assert (info.value.field, info.value.entry) == ("G", "row 1, column 1")


def test_expressions_within_the_limits_are_accepted() -> None:
    for text in ("theta**100", "(x+y+theta+1)**20", "cos(x + atan(tan(phi)/2))", "abs(abs(abs(abs(x))))",
                 "+".join(["x"] * 150)):
        parse_expression(text, NAMES, where="G")
    # the kinematic bicycle (slip angle atan(l_r tan(delta) / l)) is 3 deep and analyses
    bicycle = model_from_strings(
        "bicycle", ["x", "y", "psi", "delta"], ["v1", "v2"], parameters={"lr": 0.5},
        G=[["cos(psi + atan(tan(delta)/2))", 0], ["sin(psi + atan(tan(delta)/2))", 0],
           ["sin(atan(tan(delta)/2))/lr", 0], [0, 1]],
    )
    assert lie_algebra(bicycle).growth_vector == (2, 3, 4)


def test_the_library_stays_far_below_the_limits() -> None:
    for name in library_models():
        model = load_model(name)
        for entry in (model.G if model.G is not None else model.f):
            size = _Size()
            terms, inner, degree, depth = size.measure(entry)
            assert size.power is None and degree <= MAX_DEGREE // 10, (name, entry)
            assert terms + inner <= MAX_TERMS // 100 and depth <= MAX_FUNCTION_DEPTH - 2, (name, entry)


def test_a_huge_power_is_refused_by_the_command_line_at_once(tmp_path: Path) -> None:
    path = tmp_path / "power.toml"
    path.write_text(unicycle("theta**99999999"), encoding="utf-8")
    code, _, err = run_cli("analyze", str(path), "--no-certificate", "--no-progress")
    assert_one_line_error(code, err, r"has the exponent 99999999")


def test_numbers_keep_their_own_limits() -> None:
    with pytest.raises(ParseError, match=r"parameter 'l': functions nested 4 deep"):
        parse_number("cos(cos(cos(cos(1))))", where="parameter 'l'")
    assert parse_number("cos(cos(cos(1)))", where="parameter 'l'") == sp.cos(sp.cos(sp.cos(1)))


# -- 4. the time budget -------------------------------------------------------------------------------
def test_check_budget_raises_past_the_deadline() -> None:
    with pytest.raises(BudgetExceeded, match=r"the symbolic stage 'demo' ran past its time budget of 0.05 s; .*"
                                             r"DESIGNER_BUDGET=600") as info:
        with time_budget("demo", 0.05):
            assert 0 < remaining() <= 0.05
            deadline = time.monotonic() + 0.1
            while time.monotonic() < deadline:  # busy: no signal needed
                pass
            check_budget()
    assert (info.value.stage, info.value.budget, info.value.step) == ("demo", 0.05, None)
    copy = pickle.loads(pickle.dumps(info.value))
    assert (copy.stage, copy.budget, str(copy)) == ("demo", 0.05, str(info.value))
    assert remaining() is None
    check_budget()  # outside any stage: nothing to check


def test_a_nested_stage_shares_the_outer_deadline_and_is_named_as_its_step() -> None:
    with pytest.raises(BudgetExceeded, match=r"'outer' \(in its inner\) ran past its time budget of 0.05 s") as info:
        with time_budget("outer", 0.05):
            with time_budget("inner", 1000):  # ignored: the outer deadline holds
                assert remaining() <= 0.05
                time.sleep(0.1)
                check_budget()
    assert info.value.step == "inner"


def test_the_timer_interrupts_one_long_call_in_the_main_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    # the timer interrupts SymPy's and designer's code only; this test's long call stands for one of them
    monkeypatch.setattr(_budget, "_INTERRUPTIBLE", (*_budget._INTERRUPTIBLE, __name__))
    start = time.monotonic()
    with pytest.raises(BudgetExceeded, match="'sleeper' ran past"):
        with time_budget("sleeper", 0.2):
            time.sleep(10)  # one call that never reaches check_budget
    assert time.monotonic() - start < 5
    assert signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, signal.SIG_IGN, None)


def test_another_users_alarm_is_left_alone_and_threads_check_cooperatively() -> None:
    def theirs(signum, frame):
        pass

    previous = signal.signal(signal.SIGALRM, theirs)
    try:
        with pytest.raises(BudgetExceeded):
            with time_budget("polite", 0.01):
                time.sleep(0.05)
                check_budget()
        assert signal.getsignal(signal.SIGALRM) is theirs
    finally:
        signal.signal(signal.SIGALRM, previous)
    caught: list[BaseException] = []

    def worker() -> None:
        try:
            with time_budget("thread", 0.01):
                time.sleep(0.05)
                check_budget()
        except BudgetExceeded as exc:
            caught.append(exc)

    thread = threading.Thread(target=worker)
    thread.start()
    thread.join()
    assert len(caught) == 1 and caught[0].stage == "thread"


def test_the_budget_comes_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DESIGNER_BUDGET", raising=False)
    assert default_budget() == 300
    monkeypatch.setenv("DESIGNER_BUDGET", "12.5")
    assert default_budget() == 12.5
    for bad in ("abc", "-1", "0", "inf", "nan"):
        monkeypatch.setenv("DESIGNER_BUDGET", bad)
        with pytest.raises(SettingsError, match=r"DESIGNER_BUDGET must be a positive number of seconds") as info:
            default_budget()
        assert info.value.field == "DESIGNER_BUDGET"
    with pytest.raises(SettingsError, match=r"the time budget must be a positive number of seconds, got -2"):
        with time_budget("demo", -2):
            pass


def test_a_stage_past_its_budget_names_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DESIGNER_BUDGET", "0.001")
    from designer.errors import NotBracketGenerating

    # before the bracket search: BudgetExceeded; inside it: "not bracket generating up to length k"
    with pytest.raises((BudgetExceeded, NotBracketGenerating), match=r"stage 'Lie brackets'.* time budget of 0.001 s") as info:
        lie_algebra(load_model("car-trailer-2"))
    assert getattr(info.value, "stage", "Lie brackets") == "Lie brackets"
    code, _, err = run_cli("analyze", "car", "--no-certificate", "--no-progress")
    # the budget ends inside the bracket search ("not bracket generating ... up to length k") or
    # before it (the fields' jets): either way one line naming the budget and the option
    assert_one_line_error(code, err, r"time budget of 0\.001 s.*--budget SECONDS")


def test_representation_failures_of_a_stage_become_domain_errors() -> None:
    @symbolic_stage("demo stage")
    def failing():
        raise CoercionFailed("expected an integer, got exp(1 + E)")

    with pytest.raises(DomainError, match=r"the symbolic stage 'demo stage' cannot work exactly .*exp\(1 \+ E\)") as info:
        failing()
    assert info.value.field == "setpoint"
    # sqrt(2) at a setpoint is no longer such a failure: the coefficient field takes algebraic
    # numbers (designer/symbolic/_domains.py, tests/test_symbolic_setpoints.py)


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--duration", "1e12"], r"1e\+13 steps, whose recorded trajectory would take .* GiB"),
        (["--dt", "1e-300"], r"give a shorter --duration or a larger --dt"),
        (["--tolerance", "inf"], r"tolerance"),
        (["--tolerance", "1e400"], r"number too large"),
    ],
)
def test_impossible_closed_loops_are_refused_before_any_allocation(capsys, argv, match):
    import re

    from designer.cli import main

    assert main(["simulate", "diffdrive", "--no-progress", *argv]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and re.search(match, err), err


def test_argparse_mistakes_are_one_line(capsys):
    # a missing argument and a value outside an option's choices, as a new-user trial typed them
    from designer.cli import main

    for argv, said in ((["design"], "the following arguments are required: MODEL, --out"),
                       (["design", "unicycle", "--out", "o", "--integrator", "euler"], "invalid choice: 'euler'")):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and len(err.strip().splitlines()) == 1 and said in err, err
        assert err.startswith("designer: error: designer design: ")


def test_the_budget_option(capsys):
    from designer.cli import main

    assert main(["analyze", "unicycle", "--budget", "-1", "--no-progress"]) == 2
    assert "--budget must be a positive number of seconds" in capsys.readouterr().err
    # a value that is no number at all: one line too, not argparse's usage
    for argv in (["analyze", "unicycle", "--budget", "soon"], ["paper", "--vehicle", "diffdrive", "--duration", "x"],
                 ["controller", "unicycle", "--out", "m.py", "--demo-duration", "long"]):
        assert main([*argv, "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "non-numeric value" in err, err


def test_a_parameter_beyond_floating_point_is_refused(tmp_path, capsys):
    from designer.cli import main

    path = tmp_path / "tiny.toml"
    path.write_text(
        'name = "tiny car"\nstates = ["x", "y", "theta"]\ninputs = ["v", "w"]\n[parameters]\nl = 1e-300\n'
        '[kinematics]\nG = [["cos(theta)", 0], ["sin(theta)", 0], ["1/l", 1]]\n',
        encoding="utf-8",
    )
    assert main(["simulate", str(path), "--duration", "0.5", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "parameter 'l' = 1.0e-300 is outside the range" in err or "parameter 'l'" in err, err
    assert "Traceback" not in err and "CasADi" not in err


# -- numbers beyond floating point, and numpy's warnings ------------------------------------------------
@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ("1e300*1e300*cos(theta)", r"the number 1e\+600 is outside the range 1e-100 to 1e\+100 \(in magnitude\)"),
        ("sin(1e300*theta)", r"the number 1e\+300 is outside the range"),
        ("cos(theta)/10**200", r"the number 1e-200 is outside the range"),
        ("exp(-300)*cos(theta)", r"the number 'exp\(-300\)' is outside the range"),
        ("2**-400*cos(theta)", r"the number 3.87e-121 is outside the range"),
    ],
)
def test_numbers_beyond_floating_point_are_refused_at_parse_time(entry, match) -> None:
    # before: 1e600 got through the exact analysis and ended in an OverflowError traceback of the
    # certificate; sin(1e300*theta) in numpy's overflow warnings
    with pytest.raises(ParseError, match=r"G\[1\]\[1\]: " + match + r".*choose other units") as info:
        model_from_toml(unicycle(entry))
    assert (info.value.field, info.value.entry) == ("G", "row 1, column 1")


def test_numbers_in_range_and_exact_cancellations_are_accepted() -> None:
    from designer.model._model import PARAMETER_RANGE
    from designer.model._parsing import NUMBER_RANGE

    assert NUMBER_RANGE == PARAMETER_RANGE  # an entry's numbers and the parameters share one range
    assert parse_expression("1e100*x + 1e-100*y", NAMES, where="f") == 10**100 * x + y / 10**100
    assert parse_expression("10**400/10**399*x", NAMES, where="f") == 10 * x  # only the result's numbers count
    assert parse_expression("0*x + exp(-2)*x", NAMES, where="f") == sp.exp(-2) * x
    # numbers alone (parameters, settings) keep their own checks
    assert parse_number("1e-300", where="rho") == sp.Rational(1, 10**300)
    with pytest.raises(ParseError, match=r"G\[1\]\[2\]: the number 1e\+300 is outside the range"):
        model_from_toml(UNICYCLE.replace('["ENTRY", 0]', '["cos(theta)", 1e300]'))


def test_a_coefficient_beyond_floating_point_is_one_line_from_the_command_line(tmp_path) -> None:
    path = tmp_path / "huge.toml"
    path.write_text(CAR.replace('["cos(theta)", 0]', '["1e300*1e300*cos(theta)", 0]'), encoding="utf-8")
    code, _, err = run_cli("analyze", str(path), "--no-progress")
    assert_one_line_error(code, err, r"G\[1\]\[1\]: the number 1e\+600 is outside the range")


HOSTILE_BUT_VALID = [
    # in range, but their Taylor coefficients (1e50^k, 1000^k) leave floating point in the certificate
    pytest.param('["sin(1e50*theta)", 0]', id="sin(1e50 theta)"),
    pytest.param('["sin(theta)*exp(1e3*theta)", 0]', id="exp(1000 theta)"),
    # huge and tiny parameters and coefficients together: certified, M ~ 1e98
    pytest.param('["1e99*sin(theta)", 0]', id="1e99 sin(theta)"),
]


@pytest.mark.parametrize("row", HOSTILE_BUT_VALID)
def test_analyze_prints_no_raw_runtime_warning(row, tmp_path) -> None:
    import warnings

    path = tmp_path / "hostile.toml"
    path.write_text(CAR.replace("l = 1.0", "l = 1e-99").replace('["sin(theta)", 0]', row), encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, out, err = run_cli("analyze", str(path), "--no-progress")
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in caught]
    assert "Traceback" not in err and "RuntimeWarning" not in err
    if code == 2:  # one line that names the overflow, not only a singularity (there is none)
        assert err.count("\n") == 1 and "beyond floating point" in err, err
    else:
        assert code == 0 and "certified" in out


# -- the drift stages under the time budget ----------------------------------------------------------
def test_every_drift_stage_runs_within_its_budget(monkeypatch: pytest.MonkeyPatch) -> None:
    from designer.drift import (
        accessibility_rank,
        analyze_drift,
        check_equilibrium,
        drift_residual,
        fixed_point_weights,
        propose_homogeneity,
        taylor_monomials,
    )

    boat = load_model("boat")
    hp = analyze_drift(boat).homogeneity  # with the default budget: the boat takes a second
    monkeypatch.setenv("DESIGNER_BUDGET", "1e-9")
    stages = [
        (lambda: analyze_drift(boat), "Taylor monomials"),  # its first stage, the equilibrium check
        (lambda: check_equilibrium(boat), "equilibrium check"),
        (lambda: taylor_monomials(boat, 5), "Taylor monomials"),
        (lambda: fixed_point_weights(boat, s=(1, 1)), "homogeneity parameters"),
        (lambda: propose_homogeneity(boat), "homogeneity parameters"),
        (lambda: accessibility_rank(hp.h, boat), "accessibility"),
        (lambda: drift_residual(boat, hp), "residual"),
    ]
    for run, stage in stages:
        with pytest.raises(BudgetExceeded, match=rf"the symbolic stage '{stage}'.* time budget of 1e-09 s.*--budget") as info:
            run()
        assert info.value.stage == stage


def test_the_drift_search_looks_at_the_clock_itself() -> None:
    """In a thread no timer interrupts the stage: only the search's own checks can stop it (the
    search below runs for half a minute without a budget)."""
    from designer.drift import propose_homogeneity, taylor_monomials

    hovercraft = load_model("hovercraft")
    taylor_monomials(hovercraft, 8 * 3)  # cached: the budget below is the search's alone
    outcome: list[BaseException | object] = []

    def search() -> None:
        try:
            with time_budget("homogeneity parameters", 0.3):
                outcome.append(propose_homogeneity(hovercraft, max_weight=8, rational=True, denominator=3,
                                                   max_nodes=10**9, max_checks=10**6))
        except BudgetExceeded as exc:
            outcome.append(exc)

    worker = threading.Thread(target=search)
    worker.start()
    worker.join(120)
    assert not worker.is_alive() and len(outcome) == 1
    assert isinstance(outcome[0], BudgetExceeded) and outcome[0].stage == "homogeneity parameters", outcome


def test_a_drift_stage_past_its_budget_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    code, _, err = run_cli("analyze", "boat", "--budget", "1e-9", "--no-progress")
    assert_one_line_error(code, err, r"the symbolic stage 'Taylor monomials' \(in its equilibrium check\) ran past its "
                                     r"time budget of 1e-09 s; .*--budget SECONDS")


# ------------------------------------------------------------------ settings of the wrong kind in a file
UNICYCLE_FILE = """name = "u"
states = ["x", "y", "theta"]
inputs = ["v", "w"]
[kinematics]
G = [["cos(theta)", 0], ["sin(theta)", 0], [0, 1]]
[controller]
"""


@pytest.mark.parametrize("line, match", [
    ('horizon = "forty"', r"the horizon N must be a positive integer number of intervals, got 'forty'"),
    ('restarts = "two"', r"restarts must be a whole number of initial guesses from 0 to 100, got 'two'"),
    ('steps = "abc"', r"steps must be a positive integer, got 'abc'"),
    ('input_bounds = "x"', r"input bounds must be a table \{ name = b \} or \{ name = \[lower, upper\] \}, got 'x'"),
    ('state_bounds = 3', r"state bounds must be a table"),
    ('solver_options = "abc"', r"solver_options must be a table of options, e\.g\. \{ max_iter = 100 \}, got 'abc'"),
    ('solver_options = { tol = [1] }', r"solver_options: the option 'tol' must be a number, true/false or text, got \[1\]"),
    ('jit = "false"', r"jit must be true or false, got 'false'"),  # a non-empty string would read as true
    ('expand = 1', r"expand must be true or false \(or unset\), got 1"),
    ('warm_mu_init = true', r"warm_mu_init must be a number"),
])
def test_a_setting_of_the_wrong_kind_in_a_file_is_one_line(tmp_path, line, match):
    path = tmp_path / "u.toml"
    path.write_text(UNICYCLE_FILE + line + "\n")
    code, _, err = run_cli("analyze", str(path), "--no-certificate", "--no-progress")
    assert_one_line_error(code, err, re.escape(f"{path}, [controller]: ") + match)
    # whole numbers written as decimals are still whole numbers
    path.write_text(UNICYCLE_FILE + "horizon = 40.0\nrestarts = 2.0\n")
    code, _, err = run_cli("analyze", str(path), "--no-certificate", "--no-progress", "--json")
    assert code == 0, err


def test_a_file_s_solver_option_of_the_wrong_kind_is_refused_before_any_work(tmp_path):
    path = tmp_path / "u.toml"
    path.write_text(UNICYCLE_FILE + 'solver_options = { tol = "abc" }\n')  # a CasADi type error at the first solve, before
    code, out, err = run_cli("simulate", str(path), "--duration", "0.4", "--no-progress")
    assert_one_line_error(code, err, re.escape(f"{path}: solver_options tol='abc': ipopt's option 'tol' takes a number, "
                                               "not text; write e.g. tol=1e-6."))
    assert out == ""


@pytest.mark.parametrize("section, line, match", [
    ("controller", "input_bounds = { u3 = 1 }", r"input_bounds: u3 is not an input of the controlled system; those are u1, u2\."),
    ("closed_loop", "start = { xx = 1 }", r"start: 'xx' is not a state \(did you mean 'x'\?\)"),
    ("cost", "cost_weights = [1, 2]", r"2 cost weights for 7 cost variables"),
    ("controller", 'tolerance = "small"', r"tolerance: non-numeric value: 'small' is a name"),
])
def test_an_error_in_a_file_s_setting_names_the_file(tmp_path, section, line, match):
    path = tmp_path / "u.toml"
    path.write_text(UNICYCLE_FILE.replace("[controller]", f"[{section}]") + line + "\n")
    code, _, err = run_cli("analyze", str(path), "--no-certificate", "--no-progress")
    assert_one_line_error(code, err, "^designer: error: " + re.escape(str(path)) + r"(, \[\w+\])?: .*" + match)
    # the same mistake on the command line is the command line's: no file named
    if section == "controller" and line.startswith("input_bounds"):
        path.write_text(UNICYCLE_FILE)
        code, _, err = run_cli("analyze", str(path), "--no-certificate", "--no-progress", "--bounds", "u3=1")
        assert_one_line_error(code, err, r"^designer: error: input_bounds: u3 is not an input")


def test_an_unknown_option_is_said_by_its_command_with_the_closest_one(tmp_path):
    code, out, err = run_cli("design", "unicycle", "--out", str(tmp_path / "u"), "--horizn", "40")
    assert code == 2 and out == "" and "Traceback" not in err
    # one line, as every input error (not argparse's usage of 20 lines), naming the command
    assert err == ("designer: error: designer design: unrecognized arguments: --horizn 40 "
                   "(--horizn: did you mean --horizon?) (`designer design --help` lists the options)\n")
    assert not (tmp_path / "u").exists()
    # nothing like it: no guess (with the dashes every long option shares, --frobnicate was "close" to --force)
    code, _, err = run_cli("design", "unicycle", "--out", str(tmp_path / "u"), "--frobnicate")
    assert code == 2 and "unrecognized arguments: --frobnicate (`designer design --help`" in err
    assert "did you mean" not in err
