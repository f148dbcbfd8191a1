"""Write the guided notebooks of ``notebooks/`` (stored without outputs).

Run ``python notebooks/build.py`` after editing the cells below; the notebooks are
generated, so edit this file rather than the ``.ipynb`` files.  Every notebook has one
switch in its first code cell, ``FULL_REPRODUCTION = False``: quick runs by default (Run All
in well under 3 minutes), ``True`` for the paper's full runs.  The environment variable
``DESIGNER_NOTEBOOK_QUICK`` overrides it (``1``: quick, as the tests run; ``0``: full).

``python notebooks/build.py --strip [FILE]`` writes a notebook (FILE, else standard input)
to standard output without outputs, execution counts and the metadata a run adds: the git
filter of ``.gitattributes`` (``docs/notebooks.md``), and what ``tests/test_notebooks.py``
checks.  ``python notebooks/build.py --time [--full] [NAME ...]`` runs notebooks with
nbclient and prints the wall time of Run All (the timings in ``docs/notebooks.md``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: Run All on this project's 2-core machine (``--time``; docs/notebooks.md): the default
#: (quick) and with ``FULL_REPRODUCTION = True``.
TIMES = {
    "01": ("20 s", "25 s"),
    "02": ("30 s", "6 minutes"),
    "03": ("1.5 minutes", "2 minutes"),
    "04": ("30 s", "40 s"),
    "05": ("10 s", "30 s"),
}


def switch(number: str, full: str) -> str:
    """The first lines of a notebook's first code cell: its one switch, with the times."""
    quick_time, full_time = TIMES[number]
    return f"""\
# The one switch of this notebook. False: quick runs, Run All in about {quick_time} here.
FULL_REPRODUCTION = False  # True: {full}, about {full_time}
# (DESIGNER_NOTEBOOK_QUICK in the environment, if set, overrides it: 1 quick, as the tests run; 0 full)
_env = os.environ.get("DESIGNER_NOTEBOOK_QUICK", "").strip()
QUICK = _env != "0" if _env else not FULL_REPRODUCTION
print(("quick mode" if QUICK else "full runs") + (" (set by DESIGNER_NOTEBOOK_QUICK)" if _env else ""))"""


def setup(number: str, full: str) -> str:
    """The first code cell of notebooks 1, 2, 3 and 5: the switch and the imports."""
    return f"""\
import os
from dataclasses import replace

import sympy as sp
from IPython.display import Math, display

from designer import analyze, design, load_model

{switch(number, full)}"""


def quick_note(quick: str, full: str) -> str:
    """The note above a notebook's closed loop: what quick mode runs, and the full run."""
    return (f"> **Quick mode** (the default, `FULL_REPRODUCTION = False` in the first code cell): {quick} "
            f"With `FULL_REPRODUCTION = True` {full} (times in `docs/notebooks.md`).")


def paper_comparison(paper_time: float, recorded: str | None = None):
    """The cell comparing the run's first sub-mm, sub-degree time with the paper's.

    ``recorded``: the full run's result (docs/paper-results.md), quoted when a quick run
    cannot reach the paper's accuracy.
    """
    quote = "" if recorded is None else f"""
    if QUICK:
        print("the full run (FULL_REPRODUCTION = True), recorded in docs/paper-results.md: {recorded}")"""
    return code(f"paper_time = {paper_time}\n" + """t = result.first_accuracy_time
if t is None:
    print(f"sub-mm, sub-degree accuracy not reached within {duration} s (paper: {paper_time} s)"
          + (" -- expected in quick mode" if QUICK else ""))""" + quote + """
else:
    print(f"first sub-mm, sub-degree accuracy: {t:.2f} s (paper: {paper_time} s, "
          f"difference {100 * (t - paper_time) / paper_time:+.2f} %)")
""")


def md(text: str):
    return ("markdown", text.strip("\n"))


def code(text: str):
    return ("code", text.strip("\n"))


