"""The proof sketch: a LaTeX document with every computed object, compiled for real.

Each document is compiled once per session (module-scoped fixtures) with the system's
``pdflatex``; the tests read pdflatex's log (no errors, no undefined references, no
overfull lines) and the text of the PDF (``pdftotext``), which must show the computed
weights, the certified constants and the stage cost.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest
import sympy as sp

from designer import AnalysisSettings, analyze, load_model
from designer.products._latex import tex_listing
from designer.certificate import analysis_certificate, format_constant
from designer.cli import main
from designer.control.controller import ControllerSettings
from designer import design
from designer.products._latex import LINE_WIDTH, _lines, _visible_length
from designer.products.proof import LatexError, LatexNotFound, proof_sketch, write_proof

#: Every test here writes or compiles LaTeX: `-m "not latex"` skips them in a fast inner loop.
pytestmark = pytest.mark.latex

MODELS = ("diffdrive", "car", "boat", "car-trailer-1", "car-trailer-3")

needs_latex = pytest.mark.skipif(
    shutil.which("pdflatex") is None or shutil.which("pdftotext") is None,
    reason="needs pdflatex and pdftotext: apt-get install texlive-latex-base texlive-latex-recommended poppler-utils",
)


def pdf_text(pdf) -> str:
    return subprocess.run(["pdftotext", str(pdf), "-"], check=True, capture_output=True, text=True).stdout


def squeeze(text: str) -> str:
    """Text without whitespace (pdftotext and listings break lines and space freely)."""
    return re.sub(r"\s+", "", text)


def controlled_cost(analysis):
    return analysis.extension.stage_cost if getattr(analysis, "extension", None) is not None else analysis.stage_cost


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    """``designer proof MODEL --out DIR --pdf`` for each model, once: ``{name: (dir, analysis)}``."""
    if shutil.which("pdflatex") is None:
        pytest.skip("pdflatex is not installed")
    out = {}
    for name in MODELS:
        d = tmp_path_factory.mktemp(f"proof-{name}")
        assert main(["proof", name, "--out", str(d), "--pdf", "--no-progress"]) == 0
        # the document describes the design's analysis: the model file's settings included
        out[name] = (d, design(load_model(name), {"certify": False}).analysis)
    return out


@pytest.fixture(scope="module")
def with_settings(tmp_path_factory):
    """The car's document with the paper's MPC settings (Section 5), compiled once."""
    if shutil.which("pdflatex") is None:
        pytest.skip("pdflatex is not installed")
    analysis = analyze(load_model("car"))
    from designer.proposal import IPOPT_ACCEPTABLE

    settings = ControllerSettings(dt=0.25, horizon=400, input_bounds={"u1": 5, "u2": 2.5}, max_iterations=100,
                                  cold_max_iterations=300, solver_options=IPOPT_ACCEPTABLE)
    files = write_proof(analysis, tmp_path_factory.mktemp("proof-settings"), pdf=True, controller_settings=settings)
    return files, analysis


# ---------------------------------------------------------------- compiled documents
@needs_latex
@pytest.mark.parametrize("name", MODELS)
def test_the_document_compiles_cleanly(compiled, name):
    d, _ = compiled[name]
    log = (d / f"proof-{name}.log").read_text(encoding="latin-1")
    assert (d / f"proof-{name}.pdf").stat().st_size > 10_000
    assert not [ln for ln in log.splitlines() if ln.startswith("!")], "LaTeX errors"
    assert "undefined" not in log.lower(), [ln for ln in log.splitlines() if "undefined" in ln.lower()]
    assert "Rerun to get" not in log
    # long expressions are broken over lines: nothing sticks into the margin
    assert "Overfull \\hbox" not in log, [ln for ln in log.splitlines() if "Overfull" in ln]


@needs_latex
@pytest.mark.parametrize("name", MODELS)
def test_the_pdf_shows_weights_constants_and_cost(compiled, name):
    d, analysis = compiled[name]
    text = pdf_text(d / f"proof-{name}.pdf")
    flat = squeeze(text)
    r = ",".join(str(x) for x in analysis.homogeneity.r)
    if analysis.model.kind == "drift":
        assert f"r=({r})" in flat
    else:
        assert f"w=({','.join(map(str, analysis.weights))})" in flat
        assert f"(n1,...,nr)=({','.join(map(str, analysis.growth_vector))})" in flat
    cert = analysis_certificate(analysis)
    assert f"=maxMi={format_constant(cert.M)}" in flat  # M = max_i M_i = ...
    for m in cert.components:
        if m is not None:
            assert format_constant(m) in text
    cost = controlled_cost(analysis)
    # as listed: a number of more than 40 digits keeps its first 24 and last 12 (tex_listing)
    assert squeeze(tex_listing(f"l = {cost.expression}")) in flat
    assert f"d={cost.d}" in flat
    assert "What the user must still verify" in text
    assert "Global asymptotic null controllability" in text.replace("\n", " ")


@needs_latex
def test_the_pdf_lists_the_mpc_settings(with_settings):
    files, analysis = with_settings
    assert files.pdf is not None and files.warnings == ()
    text = squeeze(pdf_text(files.pdf))
    assert "MPCsettings" in text
    assert "N=400" in text and "T=Nδt=100s" in text
    assert "−5≤u1≤5" in text or "-5≤u1≤5" in text
    assert "Ipopt" in text or "ipopt" in text
    assert "iterationlimitpersolve" in text and "100(fromacoldguess300)" in text
    # the acceptable termination ends solves short of the tolerance: the sketch says so, each on its row
    assert "solveroptions" in text and "acceptabletol=1.0·10−6" in text and "acceptableiter=15" in text
    log = files.log.read_text(encoding="latin-1")
    assert "Overfull \\hbox" not in log


# ---------------------------------------------------------------- what the document contains
def test_everything_the_issue_lists_is_in_the_car_document():
    analysis = analyze(load_model("car"))
    cert = analysis_certificate(analysis)
    tex = proof_sketch(analysis, cert)
    for needle in [
        r"\section{The model}",
        r"\dot{\boldsymbol q} = G(\boldsymbol q)\,\boldsymbol v",  # the model
        r"\section{Lie brackets and growth vector}",
        r"Y_{4} &= [X_{1}, [X_{1}, X_{2}]]",  # brackets used, the adapted frame
        "(n_1, \\dots, n_r) = (2, 3, 4)",  # growth vector
        "w = (1, 3, 2, 1)",  # weights
        r"(w = 3,\ \operatorname{ord}_p = 3)",  # privileged coordinates with their orders
        r"h_{3}(\Lambda_\alpha \boldsymbol x, \Delta_\alpha \boldsymbol u) &=",  # identity (2) written out
        r"\left(\alpha v_{1}\right) \left(\alpha z_{4}\right)",
        r"\section{The residual and the constants of (4)}",
        r"R_{3}(\Lambda_\alpha \boldsymbol x, \Delta_\alpha \boldsymbol u) &= \frac{\alpha v_{1} \left(- \alpha z_{4} + \tan{\left(\alpha z_{4} \right)}\right)}{l}",
        rf"\le {format_constant(cert.components[2])}\, \alpha^{{4}} \le M \alpha^{{2 + \eta}}",  # like (13)
        r"M = \max_i M_i = " + format_constant(cert.M),
        r"\section{The second-order extension: Proposition 3.1}",
        r"D = \operatorname{diag}",  # the actuation matrix
        r"\bar{\boldsymbol r} = (1,\allowbreak 3,\allowbreak 2,\allowbreak 1,\allowbreak 1,\allowbreak 1)",
        r"\section{The stage cost (7)}\label{sec:cost}",
        r"\label{eq:cost}",
        r"\begin{theorem}[Theorem~3.5 of~\cite{ERE23}]",
        r"\paragraph{What the user must still verify.}",
        r"\textbf{Global asymptotic null controllability of the homogeneous approximation}",
        r"\textbf{A sufficiently long prediction horizon.}",
    ]:
        assert needle in tex, needle
    assert r"\section{MPC settings}" not in tex  # only when a controller was designed


def test_the_boat_document_follows_section_4():
    analysis = analyze(load_model("boat"))
    tex = proof_sketch(analysis)
    assert r"\section{Lie brackets and growth vector}" not in tex
    assert "as for the boat in Section~4" in tex
    assert r"h_{5}(\Lambda_\alpha \boldsymbol x, \Delta_\alpha \boldsymbol u) &=" in tex
    assert r"|R_{4}(\Lambda_\alpha \boldsymbol x, \Delta_\alpha \boldsymbol u)| &\le" in tex
    assert r"R_{1} = R_{2} = R_{3} = R_{6} = 0" in tex
    # a model with drift has no Proposition 3.1: its box is that of (4) in [7], and what was checked
    # begins with its accessibility, a sentence of its own
    assert "on which~\\eqref{eq:bound} is asked\nfor (Definition~4.1 of~\\cite{CGW20})" in tex
    assert "Proposition~3.1" not in tex
    assert "\\paragraph{Checked by the tool.}\nThe accessibility rank condition of the approximation" in tex


def test_the_given_certificate_is_the_one_printed():
    analysis = analyze(load_model("diffdrive"))
    cert = analysis_certificate(analysis, rho="1/2", eta=1)
    tex = proof_sketch(analysis, cert)
    assert r"\eta = 1, \qquad \varrho = \frac{1}{2}, \qquad M = \max_i M_i = " + format_constant(cert.M) in tex


def test_long_expressions_are_cut_into_lines():
    x = sp.symbols("x1:13")
    long_sum = sp.Add(*[sp.sin(xi) * xi**2 for xi in x])
    lines = _lines(long_sum)
    assert len(lines) >= 2
    assert all(_visible_length(ln) <= LINE_WIDTH for ln in lines)
    # a product too long for one line is cut between its factors, continued with \cdot
    product = sp.Mul(*[sp.cos(x[0] + x[1] + x[2] + x[3] + xi) for xi in x[4:10]])
    lines = _lines(product)
    assert len(lines) > 1 and all(ln.startswith(r"\cdot") for ln in lines[1:])
    for xi in x[4:10]:  # every factor whole, on exactly one line
        assert sum(sp.latex(sp.cos(x[0] + x[1] + x[2] + x[3] + xi)) in ln for ln in lines) == 1
    assert _lines(x[0] + x[1]) == [sp.latex(x[0] + x[1])]


# ---------------------------------------------------------------- without LaTeX, and LaTeX failing
def test_without_pdflatex_the_tex_is_written_and_the_message_says_how(tmp_path, monkeypatch, capsys):
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    out = tmp_path / "out"
    assert main(["proof", "diffdrive", "--out", str(out), "--pdf"]) == 2
    captured = capsys.readouterr()
    tex = out / "proof-diffdrive.tex"
    assert tex.read_text().startswith("\\documentclass")
    assert f"wrote {tex}" in captured.out
    assert "pdflatex was not found" in captured.err
    assert "apt-get install texlive-latex-base texlive-latex-recommended" in captured.err
    with pytest.raises(LatexNotFound, match=r"apt-get install texlive-latex-base") as info:
        write_proof(analyze(load_model("diffdrive")), out, pdf=True, stem="again")
    assert info.value.tex == out / "again.tex" and info.value.tex.exists()


def test_the_tex_alone_needs_no_latex(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    files = write_proof(analyze(load_model("car")), tmp_path / "tex")
    assert files.pdf is None and files.tex.name == "proof-car.tex" and files.tex.exists()


@needs_latex
def test_a_latex_failure_quotes_the_log(tmp_path, monkeypatch):
    import designer.products.proof as proof

    monkeypatch.setattr(
        proof, "proof_sketch", lambda *a, **k: "\\documentclass{article}\\begin{document}\\nosuchmacro\\end{document}\n"
    )
    with pytest.raises(LatexError, match=r"pdflatex failed on .*Undefined control sequence"):
        write_proof(analyze(load_model("diffdrive")), tmp_path, pdf=True)


def test_a_sum_times_a_power_of_alpha_keeps_its_parentheses():
    """Identity (2) for wheel speeds: h_2 = R w_l / 2 + R w_r / 2 is dilated to alpha (R w_l / 2 + R w_r / 2);
    without the parentheses it read alpha R w_l / 2 + R w_r / 2 (found by a new-user trial)."""
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "models" / "skid-steer-wheels.toml"
    tex = proof_sketch(analyze(load_model(str(path))))
    # a long component continues on a line of its own (LONG_ROW): "... \\\n  &= alpha (...)"
    rows = re.findall(r"h_\{\d+\}\(\\Lambda_\\alpha \\boldsymbol x, \\Delta_\\alpha \\boldsymbol u\) &= .*(?:\n  &= .*)?", tex)
    assert rows
    sums = 0
    for row in rows:
        rhs = row.rsplit("= ", 1)[1].rstrip(" \\")
        power, _, factor = rhs.partition(r"\,")
        if power.startswith(r"\alpha") and (" + " in factor or " - " in factor or factor.startswith("-")):
            sums += 1
            assert factor.startswith(r"\left(") and factor.endswith(r"\right)"), row
    assert sums >= 2  # the heading's and a position's rows are sums here


ALPHA_TRAILER = """
name = "unicycle with trailer, Greek names"
states = ["x", "y", "alpha", "eta"]
inputs = ["v", "w"]
[parameters]
d = 1
[kinematics]
G = [["cos(alpha)", 0], ["sin(alpha)", 0], [0, 1], ["sin(alpha - eta)/d", 0]]
"""


def test_a_model_s_names_that_are_the_sketch_s_letters_are_set_apart():
    """A heading named alpha is not the dilation's alpha, nor a length d the cost's degree,
    nor the boat's mass m its number of inputs (found by a new-user trial)."""
    from designer.model import model_from_toml

    tex = proof_sketch(analyze(model_from_toml(ALPHA_TRAILER)))
    assert ("The model's names $\\mathsf{alpha}$, $\\mathsf{eta}$, $\\mathsf{d}$ are set in sans serif, "
            "apart from this sketch's own $\\alpha$, $\\eta$, $d$.") in tex
    assert r"\cos{\left(\mathsf{alpha} \right)}" in tex and r"\frac{\sin{\left(\mathsf{alpha} - \mathsf{eta} \right)}}{\mathsf{d}}" in tex
    # the residual, in privileged coordinates: the model's d beside the dilation's alpha
    residual = tex[tex.index(r"\section{The residual"):]
    assert r"\mathsf{d}" in residual and r"\sin{\left(\alpha z_{2} \right)}" in residual
    cost = tex[tex.index(r"\section{The stage cost"):]
    assert "homogeneous of degree $d$" in cost
    boat = proof_sketch(analyze(load_model("boat")))
    assert r"($m = 2$), parameters" in boat and r"$\mathsf{m} = 10$" in boat
    assert "The model's name $\\mathsf{m}$ is set in sans serif, apart from this sketch's own $m$." in boat
    car = proof_sketch(analyze(load_model("car")))
    assert "sans serif" not in car  # l, c_v, c_theta are none of the sketch's letters


