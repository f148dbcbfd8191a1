"""One sampling interval of (6): the RK4 step shared by the controller and the plant, the
interval map ``F(x, u) -> (x_next, cost)`` and its compiled form."""

from __future__ import annotations

import contextlib

import casadi as ca

from ..errors import SettingsError

__all__ = ["compiled", "compiled_library", "interval_map", "interval_map_of", "rk4"]


def rk4(f, x, u, h: float, steps: int):
    """``steps`` classical Runge-Kutta steps of length ``h`` of ``xdot = f(x, u)`` from ``x``.

    ``f`` may return the state derivative stacked on further quadratures (the stage cost):
    the state is the first ``len(x)`` entries, and the sum of the increments of the rest is
    returned as well, so that dynamics and cost share one integrator.
    """
    n = x.shape[0]
    q = 0
    for _ in range(steps):
        k1 = f(x, u)
        k2 = f(x + h / 2 * k1[:n], u)
        k3 = f(x + h / 2 * k2[:n], u)
        k4 = f(x + h * k3[:n], u)
        inc = h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x = x + inc[:n]
        if inc.shape[0] > n:
            q = q + inc[n:]
    return x, q


def interval_map(
    f_aug: ca.Function, n: int, m: int, dt: float, integrator: str, steps: int, name: str = "F"
) -> ca.Function:
    """``F(x, u) -> (x_next, cost)`` over one interval for ``f_aug(x, u) = [f; l]``.

    Shared by the controller and the simulator (which uses it with CVODES).
    """
    if integrator == "rk4":
        x = ca.SX.sym("x", n)
        u = ca.SX.sym("u", m)
        xf, qf = rk4(f_aug, x, u, dt / steps, steps)
        return ca.Function(name, [x, u], [xf, qf], ["x", "u"], ["xf", "qf"])
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", m)
    rhs = f_aug(x, u)
    dae = {"x": x, "p": u, "ode": rhs[:n], "quad": rhs[n]}
    if integrator == "cvodes":
        opts = {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 100000, "quad_err_con": True}
    else:
        opts = {"number_of_finite_elements": steps, "interpolation_order": 3, "collocation_scheme": "legendre"}
    I = ca.integrator(f"{name}_int", integrator, dae, 0.0, dt, opts)
    xs = ca.MX.sym("x", n)
    us = ca.MX.sym("u", m)
    res = I(x0=xs, p=us)
    return ca.Function(name, [xs, us], [res["xf"], res["qf"]], ["x", "u"], ["xf", "qf"])


def interval_map_of(f: ca.Function, l: ca.Function, settings) -> ca.Function:
    """``F(x, u) -> (x_next, cost)`` of ``xdot = f(x, u)`` and the stage cost ``l`` over one
    interval, with the integrator, steps and cost rule of ``settings`` (``ControllerSettings``)."""
    n, m = f.size1_in(0), f.size1_in(1)
    x, u = ca.SX.sym("x", n), ca.SX.sym("u", m)
    f_aug = ca.Function("f_aug", [x, u], [ca.vertcat(f(x, u), l(x, u))])
    F = interval_map(f_aug, n, m, settings.dt, settings.integrator, settings.steps)
    if settings.cost_rule == "integrated":
        return F
    sym = ca.SX if settings.integrator == "rk4" else ca.MX
    xs, us = sym.sym("x", n), sym.sym("u", m)
    xf = F(xs, us)[0]
    at = xs if settings.cost_rule == "sampled" else xf
    return ca.Function("F", [xs, us], [xf, settings.dt * l(at, us)], ["x", "u"], ["xf", "qf"])


def has_compiler() -> bool:
    """Whether ``gcc``, which :func:`compiled` runs, is on ``PATH``."""
    import shutil

    return shutil.which("gcc") is not None