# -- 01 differential drive ------------------------------------------------------------------
DIFFDRIVE = [
    md("""
# 1. The differential drive: from the kinematic model to a stabilizing MPC

This notebook follows Section 3 of Ebel, Rosenfelder & Eberhard, *A note on the predictive control of
non-holonomic systems and underactuated vehicles in the presence of drift* (PAMM 2023), for its first
example, the differential-drive robot (8). We go through the design procedure one step at a time:

1. the kinematic model $\\dot q = G(q)\\,v$;
2. Lie brackets and the growth vector: which directions the vehicle can reach, and how fast;
3. weights and privileged coordinates;
4. the homogeneous approximation and its parameters $(r, s, \\tau)$ (Definition 2.1);
5. the second-order extension with actuator dynamics (Proposition 3.1);
6. the residual bound (4) with certified constants;
7. the mixed-exponent stage cost (7);
8. the closed loop of the MPC (6), compared with the paper's Section 5.

Each step is one function of `designer`; `designer.design(model)` runs them all.
"""),
    code(setup("01", "the paper's whole closed loop (50 s simulated)")),
    md("""
## The model

A robot with two driven wheels on a common axle moves forward with speed $v_1$ and turns with rate $v_2$.
Its pose is $q = (x, y, \\theta)$. The wheels cannot slip sideways, so the velocity
$\\dot q = v_1 X_1(q) + v_2 X_2(q)$ always lies in the plane spanned by the two columns of $G(q)$: three
coordinates, but only two independent directions of motion. That is what *non-holonomic* means.
"""),
    code('''
model = load_model("diffdrive")
print(model.description)
q, v = sp.Matrix(model.states), sp.Matrix(model.inputs)
qdot = sp.Matrix([sp.Symbol(rf"\\dot{{{sp.latex(s)}}}") for s in q])  # a dot over each state, not over the vector
display(Math(sp.latex(qdot) + " = " + sp.latex(model.G) + sp.latex(v)))
'''),
    md("""
## Lie brackets: the missing direction

Sideways motion is still possible, by manoeuvring: drive forward a little, turn, drive back, turn back.
The net displacement of this cycle is, to second order, the Lie bracket
$[X_1, X_2](q) = DX_2(q)\\,X_1(q) - DX_1(q)\\,X_2(q)$. Let us compute it by hand with SymPy.
"""),
    code('''
X1, X2 = model.G[:, 0], model.G[:, 1]
def bracket(X, Y):
    return sp.simplify(Y.jacobian(q) * X - X.jacobian(q) * Y)
X12 = bracket(X1, X2)
display(Math(r"[X_1, X_2] = " + sp.latex(X12)))
p = {s: 0 for s in model.states}
A = sp.Matrix.hstack(X1, X2, X12).subs(p)
display(Math(r"\\left[X_1\\;X_2\\;[X_1,X_2]\\right](0) = " + sp.latex(A)))
print("rank at the setpoint:", A.rank())
'''),
    md("""
At the origin the two fields span a plane ($n_1 = 2$) and the bracket adds the third direction
($n_2 = 3$): the **growth vector** is $(2, 3)$ and the **degree of non-holonomy** is $r = 2$. This is the
Lie algebra rank condition: the model is controllable near the setpoint. `designer.symbolic.lie_algebra` does the
same for any model, enumerating brackets along a Lyndon basis so that redundant ones are skipped.

A direction that needs a bracket of length $s$ is reached *slowly*: moving a distance $\\varepsilon$ along
it costs inputs of size $\\varepsilon^{1/s}$. Each coordinate therefore gets a **weight** $w_j$, the
length of the bracket that first reaches it.
"""),
    code('''
analysis = analyze(model)
la = analysis.lie_algebra
print("growth vector:", la.growth_vector, " degree of nonholonomy:", la.degree_of_nonholonomy)
print("adapted frame:", ", ".join(la.frame_labels))
print("weights:", analysis.coordinates.weights)
'''),
    md("""
## Privileged coordinates

Weights only make sense in coordinates that are adapted to them: a coordinate $z_j$ is **privileged** if
its non-holonomic order (the fewest Lie derivatives along $X_1, X_2$ that make it non-zero at $p$) equals
$w_j$. For the differential drive at the origin the model's own coordinates already are privileged:
$x$ and $\\theta$ have order 1, $y$ has order 2 ($X_1 y = \\sin\\theta$ vanishes at $0$, but
$X_2 X_1 y = \\cos\\theta$ does not). The designer constructs $z(q)$ in general (Bellaïche's algebraic
construction) and verifies the orders; notebook 5 shows a case where corrections are needed.
"""),
    code('''
pc = analysis.coordinates
display(pc)
print("verified orders ord_p(z_j):", pc.orders, " aligned with the model's states:", pc.aligned)
'''),
    md("""
## The homogeneous approximation

Writing the fields in privileged coordinates and keeping, in each component $j$, only the terms of
weighted degree $w_j - 1$ gives the **homogeneous (nilpotent) approximation** $\\dot z = h(z, v)$. It is
homogeneous in the sense of Definition 2.1: with dilations $\\Lambda_\\alpha z = (\\alpha^{r_1} z_1, \\dots)$
and $\\Delta_\\alpha v = (\\alpha^{s_1} v_1, \\dots)$, $h(\\Lambda_\\alpha z, \\Delta_\\alpha v) =
\\alpha^{\\tau} \\Lambda_\\alpha h(z, v)$, here with $r = w$, $s = (1, 1)$, $\\tau = 0$.
We check the identity by substitution.
"""),
    code('''
display(analysis.approximation)
hp = analysis.homogeneity
print("r =", hp.r, " s =", hp.s, " tau =", hp.tau)
alpha = sp.Symbol("alpha", positive=True)
z, u = hp.states, hp.inputs
dilate = {**{zi: alpha**ri * zi for zi, ri in zip(z, hp.r)}, **{ui: alpha**si * ui for ui, si in zip(u, hp.s)}}
lhs = sp.Matrix(hp.h).xreplace(dilate)
rhs = alpha**hp.tau * sp.diag(*[alpha**ri for ri in hp.r]) * sp.Matrix(hp.h)
print("h(Lambda z, Delta v) == alpha^tau Lambda h(z, v):", sp.simplify(lhs - rhs) == sp.zeros(len(z), 1))
'''),
    md("""
## The second-order extension (Proposition 3.1)

The robot is not commanded in velocities but in force $u_1$ and torque $u_2$, (9):
$\\dot v = D u$ with $D = \\operatorname{diag}(1/m, 1/J)$. Proposition 3.1 extends the approximation to
$\\bar h = (h, D u)$ with $\\bar r = (r, s)$ and $\\bar s = s$: the velocities get the weights of the inputs.
The MPC controls this extension, with states $(x, y, \\theta, v_1, v_2)$.
"""),
    code('''
ext = analysis.extension
print("extension states:", ext.homogeneity.states, " inputs:", ext.homogeneity.inputs)
print("r_bar =", ext.homogeneity.r, " s_bar =", ext.homogeneity.s)
'''),
    md("""
## The residual bound (4)

The approximation is only useful if what it leaves out is of higher order: condition (4) asks for
$|R_i(\\Lambda_\\alpha z, \\Delta_\\alpha v)| \\le M \\alpha^{r_i + \\tau + \\eta}$ on a box
$|z|, |v| \\le \\rho$. The designer finds the exponent $\\eta$ from the expansion and certifies $M$ by
interval arithmetic, so the bound is proved, not sampled.
"""),
    code('''
d = design(model)
print("residual exponent eta =", analysis.residual.eta)
display(d.certificate)
'''),
    md("""
## The stage cost (7)

The cost must be homogeneous too: $\\ell(x, u) = \\sum_i c_i |x_i|^{d/r_i} + \\sum_j c'_j |u_j|^{d/s_j}$.
The smallest degree making every exponent an even integer is $d = 2\\,\\mathrm{lcm}(r, s) = 4$, so $y$
(weight 2) enters squared and everything else to the fourth power. The paper's cost is
$x_1^4 + x_2^2 + x_3^4 + x_4^4 + x_5^4 + u_1^4 + u_2^4$; we check that the designer found the same.
"""),
    code('''
cost = d.cost
display(Math(r"\\ell = " + sp.latex(cost)))
x, y, theta, v1, v2 = d.control_model.states
u1, u2 = d.control_model.inputs
paper = x**4 + y**2 + theta**4 + v1**4 + v2**4 + u1**4 + u2**4
print("equal to the paper's cost:", sp.expand(cost - paper) == 0)
'''),
    md("""
## The closed loop

Section 5 of the paper: sampling time $\\Delta t = 0.1$ s, horizon $N = 60$, $|u_1| \\le 0.2$ N,
$|u_2| \\le \\pi/5$ N m, start at $x = -1.5$ m, $y = 0.75$ m, every angle and velocity zero.
The paper reports the first time with $|x|, |y| < 1$ mm and $|\\theta| < 1°$: **26.51 s**.

""" + quick_note(
        "the closed loop is the paper's, with the paper's settings, and stops as soon as it reaches the "
        "paper's accuracy, so the comparison below is a real one.",
        "it runs the paper's whole 50 s, the value function falling to about $10^{-11}$ as in its Figure 1.")),
    code('''
settings, duration = d.settings.controller, d.duration
print(f"dt = {settings.dt} s, N = {settings.horizon}, input bounds {settings.input_bounds_dict}, {duration} s")
result = d.simulate(stop_at_accuracy=QUICK)  # quick: stop at the paper's accuracy
print(result)
'''),
    code('''
fig_path = result.plot_path()
fig_value = result.plot_value()
'''),
    md("""
The value function falls by many orders of magnitude, the hallmark of a controller that really converges;
with a quadratic cost it would stall (notebook 5). Now the comparison with the paper:
"""),
    paper_comparison(26.51),
    md("""
Small differences to the paper come from the transcription (RK4 with 4 steps per interval, Ipopt at
tolerance $10^{-13}$) and from reading the accuracy on a fine grid inside the sampling intervals; see
`docs/paper-results.md`. Next: the car, where the brackets go one level deeper.
"""),
]

