"""Shared fixtures."""

from __future__ import annotations

import pytest
import sympy as sp

from designer.model._model import Actuation, Model


@pytest.fixture(scope="session")
def diffdrive_model() -> Model:
    """The paper's differential drive (8)/(9) built directly, independent of the library file."""
    X, Y, th, v1, v2, u1, u2, m, J = sp.symbols("x y theta v1 v2 u1 u2 m J")
    return Model(
        name="diffdrive",
        states=(X, Y, th),
        inputs=(v1, v2),
        parameters=((m, 2), (J, 1)),
        G=sp.Matrix([[sp.cos(th), 0], [sp.sin(th), 0], [0, 1]]),
        actuation=Actuation(D=(1 / m, 1 / J), inputs=(u1, u2)),
    )


@pytest.fixture()
def sine_tail_residual():
    """``R = v (sin z - z + z^3/6 - z^5/120 + z^7/5040)``, order 10: ``|R| / a^10`` tends to
    its supremum ``1/9!`` as ``a -> 0``, where floats cancel to noise (a residual with a known
    supremum for the certificate's tests)."""
    from types import SimpleNamespace

    z, v = sp.symbols("z v")
    tail = sp.sin(z) - z + z**3 / 6 - z**5 / 120 + z**7 / 5040
    return SimpleNamespace(states=(z,), inputs=(v,), components=(v * tail,), orders=(10,), r=(1,), s=(1,),
                           tau=0, eta=9)