def test_a_negative_setpoint_reads_as_a_sum_in_the_deviation():
    """A trial's unicycle parked at y = -1 read |y - -1| in its proof sketch."""
    from types import SimpleNamespace

    from designer.products.proof import _deviation

    import math

    run = SimpleNamespace(setpoint=[2.0, -1.0, -math.pi / 2, 0.0], state_names=("x", "y", "theta", "v"))
    assert [_deviation(n, run) for n in run.state_names] == ["x - 2", "y + 1", r"\theta + \frac{\pi}{2}", "v"]


def test_a_long_component_of_identity_2_is_set_on_two_lines():
    """A trial's towing robot: h_4 on one line ran 218 pt past the page."""
    import sympy as sp

    from designer.products.proof import LONG_ROW, _homogeneity_rows

    z, v, w, a, d = sp.symbols("z2 v w a d")
    short, long = (_homogeneity_rows([z], [v, w], [h], [2], [1, 1], 0)[0]
                   for h in (v * z, sum(a**k * w * z**2 / d**k for k in range(1, 6))))
    assert " \\\\\n  &= " not in short and short.count("&=") == 1
    assert long.count("&=") == 2 and " \\\\\n  &= \\alpha" in long and len(long) > LONG_ROW


def test_a_nonzero_tau_is_argued_with_remark_3_2_or_said_uncovered():
    # the kinematics of any tau give the extension of degree 0 that Proposition 3.1 assumes
    kinematic = proof_sketch(analyze(load_model("diffdrive"), AnalysisSettings(tau=sp.Rational(1, 2))))
    assert r"\bar\tau = 0" in kinematic and "Remark~3.2" in kinematic and r"R_i(\Lambda_\alpha \boldsymbol z, \alpha^{" in kinematic
    assert r"\emph{not} covered" not in kinematic
    # a boat of degree 1 is outside the theory of [7] (tau <= 0), and the sketch says so
    boat = proof_sketch(analyze(load_model("boat"), AnalysisSettings(tau=1)))
    assert r"$\tau = 1 > 0$: the theorem below is \emph{not} covered by it" in boat
    assert r"\emph{not} covered" not in proof_sketch(analyze(load_model("boat")))