# -- 02 car -------------------------------------------------------------------------------------
CAR = [
    md("""
# 2. The kinematic car: weights (1, 3, 2, 1) and a cost with exponents up to 12

The rear-wheel-driven car (10) has four states: position $(x, y)$ of the rear axle, heading $\\theta$ and
steering angle $\\varphi$. It is driven with speed $v_1$ and steering rate $v_2$; (14) adds actuator
dynamics $\\dot v_1 = c_v u_1$, $\\dot v_2 = c_\\theta u_2$. Compared with the differential drive, one more
bracket is needed, and the stage cost shows why a single quadratic cost cannot work.
"""),
    code(setup("02", "the paper's closed loop (150 s simulated, N = 400)")),
    code('''
model = load_model("car")
print(model.description)
q, v = sp.Matrix(model.states), sp.Matrix(model.inputs)
qdot = sp.Matrix([sp.Symbol(rf"\\dot{{{sp.latex(s)}}}") for s in q])  # a dot over each state, not over the vector
display(Math(sp.latex(qdot) + " = " + sp.latex(model.G) + sp.latex(v)))
'''),
    md("""
## Brackets

$X_1$ drives, $X_2$ steers. Steering then driving turns the car: $[X_1, X_2]$ points along $\\theta$.
Driving while turning moves it sideways: $[X_1, [X_1, X_2]]$ points along $y$. The growth vector is
$(2, 3, 4)$ and the degree of non-holonomy $r = 3$.
"""),
    code('''
def bracket(X, Y):
    return sp.simplify(Y.jacobian(q) * X - X.jacobian(q) * Y)
X1, X2 = model.G[:, 0], model.G[:, 1]
X12 = bracket(X1, X2)
X112 = bracket(X1, X12)
for name, X in (("X_1", X1), ("X_2", X2), ("[X_1, X_2]", X12), ("[X_1, [X_1, X_2]]", X112)):
    display(Math(name + " = " + sp.latex(X)))
analysis = analyze(model)
print("growth vector:", analysis.growth_vector, " adapted frame:", ", ".join(analysis.lie_algebra.frame_labels))
'''),
    md("""
## Weights and privileged coordinates

The weights are the bracket lengths: $x$ and $\\varphi$ are reached directly (weight 1), $\\theta$ by a
bracket of length 2, $y$ by one of length 3. At the origin the model's coordinates are privileged, so
$r = (1, 3, 2, 1)$ in $(x, y, \\theta, \\varphi)$, as in the paper.
"""),
    code('''
display(analysis.coordinates)
print("weights in (x, y, theta, phi):", analysis.homogeneity.r)
display(analysis.approximation)
'''),
    md("""
The approximation $h = (v_1, v_1\\theta, v_1\\varphi/l, v_2)$ replaces $\\cos\\theta$ by 1, $\\sin\\theta$ by
$\\theta$ and $\\tan\\varphi$ by $\\varphi$, but it keeps exactly the terms of the right weighted degree,
which a Jacobian linearisation (that loses controllability) does not.

## Second-order extension, residual and stage cost

With the actuator dynamics the extension has $\\bar r = (1, 3, 2, 1, 1, 1)$. The degree of the cost is
$d = 2\\,\\mathrm{lcm}(1, 3, 2, 1) = 12$: $x^{12}$, $y^4$, $\\theta^6$, $\\varphi^{12}$, velocities and
inputs to the 12th power. The paper scales the terms (its Section 5) to
$10^{12} x^{12} + 10^6 y^4 + 10^6 \\theta^6 + \\varphi^{12} + v_1^{12} + v_2^{12} + 10^{-2}(u_1^{12} + u_2^{12})$;
any positive weights keep the homogeneity. `design` uses the paper's weights for its vehicles.
"""),
    code('''
from designer import design_settings

# the paper's own experiment: the [paper] section of car.toml over the settings of its design
d = design(model, design_settings(model, paper=True))
print("r_bar =", d.analysis.extension.homogeneity.r, " d =", d.analysis.extension.stage_cost.d)
display(d.certificate)
display(Math(r"\\ell = " + sp.latex(d.cost)))
x, y, theta, phi, v1, v2 = d.control_model.states
u1, u2 = d.control_model.inputs
paper = (10**12 * x**12 + 10**6 * y**4 + 10**6 * theta**6 + phi**12 + v1**12 + v2**12
         + sp.Rational(1, 100) * (u1**12 + u2**12))
print("equal to the paper's cost:", sp.expand(d.cost - paper) == 0)
'''),
    md("""
The certificate uses the box $\\rho = 1$, inside the domain $|\\varphi| < \\pi/2$ of $\\tan\\varphi$; the
paper's hand bound (11)-(13) has $\\eta = 2$, $M = \\max\\{1/2, 1/l\\}$.

## The closed loop

Paper's Section 5: $\\Delta t = 0.25$ s, $N = 400$ (a horizon of 100 s), $|u_1| \\le 5$, $|u_2| \\le 2.5$,
$|\\varphi| \\le \\pi/3$, from $x = -1.5$ m, $y = 0.75$ m. First sub-mm, sub-degree accuracy:
**125.72 s**. With terms up to the 12th power near the setpoint Newton's method converges only linearly,
so the full run takes far longer than those of the other two vehicles (see `docs/paper-results.md`).

""" + quick_note(
        "the closed loop runs 1 s with a horizon of 40 (the paper's accuracy is out of reach in minutes), "
        "each solve's objective scaled by its initial value (`objective_scale=\"value\"`), which keeps Ipopt "
        "fast with a cost that spans 30 orders of magnitude; the comparison below then quotes the full run "
        "recorded in `docs/paper-results.md`.",
        "it runs the paper's 150 s with $N = 400$.")),
    code('''
run = design(model, {"horizon": 40, "duration": 1.0, "certify": False}) if QUICK else d
settings, duration = run.settings.controller, run.duration
print(f"dt = {settings.dt} s, N = {settings.horizon}, input bounds {settings.input_bounds_dict}, {duration} s")
result = run.simulate()
print(result)
'''),
    code('''
fig_path = result.plot_path()
fig_states = result.plot()
'''),
    paper_comparison(125.72, recorded="126.23 s (paper: 125.72 s, difference +0.41 %)"),
    md("""
The car parks by a sequence of back-and-forth manoeuvres, each shorter than the last: the homogeneous cost
keeps the sideways error $y$ (weight 3) in proportion to the cheap directions, so the optimiser never
finds standing still cheaper than manoeuvring. Next: a vehicle that is not kinematic at all.
"""),
]

