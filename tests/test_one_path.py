"""One design path: every entry point gives the same model the same settings, cost and controller."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from designer import design, design_settings, load_model
from designer.cli import main
from designer.control.simulation import SimulationResult

PACKAGE = Path(__file__).resolve().parents[1] / "designer"

#: The same change on every entry point, so that the car's closed loop is short to build.
ARGS = ["--horizon", "20", "--no-progress"]


def _cost(text: str) -> sp.Expr:
    return sp.sympify(text)


def test_analyze_simulate_design_and_the_widget_agree_on_the_car(tmp_path, capsys):
    assert main(["analyze", "car", "--json", "--no-certificate", *ARGS]) == 0
    analyzed = json.loads(capsys.readouterr().out)

    out = tmp_path / "design"
    main(["design", "car", "--out", str(out), "--no-simulation", "--no-pdf", *ARGS])
    capsys.readouterr()
    designed = json.loads((out / "analysis.json").read_text())

    sim = tmp_path / "sim"
    main(["simulate", "car", "--duration", "0.25", "--out", str(sim), *ARGS])
    capsys.readouterr()
    simulated = SimulationResult.load(sim / "result.npz").metadata

    from designer.widgets import ModelDesigner

    form = ModelDesigner(out_dir=tmp_path / "export", certify=False)
    form.library.value = "car"
    form.fields["horizon"].value = "20"
    assert form.analyze() is True, form.status.value
    widget = form.design

    # the stage cost (7) of the controlled system: the paper's weights, from the model file
    cost = _cost(analyzed["extension"]["stage_cost"]["in_states"])
    assert sp.expand(cost - _cost(designed["extension"]["stage_cost"]["in_states"])) == 0
    assert sp.expand(cost - widget.cost) == 0
    assert sp.expand(cost - _cost(simulated["cost"])) == 0
    x = sp.Symbol("x")
    assert cost.coeff(x**12) == 10**12

    # the controller settings: the same everywhere
    reference = analyzed["settings"]["controller"]
    assert designed["settings"]["controller"] == reference
    assert json.loads(json.dumps(widget.settings.to_dict()["controller"])) == reference
    for key in ("dt", "horizon", "objective_scale", "tolerance", "jit", "warm_start", "mu_strategy"):
        assert simulated["settings"][key] == reference[key], key
    assert reference["horizon"] == 20 and reference["dt"] == 0.25 and reference["objective_scale"] == "value"
    # ... and they say where they came from
    assert analyzed["settings"]["origins"]["dt"]["origin"] == "model file"  # the car's [controller]
    assert analyzed["settings"]["origins"]["cost_weights"]["origin"] == "paper"
    assert analyzed["settings"]["origins"]["horizon"]["origin"] == "command line"
    assert widget.settings.origin("horizon").origin == "form"


def test_the_controller_is_built_once_per_design(tmp_path):
    from designer import write_design

    d = design(load_model("diffdrive"), {"certify": False, "horizon": 10, "duration": 0.2})
    assert d.controller is d.controller
    built = d.controller
    files = write_design(d, tmp_path, pdf=False, progress=False)
    assert d.controller is built  # the module, the run and the proof used this one
    assert files.result is not None and files.result.u.shape == (2, 2)


def test_a_design_is_repeatable():
    d = design(load_model("diffdrive"), {"certify": False, "horizon": 10, "duration": 0.3})
    a = d.simulate(progress=False)
    b = d.simulate(progress=False)  # the warm start is reset between runs
    np.testing.assert_array_equal(a.u, b.u)


def test_a_design_changed_and_designed_again_is_proposed_again():
    """A design's settings with ``dt`` changed: the proposed horizon time stays (N follows), as
    when ``dt`` is given to design() directly, and the reasons recorded are the new ones."""
    m = load_model("unicycle")
    d = design(m, {"certify": False})
    again = design(m, d.settings.with_changes({"dt": d.settings.controller.dt / 2}))
    direct = design(m, {"certify": False, "dt": d.settings.controller.dt / 2})
    assert again.settings.controller == direct.settings.controller
    assert again.settings.controller.horizon == 2 * d.settings.controller.horizon
    assert again.settings.origin("horizon") == direct.settings.origin("horizon")
    assert again.settings.origin("dt").origin == "argument"
    assert design(m, d.settings).settings == d.settings  # nothing changed: the same proposal


def test_no_module_outside_paper_names_a_paper_vehicle():
    """The paper's vehicles are data (the library files) and ``designer.paper``; nothing else
    looks them up by name."""
    names = {"diffdrive", "car", "boat"}
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        if "paper" in path.relative_to(PACKAGE).parts:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        docstrings = {
            id(node.body[0].value)
            for node in ast.walk(tree)
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef))
            and node.body and isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant)
        }
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                if node.value in names:
                    offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {node.value!r}")
    assert not offenders, offenders


def test_no_module_over_800_lines():
    long = {str(p.relative_to(PACKAGE)): n for p in PACKAGE.rglob("*.py") if (n := len(p.read_text().splitlines())) > 800}
    assert not long, long


def test_no_import_circles():
    """Module-level imports inside the package form no cycle (imports inside functions are
    deferred on purpose and not counted)."""
    graph: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(rel.parts[:-1] if rel.parts[-1] == "__init__" else rel.parts)
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        deps = set()
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.ImportFrom) and node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
                deps.add(target)
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("designer"):
                deps.add(node.module)
        graph[name] = deps

    def resolve(target: str) -> str | None:
        while target and target not in graph:
            target = target.rpartition(".")[0]
        return target or None

    edges = {a: {r for d in deps if (r := resolve(d)) and r != a} for a, deps in graph.items()}
    # a package's __init__ re-exporting its own modules is not a circle of the architecture
    edges = {a: {b for b in bs if not b.startswith(a + ".")} for a, bs in edges.items()}
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(node: str, stack: list[str]) -> bool:
        state[node] = 1
        for nxt in edges.get(node, ()):
            if state.get(nxt) == 1:
                cycle.extend(stack[stack.index(nxt):] + [node, nxt] if nxt in stack else [node, nxt])
                return True
            if state.get(nxt) is None and visit(nxt, stack + [node]):
                return True
        state[node] = 2
        return False

    for node in sorted(edges):
        if state.get(node) is None and visit(node, []):
            break
    assert not cycle, " -> ".join(cycle)


def test_a_model_file_may_state_every_setting(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text(
        """