def compiled(F: ca.Function) -> ca.Function:
    """``F`` (an SX function) compiled to C, with the derivatives the NLP (6) asks for.

    The C code of ``F`` and of its derivatives (:func:`_derivatives`, named as CasADi looks
    them up in a library) is written to a temporary folder, compiled there by ``gcc`` in a
    child process and loaded with ``casadi.external``; the folder is removed once the
    library is loaded.

    The compiler runs under Python's control, not CasADi's: CasADi's own JIT runs it with
    ``system()``, which ignores SIGINT in this process for as long as the compiler runs, so a
    Ctrl-C sent to the process (a kernel's interrupt, ``kill -INT``) would be lost. Here it
    raises ``KeyboardInterrupt`` at once and the compiler is stopped.

    Raises
    ------
    SettingsError
        If ``gcc`` is not on ``PATH``, or the compile fails (``jit=False`` avoids both).
    KeyboardInterrupt
        On Ctrl-C during the compile (the compiler is stopped, nothing is left behind).
    """
    x, u = ca.SX.sym("x", F.size1_in(0)), ca.SX.sym("u", F.size1_in(1))
    name = f"{F.name()}_jit"
    G = ca.Function(name, [x, u], F(x, u), F.name_in(), F.name_out())
    return compiled_library([G, *_derivatives(G)], name)[0]


def compiled_library(functions: list[ca.Function], name: str, optimization: str = "-O2") -> list[ca.Function]:
    """``functions`` written to one C file, compiled by ``gcc`` in a child process and loaded
    with ``casadi.external`` (one external per function, by its name).

    The folder of the sources is removed once the library is loaded (it stays mapped).

    Raises
    ------
    SettingsError
        If ``gcc`` is not on ``PATH``, or the compile fails (``jit=False`` avoids both).
    KeyboardInterrupt
        On Ctrl-C during the compile (the compiler is stopped, nothing is left behind).
    """
    import shutil
    import tempfile
    from pathlib import Path

    gcc = shutil.which("gcc")
    if gcc is None:
        raise SettingsError(
            "jit=True compiles the interval map with gcc, which is not on PATH; install it "
            "(e.g. apt-get install gcc) or use jit=False.",
            field="jit",
        )
    with tempfile.TemporaryDirectory(prefix="designer-jit-") as folder:
        generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for function in functions:
            generator.add(function)
        generator.generate(str(Path(folder)) + "/")
        library = Path(folder) / f"{name}.so"
        _compile([gcc, optimization, "-fPIC", "-shared", str(Path(folder) / f"{name}.c"), "-o", str(library), "-lm"])
        # loaded (dlopen) before the folder goes: the library stays mapped without its file
        return [ca.external(f.name(), str(library)) for f in functions]


def _derivatives(G: ca.Function) -> tuple[ca.Function, ...]:
    """The derivatives of ``G`` an NLP of calls (or a map) of ``G`` needs, under the names a
    library must give them: ``jac_G`` (the constraints' Jacobian), ``fwd1_G`` and ``adj1_G``
    (directional derivatives, the objective's gradient) and ``jac_adj1_G`` (the Hessian of the
    Lagrangian, as the Jacobian of the reverse derivative)."""
    adjoint = G.reverse(1)
    return G.jacobian(), G.forward(1), adjoint, adjoint.jacobian()


def _compile(command: list[str]) -> None:
    """Run the compiler; ``KeyboardInterrupt`` on Ctrl-C, ``SettingsError`` if it fails."""
    import os
    import signal
    import subprocess

    # its own process group: on an interrupt the driver and its cc1, as and ld stop together
    child = subprocess.Popen(
        command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )
    try:
        out, err = child.communicate()
    except BaseException:  # KeyboardInterrupt (or the time budget's alarm): stop it, then go on
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(child.pid, signal.SIGKILL)
        child.wait()
        raise
    if child.returncode != 0:
        lines = [line for line in (err or out).splitlines() if line.strip()]
        detail = lines[0].strip() if lines else f"exit code {child.returncode}"
        raise SettingsError(
            f"jit=True: the C compile of the interval map failed ({detail}); use jit=False (--no-jit).",
            field="jit",
        )