# -- 03 boat ---------------------------------------------------------------------------------------
BOAT = [
    md("""
# 3. The boat: an under-actuated vehicle with drift (Section 4)

A boat with two propellers at the stern, (15)/(16): $M\\ddot q = G(q) u$ with $q = (x, y, \\theta)$,
thrust $u_1$ along the heading and moment $u_2$. Water friction is neglected. There is no kinematic
model $\\dot q = G(q) v$ here: the state is $x = (q, \\dot q)$ and the dynamics $\\dot x = f(x, u)$ have a
*drift* (the boat keeps moving without input). The Lie-bracket procedure of notebooks 1 and 2 does not
apply directly; Section 4 of the paper asks instead for homogeneity parameters $(r, s, \\tau)$ found
from the Taylor expansion of $f$.
"""),
    code(setup("03", "the whole closed loop (90 s simulated, until the boat has settled)")),
    code('''
model = load_model("boat")
print(model.description)
x, u = sp.Matrix(model.states), sp.Matrix(model.inputs)
xdot = sp.Matrix([sp.Symbol(rf"\\dot{{{sp.latex(s)}}}") for s in x])  # a dot over each state, not over the vector
display(Math(sp.latex(xdot) + " = " + sp.latex(model.f)))
'''),
    md("""
## Homogeneity parameters by search

For weights $(r, s, \\tau)$, a Taylor monomial $x^a u^b$ of $f_i$ has weighted degree
$\\sum_k a_k r_k + \\sum_l b_l s_l$; homogeneity of the approximation needs every monomial to have degree at
least $r_i + \\tau$, and the approximation keeps those of degree exactly $r_i + \\tau$. These are linear
constraints on integers: `designer` searches small candidates, keeps those whose approximation is still
accessible (the Lie algebra of the approximated fields, drift included, has full rank) and prefers a small
cost degree $d$.
"""),
    code('''
analysis = analyze(model)
for c in analysis.candidates[:3]:
    print(f"r = {c.r}, s = {c.s}, tau = {c.tau}, d = {c.d}, accessibility rank {c.accessibility_rank}")
hp = analysis.homogeneity
print("chosen: r =", hp.r, " s =", hp.s, " tau =", hp.tau)
display(analysis)
'''),
    md("""
The chosen parameters are the paper's, $r = (1, 2, 1, 1, 2, 1)$, $s = (1, 1)$, $\\tau = 0$, with
$h = (x_4, x_5, x_6, u_1/m, x_3 u_1/m, u_2/I)$: $\\cos x_3 \\to 1$ and $\\sin x_3 \\to x_3$ in the
accelerations, the same mechanism as the car's approximation. The sideways position $x_2$ and its rate
$x_5$ get weight 2: the boat, like the car, cannot push sideways and must turn first.

## Residual bound and stage cost

$d = 2\\,\\mathrm{lcm}(r, s) = 4$: the paper's cost
$x_1^4 + x_2^2 + x_3^4 + x_4^4 + x_5^2 + x_6^4 + u_1^4 + u_2^4$.
"""),
    code('''
d = design(model)
print("residual exponent eta =", analysis.residual.eta)
display(d.certificate)
display(Math(r"\\ell = " + sp.latex(d.cost)))
x1, x2, x3, x4, x5, x6 = model.states
u1, u2 = model.inputs
paper = x1**4 + x2**2 + x3**4 + x4**4 + x5**2 + x6**4 + u1**4 + u2**4
print("equal to the paper's cost:", sp.expand(d.cost - paper) == 0)
'''),
    md("""
## The closed loop

Paper's Section 5: $m = 10$ kg, $I = 2$ kg m², $\\Delta t = 0.1$ s, $N = 240$, $|u_1| \\le 1.5$ N,
$|u_2| \\le 0.5$ N m, from $x_1 = -1.5$ m, $x_2 = 0.75$ m at rest. First sub-mm, sub-degree accuracy:
**34.06 s**.

""" + quick_note(
        "the closed loop is the paper's, with the paper's settings, and stops as soon as it reaches the "
        "paper's accuracy (about 340 steps with a horizon of 240), so the comparison below is a real one.",
        "it runs the whole closed loop of the model file, 90 s (900 steps), until every state has settled.")),
    code('''
settings, duration = d.settings.controller, d.duration
print(f"dt = {settings.dt} s, N = {settings.horizon}, input bounds {settings.input_bounds_dict}, {duration} s")
result = d.simulate(stop_at_accuracy=QUICK)  # quick: stop at the paper's accuracy
print(result)
'''),
    code('''
fig_path = result.plot_path()
fig_value = result.plot_value()
'''),
    paper_comparison(34.06),
    md("""
The three vehicles of the paper are done. Notebook 4 lets you enter your own.
"""),
]

