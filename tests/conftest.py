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
