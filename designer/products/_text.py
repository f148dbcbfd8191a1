"""Long powers of ten as a reader counts them: the cost weights of a deep system are ``10**36``
and more, which sympy prints as 37 digits (the same expression either way)."""

from __future__ import annotations

import re

__all__ = ["latex_powers_of_ten", "powers_of_ten"]

# a power of ten of 7 digits or more, as sympy prints it (1000000000000 in 1000000000000*z1**12)
_POWER_OF_TEN = re.compile(r"(?<![\d.eE{_])10{6,}(?![\d.])")


def powers_of_ten(text: str) -> str:
    """``text`` with every long power of ten written ``10**k``.

    >>> powers_of_ten("1000000000000*z1**12 + 2.1000000 + 10")
    '10**12*z1**12 + 2.1000000 + 10'
    """
    return _POWER_OF_TEN.sub(lambda m: f"10**{len(m.group()) - 1}", text)


def latex_powers_of_ten(tex: str) -> str:
    r"""LaTeX ``tex`` with every long power of ten written ``10^{k}``.

    >>> latex_powers_of_ten(r"1000000000000 z_{1}^{12} + x_{1000000}")
    '10^{12} z_{1}^{12} + x_{1000000}'
    """
    return _POWER_OF_TEN.sub(lambda m: f"10^{{{len(m.group()) - 1}}}", tex)