# -- 04 new vehicle -----------------------------------------------------------------------------------
NEW_VEHICLE = [
    md("""
# 4. Your own vehicle: the interactive designer

`designer.widgets.ModelDesigner` is a form for a new model. Fill in

* **states** and **inputs** (comma-separated names), **parameters** (`l = 1, d1 = 0.5`);
* **G(q)**, one line per state with the entries of the line separated by commas (`cos(theta), 0`), or,
  for a system with drift (choose *with drift* as model kind), **f(x, u)** with one entry per line;
* the **setpoint** (states not named are 0), **state bounds** (`phi = pi/3` means $|\\varphi| \\le \\pi/3$);
* the **actuation** $\\dot v = \\operatorname{diag}(D)\\,u$: without it the controller is built for the
  second-order extension (5) with unit gains, $\\dot v = u$, and the report says so;
* the controller's sampling time, horizon and input bounds, and the closed loop's start and duration.

Or start from a library model with the drop-down. Then

* **Analyze** shows the growth vector, weights, privileged coordinates, approximation, $(r, s, \\tau)$,
  the certified residual bound and the stage cost;
* **Simulate** runs the closed loop (with a progress bar) and plots path and value function;
* **Export** writes the standalone controller module and the LaTeX proof sketch and offers them for
  download.

A mistake appears in red beside the field it concerns. Expressions may use `sin cos tan exp log sqrt atan
atan2 sinh cosh tanh abs` and `pi`; nothing you type is run as Python.
"""),
    code('''
import os

from IPython.display import HTML, display

from designer.widgets import ModelDesigner

''' + switch("04", "the form's closed loop with N = 40 over 20 s") + '''

form = ModelDesigner("car-trailer-1")
form
'''),
    md("""
The form opened with the car pulling one trailer, $(x, y, \\varphi, \\theta_0, \\theta_1)$. Press
**Analyze** above. The form can also be driven from code, which is what the next cells do (and how the
tests check it): its fields are `form.fields[...]`, its buttons `form.analyze_button` etc.
"""),
    code('''
form.analyze_button.click()
display(HTML(form.analysis_view.value))
'''),
    md("""
Five states, two inputs, growth vector $(2, 3, 4, 5)$: each trailer adds a level of brackets and raises
the cost's degree. The privileged coordinates are not simply the model's states any more:
$\\theta_1 - y/d_1$ has weight 4.

## A mistake

Here is what happens with a typo in $G$ (a missing parenthesis): the message appears beside the field.
"""),
    code('''
good_G = form.fields["G"].value
form.fields["G"].value = good_G.replace("cos(theta0)", "cos(theta0", 1)
form.analyze_button.click()
display(HTML(form.errors["G"].value))
form.fields["G"].value = good_G
'''),
    md("""
## Simulate and export

A closed loop of 20 s from the start pose with $\\Delta t = 0.1$ s (in quick mode a horizon of 15 and 1 s), then the export: a
`controller.py` that needs only CasADi and NumPy (`python controller.py` runs a demo) and the proof sketch
`proof-*.tex`. Both are written to `designer-export/<model>/` beside this notebook.
"""),
    code('''
form.fields["dt"].value = "0.1"  # stated: left empty, the designer would propose dt = T / N for its own T
form.fields["horizon"].value = "15" if QUICK else "40"
form.fields["duration"].value = "1" if QUICK else "20"
form.fields["input_bounds"].value = "u1 = 1, u2 = 1"
form.simulate_button.click()
print(form.result)
fig_path = form.result.plot_path()  # the form shows it too; this copy stays in the saved notebook
'''),
    code('''
form.export_button.click()
display(HTML(form.export_output.value))
'''),
    md("""
## A vehicle nobody tuned

The form above started from a library model. Here is one that is in no library: a differential-drive
robot whose pose is the point $a = 0.3$ m ahead of its axle. Nothing but the kinematics and the declared
pose is given; `design()` proposes the sampling time, the horizon, the cost's scaling and the run's length
from the analysis (`docs/choosing-settings.md`) and says why; `run_until_parked` runs the closed loop as
`designer design` does (again, with twice the horizon, if it stalls). The closed loop counts as parked only if
every state, the velocities included, stays within 1 mm (1 degree for the heading) until the end.
The run takes 10 to 20 s, also in quick mode.
"""),
    code('''
from designer import design, model_from_toml, run_until_parked
from designer.products.report import format_closed_loop

robot = model_from_toml(\'\'\'
name = "robot steered by a point ahead"
states = ["x", "y", "theta"]
inputs = ["v1", "v2"]
[parameters]
a = 0.3
[kinematics]
G = [["cos(theta)", "-a*sin(theta)"], ["sin(theta)", "a*cos(theta)"], [0, 1]]
[pose]
position = ["x", "y"]
heading = "theta"
\'\'\')
d = design(robot, {"certify": False})
for name in ("dt", "horizon", "duration", "objective_scale"):
    o = d.settings.origin(name)
    print(f"{name:16} {o.origin:9} {o.why}")
# as `designer design`: a run that stalls under the proposed horizon runs again with twice it
d, result, reruns = run_until_parked(d)
print(format_closed_loop(result))
'''),
    code('''
fig_path = result.plot_path()
fig_value = result.plot_value()
'''),
    md("""
## Your turn

Pick *unicycle* or *brockett* in the drop-down, change $G$, the setpoint or the parameters, and press the
buttons. To make the model part of the library, save it as a TOML file (`docs/model-format.md`,
`docs/adding-a-model.md`).
"""),
    code('''
ModelDesigner()
'''),
]

