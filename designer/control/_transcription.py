"""One sampling interval of (6): the RK4 step shared by the controller and the plant, the
interval map ``F(x, u) -> (x_next, cost)`` and its compiled form."""

from __future__ import annotations

import casadi as ca

from ..errors import SettingsError

__all__ = ["compiled", "interval_map", "rk4"]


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


def compiled(F: ca.Function) -> ca.Function:
    """``F`` (an SX function) compiled to C by CasADi's JIT, its derivatives compiled too.

    The C sources and libraries are written to the temporary folder and removed by
    CasADi (``jit_cleanup``).
    """
    import shutil
    import tempfile

    if shutil.which("gcc") is None:
        raise SettingsError(
            "jit=True compiles the interval map with gcc, which is not on PATH; install it "
            "(e.g. apt-get install gcc) or use jit=False."
        )
    folder = tempfile.gettempdir()
    jit = {"jit": True, "compiler": "shell", "jit_cleanup": True,
           "jit_options": {"flags": ["-O2"], "directory": folder + "/", "cleanup": True, "verbose": False}}
    x, u = ca.SX.sym("x", F.size1_in(0)), ca.SX.sym("u", F.size1_in(1))
    return ca.Function(f"{F.name()}_jit", [x, u], F(x, u), F.name_in(), F.name_out(), {**jit, "der_options": jit})