def test_the_proof_sketch_says_why_the_horizon_is_longer_than_proposed():
    # a closed loop that stalled and ran again with twice the horizon (run_until_parked)
    from designer import Rerun

    analysis = analyze(load_model("diffdrive"))
    run = Rerun(stalled=True, horizon=30, dt=0.2, duration=60.0, since=1.8, value_ratio=1.5e-4)
    longer = Rerun(stalled=False, horizon=60, dt=0.2, duration=60.0, since=None, value_ratio=3e-9)
    from designer.control.simulation import SimulationResult
    import numpy as np

    K = 8
    result = SimulationResult(
        t=np.arange(K + 1.0), x=np.zeros((K + 1, 1)), u=np.zeros((K, 1)), V=np.geomspace(1, 1e-9, K),
        iterations=np.ones(K, int), solve_time=np.ones(K), success=np.ones(K, bool), status=("ok",) * K,
        fine_t=np.arange(K + 1.0), fine_x=np.zeros((K + 1, 1)), first_accuracy_time=None, accuracy=(),
        state_names=("x",), input_names=("u",), setpoint=np.zeros(1), wall_time=1.0, settling_time=2.0,
    )
    tex = proof_sketch(analysis, result=result, reruns=(run, longer))
    assert "The horizon above is longer than first proposed" in tex
    assert "N = 30 (T = 6 s) stalled from t = 1.80 s at 1.5e-04 V(0)." in tex
    assert "The duration is longer than first proposed" in tex
    assert "the 60 s run ended with its value still falling, at 3.0e-09 V(0)." in tex
    assert "than first proposed" not in proof_sketch(analysis, result=result)


