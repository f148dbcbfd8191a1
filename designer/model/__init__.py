"""Model entry: the :class:`Model` of a vehicle (3) or a system with drift, the whitelist
parser for model strings, and the built-in model library.

>>> from designer.model import load_model
>>> load_model("diffdrive").n
3
"""

from ._loading import library_models, load_model, model_from_strings, model_from_sympy, model_from_toml
from ._model import Actuation, Model
from ._parsing import parse_expression, parse_number, parse_value

__all__ = [
    "Actuation",
    "Model",
    "library_models",
    "load_model",
    "model_from_strings",
    "model_from_sympy",
    "model_from_toml",
    "parse_expression",
    "parse_number",
    "parse_value",
]