# -- 05 coordinates ------------------------------------------------------------------------------------
COORDINATES = [
    md("""
# 5. Why privileged coordinates and mixed exponents matter

Two experiments show what the design procedure buys:

1. the differential drive with an ordinary **quadratic** cost beside the **designed** cost (7): the
   quadratic one stalls;
2. the car parked at a **steered** setpoint $\\varphi = \\pi/6$, where the model's coordinates are not
   privileged and the cost has to be written in corrected coordinates $z(q)$.
"""),
    code(setup("05", "both closed loops over 30 s with N = 60") + '''

from designer import build_controller, simulate
from designer.products.plots import plot_values
'''),
    md("""
## 1. A quadratic cost fails on the differential drive

Take $\\ell = x^2 + y^2 + \\theta^2 + v_1^2 + v_2^2 + u_1^2 + u_2^2$. To remove a sideways error $y$ the
robot must turn and drive; along that manoeuvre it pays in $x$, $\\theta$ and the inputs. Near the target
the price of moving is of order $|y|$ (a bracket direction is reached only at second order), while the
quadratic cost saves only $y^2$: for small $y$, standing still is optimal for any finite horizon. The MPC
converges to a pose with $y \\ne 0$: Müller and Worthmann (*Quadratic costs do not always work in MPC*,
Automatica 2017) proved this for the differential drive, whatever the horizon; Coron, Grüne and Worthmann
(SIAM J. Control Optim. 2020) showed that homogeneous costs restore *cost controllability*. The designed cost weighs $y$ (weight 2) with $y^2$ but $x, \\theta$ with fourth
powers, so both sides of the trade-off scale alike.

""" + quick_note("both closed loops run 10 s with a horizon of 30; the quadratic cost's stall shows already.",
                 "they run 30 s with the paper's horizon of 60.")),
    code('''
d = design(load_model("diffdrive"), {"horizon": 30 if QUICK else 60, "certify": False})
model = d.control_model
quadratic = sum(s**2 for s in model.states) + sum(s**2 for s in model.inputs)
costs = {"quadratic": quadratic, "designed (7)": d.cost}
for label, cost in costs.items():
    display(Math(r"\\text{" + label + r"}:\\quad \\ell = " + sp.latex(cost)))
settings = d.settings.controller
duration = 10.0 if QUICK else 30.0
results = {}
for label, cost in costs.items():
    controller = build_controller(model, cost, settings)
    results[label] = simulate(controller, dict(d.start), duration, metadata={"model": label})
    final = results[label].summary()["final_state"]
    print(f"{label:>13}: after {duration:g} s  x = {final['x']:+.4f}, y = {final['y']:+.4f}, "
          f"theta = {final['theta']:+.4f}, value {results[label].V[-1]:.2e}")
'''),
    code('''
fig_values = plot_values(results)
fig_values.axes[0].set_title(f"optimal value over {duration:g} s: the quadratic cost stalls")
for label, run in results.items():
    ax = run.plot_path().axes[0]
    ax.set_title(f"{label} cost: path after {duration:g} s")
    ax.get_lines()[0].set_label(f"path, {label} cost")
    ax.legend()
'''),
    md("""
With the quadratic cost $x$, $\\theta$ and the velocities go to zero but $y$ stays: the robot parks beside
its target and the value function levels off. With the designed cost the value keeps falling and $y$
goes to zero.

## 2. A steered setpoint: coordinates that are not privileged

Park the car with its wheels turned, $\\varphi = \\pi/6$. At this setpoint the first field
$X_1 = (\\cos\\theta, \\sin\\theta, \\tan\\varphi / l, 0)$ has a component along $\\theta$: driving changes
the heading right away. In the raw coordinates, $\\theta - 0$ then has non-holonomic order 1 although the
heading's weight is 2, and $y$ has order 2 although its weight is 3. A cost in these coordinates would
use the wrong exponents. We compute the orders directly from the definition (the fewest Lie derivatives
along $X_1, X_2$ that are non-zero at the setpoint).
"""),
    code('''
car = load_model("car").with_setpoint({"phi": "pi/6"})
steered = analyze(car)
q = sp.Matrix(car.states)
fields = [car.G[:, i].subs(car.parameter_values) for i in range(car.m)]
p = dict(zip(car.states, car.setpoint))

def order(f, limit=4):
    """Non-holonomic order at p: least k with some X_i1 ... X_ik f (p) != 0."""
    layer = [sp.sympify(f)]
    for k in range(limit + 1):
        if any(sp.simplify(g.subs(p)) != 0 for g in layer):
            return k
        layer = [(sp.Matrix([g]).jacobian(q) * X)[0] for g in layer for X in fields]
    return None

pc = steered.coordinates
print("aligned with the model's coordinates:", pc.aligned)
for state, value in zip(car.states, car.setpoint):
    print(f"raw coordinate {state} - {value}: order {order(state - value)}")
display(pc)
for z, w in zip(pc.z_of_q, pc.weights):
    print(f"order of {sp.sstr(z.subs(car.parameter_values))}: {order(z.subs(car.parameter_values))} (weight {w})")
'''),
    md("""
The designer replaced $\\theta$ by $\\theta - \\sqrt3\\,x/(3l)$ and $y$ by $y - \\sqrt3\\,x^2/(6l)$ (the
linear adapted coordinates and Bellaïche's polynomial correction), and verified that their orders equal
the weights. The homogeneous approximation and the cost are written in $z$; the controller evaluates
$\\ell(z(q), v, u)$ in the car's own states:
"""),
    code('''
display(steered.approximation)
print("r =", steered.homogeneity.r)
display(Math(r"\\ell(z(q)) = " + sp.latex(steered.extension.stage_cost.in_states)))
'''),
    md("""
Without the correction the cost would contain $y^4$ and $\\theta^6$ around the steered pose, exponents
that belong to other weights; the homogeneity argument of Theorem 3.5 would no longer apply. For the
paper's three vehicles at the origin the model's coordinates happen to be privileged, which is why the
paper could write its costs directly in $x$.
"""),
]

