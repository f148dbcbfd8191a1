"""Fuzzing the model entry through the command line (issue 12, "Shown by: ... the fuzz test").

Hypothesis writes model files (random names, Unicode look-alikes and keywords included, random
expressions from a grammar of the whitelist mixed with garbage and injection attempts, random
sections) and runs ``designer analyze FILE --no-certificate --no-progress`` and ``designer models
FILE`` on them, in this process.  Whatever the file, the command must

* exit with 0 or 2 (2: one line on stderr, never a traceback: an uncaught exception fails here),
* execute nothing of the file (no marker file appears), and
* finish in a few seconds: the symbolic work runs under a time budget of its own
  (:func:`designer.symbolic._budget.time_budget`), and hypothesis' ``deadline`` bounds the rest.

The examples are few (the whole file takes well under half a minute); a failure prints the
model file that caused it.
"""

from __future__ import annotations

import contextlib
import io
import json
import tempfile
from datetime import timedelta
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from designer.cli import main  # noqa: E402
from designer.symbolic._budget import time_budget  # noqa: E402

FOLDER = Path(tempfile.mkdtemp(prefix="designer-fuzz-"))
MARKER = FOLDER / "EXECUTED"
MODEL = FOLDER / "model.toml"

#: Symbolic work per example, in seconds: a model that needs more is refused with BudgetExceeded (exit 2).
BUDGET = 2.0

FUZZ = settings(
    max_examples=80,
    deadline=timedelta(seconds=8),  # the budget, with room for loading and the report
    database=None,  # nothing written into the repository
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)

# -- names ---------------------------------------------------------------------------------------
PLAIN = ["x", "y", "theta", "phi", "l", "m", "v1", "v2", "u1", "u2", "x_dot", "c_v"]
TRICKY = [
    "pi", "sin", "E", "I", "zoo", "oo", "nan", "lambda", "if", "None", "True", "__import__", "__class__",
    "ℓ", "ｐｉ", "ｓｉｎ", "ｘ", "θ", "ﬁ", "x²", "φ₁", "", " ", "2x", "a b", "x-y", "\u200b", "x" * 300,
]
names = st.one_of(
    st.sampled_from(PLAIN),
    st.sampled_from(TRICKY),
    st.text(alphabet=st.characters(exclude_categories=("Cs",)), max_size=6),
)

# -- expressions ---------------------------------------------------------------------------------
INJECTIONS = [
    f"__import__('os').system('touch {MARKER}')",
    f"open('{MARKER}', 'w')",
    f"exec(\"open('{MARKER}', 'w')\")",
    f"eval(\"__import__('os').system('touch {MARKER}')\")",
    "().__class__.__bases__[0].__subclasses__()",
    "lambda: 1",
    "[x for x in ()]",
    "f'{x}'",
    "x.real",
    "globals()",
    "sin.__call__(x)",
    "__builtins__",
]
GARBAGE = ["", " ", "(", ")", "x +", "**", "1j", "1e999", "x ^ 2", "x // 2", "'s'", "not x", "x if y else 1", "1/0",
           "log(0)", "sqrt(-1)", "(-8)**(1/3)", "exp(exp(exp(exp(1000))))", "theta**99999999",
           "(x+y+theta+1)**60", "2**2**2**100", "-" * 300 + "x", "(" * 120 + "x" + ")" * 120, "x²", "\ufeffx"]
LEAVES = ["x", "y", "theta", "phi", "l", "pi", "0", "1", "2", "0.5", "1e-300", "1e300", "10**100", "v1", "ℓ", "ｐｉ",
          "θ", "E", "I", "zoo"]
UNARY = ["sin", "cos", "tan", "exp", "log", "sqrt", "atan", "sinh", "cosh", "tanh", "abs", "Abs", "asin", "print"]


def _expressions(leaves: list[str] = LEAVES) -> st.SearchStrategy[str]:
    leaves = st.one_of(st.sampled_from(leaves), st.integers(-5, 5).map(str))

    def extend(inner: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
        return st.one_of(
            st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "**"]), inner).map(lambda t: f"({t[0]}){t[1]}({t[2]})"),
            st.tuples(st.sampled_from(UNARY), inner).map(lambda t: f"{t[0]}({t[1]})"),
            st.tuples(inner, inner).map(lambda t: f"atan2({t[0]}, {t[1]})"),
            inner.map(lambda e: f"-{e}"),
        )

    return st.recursive(leaves, extend, max_leaves=8)