def test_the_sketch_states_the_plans_applied_the_bounds_origins_and_the_late_steps():
    """A new user's trial: the sketch said "the first input of each solution is applied" of a
    controller that compares plans, restarts and continues, listed the designer's proposed speed
    bounds as if stated, and kept quiet about steps slower than dt."""
    from dataclasses import replace

    import numpy as np

    d = design(load_model("unicycle"), {"horizon": 5, "restarts": 2, "state_bounds": {"v1": (-0.3, 0.3)}})
    result = d.simulate(duration=4 * d.settings.controller.dt, progress=False)
    dt = d.settings.controller.dt
    tex = d.proof_tex(replace(result, solve_time=np.r_[0.05, np.full(result.solve_time.size - 1, dt / 10)]))
    assert "at each step the first input of the lowest of several plans is applied" in tex
    assert "the optima of $2$ other initial guesses" in tex and "(at most $3$ more solves)" in tex
    origin = d.settings.origin("state_bounds").origin
    assert f"$-0.3 \\le v_{{1}} \\le 0.3$ ({origin})" in tex and origin != "default"
    assert "took longer than the sampling time" not in tex
    late = d.proof_tex(replace(result, solve_time=np.r_[0.05, np.full(result.solve_time.size - 1, 2 * dt)]))
    assert f"{result.solve_time.size - 1} of the {result.solve_time.size} steps took longer than the sampling time" in late
    # the paper's controller applies its solutions
    paper = proof_sketch(analyze(load_model("diffdrive")), controller=design(load_model("diffdrive"),
                                                                             {"certify": False}).controller)
    assert "the first input of each solution is applied (after a failed solve" in paper