NOTEBOOKS = {
    "01_differential_drive.ipynb": DIFFDRIVE,
    "02_car.ipynb": CAR,
    "03_boat.ipynb": BOAT,
    "04_new_vehicle.ipynb": NEW_VEHICLE,
    "05_coordinates.ipynb": COORDINATES,
}


#: The notebook metadata written; JupyterLab writes the same kernelspec when it saves (and
#: more language_info, which :func:`strip` removes again).
KERNELSPEC = {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}

#: Metadata that running or viewing a notebook adds (JupyterLab, nbclient, ipywidgets).
RUN_METADATA = ("widgets", "signature")
RUN_CELL_METADATA = ("execution", "ExecuteTime", "collapsed", "scrolled", "jupyter", "trusted")


def build(folder: Path = HERE) -> list[Path]:
    """Write the notebooks into ``folder`` (without outputs); return their paths."""
    import nbformat
    from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

    new = {"markdown": new_markdown_cell, "code": new_code_cell}
    written = []
    for name, cells in NOTEBOOKS.items():
        nb = new_notebook(cells=[new[kind](text) for kind, text in cells])
        for i, cell in enumerate(nb.cells):  # stable ids: rebuilding changes nothing
            cell["id"] = f"{name[:2]}-{i:02d}"
        nb.metadata["kernelspec"] = dict(KERNELSPEC)
        nb.metadata["language_info"] = {"name": "python"}
        path = folder / name
        nbformat.write(nb, path)
        written.append(path)
    return written