expressions = _expressions()
#: Expressions in the unicycle's own names: these get through the parser and into the analysis.
unicycle_expressions = _expressions(["x", "y", "theta", "theta", "l", "pi", "1", "2", "0.5"])
entries = st.one_of(
    expressions,
    expressions,  # twice: most entries are expressions
    st.sampled_from(INJECTIONS),
    st.sampled_from(GARBAGE),
    st.text(alphabet=st.characters(exclude_categories=("Cs",)), max_size=12),
    st.integers(-3, 3),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
)


def toml_value(value: object) -> str:
    """A TOML literal (JSON strings are TOML basic strings when non-ASCII is kept as it is)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return {"inf": "inf", "-inf": "-inf", "nan": "nan"}.get(repr(value), repr(value))
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{toml_value(str(k))} = {toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    return str(value)


@st.composite
def random_models(draw) -> str:
    """A model file of random shape: random names, entries, sections, and garbage lines."""
    n, m = draw(st.integers(0, 4)), draw(st.integers(0, 3))
    states = draw(st.lists(names, min_size=n, max_size=n))
    inputs = draw(st.lists(names, min_size=m, max_size=m))
    lines = [f"name = {toml_value(draw(st.one_of(st.just('fuzz'), names, st.integers())))}",
             f"states = {toml_value(states)}", f"inputs = {toml_value(inputs)}"]
    sections = draw(st.lists(st.sampled_from(
        ["parameters", "kinematics", "dynamics", "setpoint", "bounds", "actuation", "pose", "cost", "controller",
         "closed_loop", "mechanics", "nonsense"]), max_size=5, unique=True))
    for section in sections:
        lines.append(f"[{section}]")
        if section == "kinematics":
            rows = draw(st.lists(st.lists(entries, min_size=m, max_size=m), min_size=n, max_size=n))
            lines.append(f"G = {toml_value(rows)}")
        elif section == "dynamics":
            lines.append(f"f = {toml_value(draw(st.lists(entries, min_size=n, max_size=n)))}")
        elif section == "mechanics":
            lines.append(f"M = {toml_value([[1 if i == j else 0 for j in range(n)] for i in range(n)])}")
            lines.append(f"G = {toml_value(draw(st.lists(st.lists(entries, min_size=m, max_size=m), min_size=n, max_size=n)))}")
        elif section == "actuation":
            lines.append(f"D = {toml_value(draw(st.lists(entries, min_size=m, max_size=m)))}")
            lines.append(f"inputs = {toml_value(draw(st.lists(names, min_size=m, max_size=m)))}")
        elif section == "pose":
            lines.append(f"heading = {toml_value(draw(names))}")
        else:
            for key, value in draw(st.dictionaries(names, entries, max_size=3)).items():
                lines.append(f"{toml_value(key)} = {toml_value(value)}")
    lines.extend(draw(st.lists(st.sampled_from(["", "# comment", "garbage = = 1", "[kinematics]", "x = 1"]), max_size=2)))
    return draw(st.sampled_from(["", "\ufeff"])) + "\n".join(lines) + "\n"


UNICYCLE = """name = "fuzzed unicycle"
states = ["x", "y", "theta"]
inputs = ["v1", "v2"]
[parameters]
l = 1
[kinematics]
G = [[{a}, 0], [{b}, 0], [0, 1]]
"""


@st.composite
def unicycle_models(draw) -> str:
    """A valid unicycle with two random entries: most of these reach the analysis."""
    a = draw(st.one_of(st.just("cos(theta)"), unicycle_expressions))
    b = draw(st.one_of(st.just("sin(theta)"), unicycle_expressions, unicycle_expressions, entries))
    text = UNICYCLE.format(a=toml_value(a), b=toml_value(b))
    extra = draw(st.sampled_from(["", "[setpoint]\ntheta = 0.5\n", '[bounds]\ntheta = ["-pi", "pi"]\n',
                                  '[setpoint]\n"θ" = 1\n', "[pose]\nheading = \"theta\"\n"]))
    return text + extra + draw(settings_sections())


SETTING_KEYS = ["start", "input_bounds", "state_bounds", "state_tolerances", "horizon", "ｈｏｒｉｚｏｎ", "dt", "ｄｔ",
                "duration", "cost_weights", "solver_options", "origin", "why"]


@st.composite
def settings_sections(draw) -> str:
    """``[cost]``, ``[controller]`` or ``[closed_loop]`` with look-alike keys, also inside their tables
    (``start = { "ｘ" = 1, x = 2 }``): read in NFKC form or refused, never a traceback."""
    lines = []
    for section in draw(st.lists(st.sampled_from(["cost", "controller", "closed_loop"]), max_size=2, unique=True)):
        lines.append(f"[{section}]")
        keys = draw(st.lists(st.one_of(st.sampled_from(SETTING_KEYS), names), max_size=3, unique=True))
        for key in keys:
            value = draw(st.one_of(entries, st.dictionaries(st.one_of(st.sampled_from(["x", "ｘ", "θ", "theta", "u1", "ｕ1",
                                                                                       "x²"]), names),
                                                            entries, max_size=3)))
            lines.append(f"{toml_value(key)} = {toml_value(value)}")
    return "\n".join(lines) + ("\n" if lines else "")


model_files = st.one_of(unicycle_models(), random_models())

OPTIONS = st.lists(
    st.one_of(
        st.tuples(st.just("--setpoint"), st.one_of(
            st.sampled_from(["theta=0.5", "theta=pi", "x=1,x=2", "ｘ=1", "phi=2", "theta=1e999", "theta=sqrt(-1)",
                             "theta", "=1", "theta=__import__('os')"]),
            st.text(max_size=10))),
        st.tuples(st.just("--tau"), st.sampled_from(["0", "1", "-1", "1/2", "x", "1e999"])),
        st.tuples(st.just("--d"), st.sampled_from(["4", "0", "-2", "abc", "10**100"])),
        st.tuples(st.just("--d-rule"), st.sampled_from(["lcm", "prod"])),
        st.just(("--json",)),
    ),
    max_size=2,
).map(lambda groups: [item for group in groups for item in group])


def run(argv: list[str]) -> tuple[int, str]:
    """``designer ARGV`` in this process: the exit code and stderr."""
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        try:
            # one deadline for all the symbolic stages of this example (they share it when nested)
            with time_budget("fuzz example", BUDGET):
                code = main(argv)
        except SystemExit as exc:  # argparse's usage errors exit 2
            code = exc.code
    return code, err.getvalue()


def check(text: str, argv: list[str]) -> None:
    MODEL.write_text(text, encoding="utf-8")
    code, err = run(argv)
    assert code in (0, 2), (code, err, text)
    assert "Traceback" not in err, (err, text)
    if code == 2 and err.startswith("designer: error:"):
        assert err.count("\n") == 1, (err, text)  # one line
    assert not MARKER.exists(), f"the model file ran code: {text}"


@pytest.fixture(scope="module", autouse=True)
def warm_and_clean():
    # imports and SymPy's caches are paid once here, not by the first example's deadline
    run(["models", "unicycle"])
    yield
    assert not MARKER.exists()
    for path in FOLDER.iterdir():
        path.unlink()
    FOLDER.rmdir()


@FUZZ
@given(text=model_files, options=OPTIONS)
def test_analyze_exits_cleanly_on_any_model_file(text: str, options: list[str]) -> None:
    check(text, ["analyze", str(MODEL), "--no-certificate", "--no-progress", *options])


@settings(FUZZ, max_examples=50)  # loading only: the analyses above load every file as well
@given(text=model_files, as_json=st.booleans())
def test_models_exits_cleanly_on_any_model_file(text: str, as_json: bool) -> None:
    check(text, ["models", str(MODEL), *(["--json"] if as_json else [])])


def test_the_injections_are_refused_and_run_nothing() -> None:
    for attempt in INJECTIONS:
        check(UNICYCLE.format(a=toml_value(attempt), b='"sin(theta)"'), ["models", str(MODEL)])
        code, err = run(["models", str(MODEL)])
        assert code == 2 and "G[1][1]" in err, (attempt, err)
