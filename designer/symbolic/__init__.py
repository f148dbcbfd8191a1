"""The symbolic stages of the design, theory note Sections 3 to 8.

``lie_algebra`` (brackets, growth vector, weights, adapted frame) ->
``privileged_coordinates`` (verified ``ord_p(z_j) = w_j``) -> ``homogeneous_approximation``
-> ``homogeneity_parameters`` and ``second_order_extension`` (Definition 2.1,
Proposition 3.1) -> ``residual`` (the exponent of (4)) -> ``stage_cost`` (7).  All of
them run on one jet engine (``_jets``): truncated Taylor polynomials at the setpoint.
"""

from .approximation import HomogeneousApproximation, homogeneous_approximation, is_homogeneous
from .homogeneity import HomogeneityParameters, homogeneity_parameters, second_order_extension
from .lie_algebra import LieAlgebra, lie_algebra
from .privileged import PrivilegedCoordinates, privileged_coordinates
from .residual import Residual, residual
from .stage_cost import StageCost, cost_degree, stage_cost

__all__ = [
    "HomogeneityParameters",
    "HomogeneousApproximation",
    "LieAlgebra",
    "PrivilegedCoordinates",
    "Residual",
    "StageCost",
    "cost_degree",
    "homogeneity_parameters",
    "homogeneous_approximation",
    "is_homogeneous",
    "lie_algebra",
    "privileged_coordinates",
    "residual",
    "second_order_extension",
    "stage_cost",
]
