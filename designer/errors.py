"""One exception hierarchy for everything a user can get wrong.

Each class also subclasses the matching built-in so that callers who catch
``ValueError`` keep working.  The CLI turns any :class:`DesignerError` into one
line on stderr and exit code 2.

Besides its message, every error may say *where* the mistake is: ``field`` (which
model-file field, form field or setting) and ``entry`` (which entry inside it).  The
widget and the CLI read these attributes, never the message, so that a message can
be reworded without breaking the red mark beside a form field.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "DesignerError",
    "ModelError",
    "ParseError",
    "DomainError",
    "NotBracketGenerating",
    "VerificationError",
    "FieldError",
    "LatexNotFound",
    "LatexError",
    "SettingsError",
    "NoHomogeneityFound",
]


class DesignerError(Exception):
    """Base class: a problem the user can fix, with a message saying how.

    Parameters
    ----------
    *args:
        The message, as for any exception; ``str(exc)`` is the message.
    field:
        Which field is wrong: a model-file field (``"name"``, ``"states"``, ``"inputs"``,
        ``"parameters"``, ``"G"``, ``"f"``, ``"setpoint"``, ``"bounds"``, ``"actuation_D"``,
        ``"actuation_inputs"``, ``"mechanics_M"``, ..., or a section such as
        ``"actuation"``), a field of the form in :mod:`designer.widgets` (``"input_bounds"``,
        ``"start"``, ``"dt"``, ...) or a setting; ``None`` if no single field is at fault.
    entry:
        Which entry inside ``field``: a name (``"phi"``, ``"l"``) or a position
        (``"row 2, column 1"`` of a matrix, ``"entry 3"`` of a vector, ``"row 2"``); ``None``
        if unknown or the whole field.
    """

    # class defaults too, for a subclass whose __init__ does not pass them on
    field: str | None = None
    entry: str | None = None

    def __init__(self, *args: object, field: str | None = None, entry: str | None = None) -> None:
        super().__init__(*args)
        self.field = field
        self.entry = entry


class ModelError(DesignerError, ValueError):
    """The model description is inconsistent (shapes, duplicate names, ...)."""


class ParseError(ModelError):
    """An expression string uses something outside the whitelist."""


class DomainError(DesignerError, ArithmeticError):
    """The setpoint (or a start pose) lies outside the model's domain."""


class NotBracketGenerating(DesignerError, ValueError):
    """The Lie algebra rank condition fails at the setpoint."""


class VerificationError(DesignerError, RuntimeError):
    """A computed object failed its independent check (never silently ignored)."""


class FieldError(DesignerError, ValueError):
    """An entry of the form in :mod:`designer.widgets` could not be read; ``field`` names it.

    Called as ``FieldError(field, message)``: a form always knows which of its fields it
    was reading, so ``field`` is required here.
    """

    def __init__(self, field: str, message: str, *, entry: str | None = None) -> None:
        super().__init__(message, field=field, entry=entry)

    def __reduce__(self):
        # unpickling calls the class with ``args`` (the message only), which lacks the field
        return type(self), (self.field, str(self)), self.__dict__


class LatexNotFound(DesignerError, FileNotFoundError):
    """``pdflatex`` is not installed; the ``.tex`` was written nevertheless.

    Attributes
    ----------
    tex: the LaTeX source that was written (``None`` if raised before writing).
    """

    def __init__(self, message: str, tex: Path | None = None, *, field: str | None = None,
                 entry: str | None = None) -> None:
        super().__init__(message, field=field, entry=entry)
        self.tex = tex


class LatexError(DesignerError, RuntimeError):
    """``pdflatex`` failed on the generated document."""


class SettingsError(DesignerError, ValueError):
    """A numerical setting (horizon, dt, bounds, d, ...) is invalid."""


class NoHomogeneityFound(DesignerError, ValueError):
    """No homogeneity parameters within the search bounds give a usable approximation."""


class MissingActuation(ModelError):
    """A driftless model without ``[actuation]`` where the second-order extension (5) is needed.

    One message for every place that needs the extension; the example it gives has one
    entry per kinematic input, so that it works when pasted into the model file.
    """

    def __init__(self, model_name: str, m: int, needed_for: str = "the second-order extension (5)") -> None:
        ones = ", ".join('"1"' for _ in range(m))
        inputs = ", ".join(f'"u{j + 1}"' for j in range(m))
        super().__init__(
            f"model {model_name!r} has no [actuation] section, which {needed_for} needs; add one, e.g. "
            f"[actuation] D = [{ones}], inputs = [{inputs}] (unit gains), or let designer.design() use unit gains "
            "(Model.with_unit_actuation()).",
            field="actuation",
        )


class OutputError(DesignerError, OSError):
    """An output path (``--out``) cannot be used: it is a file where a folder is needed (or a
    folder where a file is), it cannot be written, or it holds files designer did not write
    (``--force`` overwrites them)."""


#: Stages that run under the time budget of the symbolic stages but are not symbolic themselves.
_NOT_SYMBOLIC = frozenset({"certificate"})


class BudgetExceeded(DesignerError, TimeoutError):
    """A stage ran longer than its time budget (:mod:`designer.symbolic._budget`): a symbolic
    stage, or the certificate of (4), which runs under the same budget.

    Attributes
    ----------
    stage: the stage that was running (``"Lie brackets"``, ``"privileged coordinates"``, ...,
        ``"certificate"``).
    budget: the budget it had, in seconds.
    step: the part of the stage that was running, if it has its own name (``"Taylor expansion"``).
    """

    def __init__(self, stage: str, budget: float, step: str | None = None, *, field: str | None = None,
                 entry: str | None = None) -> None:
        during = f" (in its {step})" if step and step != stage else ""
        more = (f"--budget SECONDS (or the environment variable DESIGNER_BUDGET, e.g. "
                f"DESIGNER_BUDGET={max(2 * budget, 600):g})")
        if stage in _NOT_SYMBOLIC:
            # the certificate bounds the residual numerically (interval arithmetic): the model's size
            # matters through the residual, and the certificate can be left out
            text = (f"the {stage} stage{during} ran past its time budget of {budget:g} s; bounding the residual of "
                    f"(4) takes long for this model (many or long residual components): give the stage more time "
                    f"with {more}, or leave the certificate out (designer analyze --no-certificate, or the setting "
                    "certify = false).")
        else:
            text = (f"the symbolic stage {stage!r}{during} ran past its time budget of {budget:g} s; the model is "
                    "probably too large for an exact analysis (long or deeply nested expressions, many states): "
                    f"simplify it, or give the stage more time with {more}.")
        super().__init__(text, field=field, entry=entry)
        self.stage = stage
        self.budget = budget
        self.step = step

    def __reduce__(self):
        # unpickling calls the class with ``args`` (the message only), which lacks stage and budget
        return type(self), (self.stage, self.budget, self.step), self.__dict__