name = "my robot"
states = ["x", "y", "theta"]
inputs = ["v", "w"]
[kinematics]
G = [["cos(theta)", 0], ["sin(theta)", 0], [0, 1]]
[pose]
position = ["x", "y"]
heading = "theta"
[controller]
why = "tuned on the bench"
dt = 0.2
horizon = 35
input_bounds = { u1 = 1, u2 = "pi/4" }
[closed_loop]
start = { y = 0.3 }
duration = 12
state_tolerances = { x = 0.01 }
[cost]
sizes = [1, 1, 1, 1, 1, 1, 1]
""",
        encoding="utf-8",
    )
    s = design_settings(load_model(str(path)))
    assert (s.controller.dt, s.controller.horizon, s.closed_loop.duration) == (0.2, 35, 12.0)
    assert dict(s.controller.input_bounds)["u2"] == pytest.approx((-np.pi / 4, np.pi / 4))
    assert s.closed_loop.start == (("y", 0.3),) and s.closed_loop.state_tolerances == (("x", 0.01),)
    assert s.origin("dt").origin == "model file" and s.origin("dt").why == "tuned on the bench"
    assert s.origin("solver").origin == "default"


@pytest.mark.parametrize(
    "section, match",
    [
        ("[controller]\nhorizn = 3\n", r"unknown setting 'horizn'.*did you mean 'horizon'"),
        ("[controller]\nduration = 3\n", r"'duration' belongs in \[closed_loop\], not in \[controller\]"),
        ("[closed_loop]\nduration = -1\n", r"duration must be a positive number"),
        ("[controller]\ndt = \"__import__('os')\"\n", r"dt"),
    ],
)
def test_bad_settings_in_a_model_file_exit_2(tmp_path, capsys, section, match):
    import re

    path = tmp_path / "bad.toml"
    path.write_text(
        'name = "u"\nstates = ["x", "y", "theta"]\ninputs = ["v", "w"]\n'
        '[kinematics]\nG = [["cos(theta)", 0], ["sin(theta)", 0], [0, 1]]\n' + section,
        encoding="utf-8",
    )
    assert main(["analyze", str(path), "--no-certificate", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and re.search(match, err), err