def strip(text: str) -> str:
    """A notebook's JSON text without outputs, execution counts and the metadata a run adds.

    Formatted as nbformat writes notebooks, so that a notebook that was only run (and saved
    by JupyterLab's autosave) strips to exactly what :func:`build` writes.  Needs only the
    standard library: it is the clean filter of git (``.gitattributes``).
    """
    nb = json.loads(text)
    for cell in nb.get("cells", []):
        if cell.get("cell_type") == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
        for key in RUN_CELL_METADATA:
            cell.get("metadata", {}).pop(key, None)
    metadata = nb.get("metadata", {})
    for key in RUN_METADATA:
        metadata.pop(key, None)
    if isinstance(metadata.get("language_info"), dict):
        metadata["language_info"] = {"name": metadata["language_info"].get("name", "python")}
    return json.dumps(nb, sort_keys=True, indent=1, ensure_ascii=False, separators=(",", ": ")) + "\n"


def time_notebooks(names: list[str], full: bool = False) -> None:
    """Run All with nbclient, as the tests do, and print the wall time of each notebook."""
    import os
    import tempfile
    import time

    import nbclient
    import nbformat

    os.environ["DESIGNER_NOTEBOOK_QUICK"] = "0" if full else "1"
    os.environ.setdefault("MPLBACKEND", "Agg")
    for name in names or list(NOTEBOOKS):
        nb = nbformat.read(HERE / name, as_version=4)
        with tempfile.TemporaryDirectory() as folder:
            client = nbclient.NotebookClient(nb, timeout=None, kernel_name="python3",
                                             resources={"metadata": {"path": folder}})
            start = time.perf_counter()
            client.execute()
            seconds = time.perf_counter() - start
        print(f"{name}: Run All {seconds:.0f} s ({'full' if full else 'quick'}; "
              f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)", flush=True)


def main(argv: list[str]) -> int:
    if argv[:1] == ["--strip"]:
        if len(argv) > 1:  # a file (git's textconv for diffs)
            text = Path(argv[1]).read_text(encoding="utf-8")
        else:  # standard input (git's clean filter)
            text = sys.stdin.buffer.read().decode("utf-8")
        sys.stdout.buffer.write(strip(text).encode("utf-8"))
        return 0
    if argv[:1] == ["--time"]:
        rest = argv[1:]
        time_notebooks([a for a in rest if a != "--full"], full="--full" in rest)
        return 0
    if argv:
        print(__doc__, file=sys.stderr)
        return 2
    for path in build():
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
