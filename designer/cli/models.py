"""``designer models``: list the built-in model library, or show one model.

Examples
--------
.. code-block:: console

    $ designer models                 # names and descriptions
    $ designer models --json          # the same as JSON
    $ designer models car             # one model: states, inputs, G, parameters, ...
    $ designer models my_robot.toml   # a model file, checked and shown
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..model._loading import library_models, load_model
from ..model._model import Model

__all__ = ["add_parser", "model_summary", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``models`` sub-command.

    Parameters
    ----------
    subparsers:
        The object returned by :meth:`argparse.ArgumentParser.add_subparsers`.
    """
    parser = subparsers.add_parser(
        "models",
        help="list the model library, or check and show one model",
        description="Without MODEL, list the built-in model library; with MODEL (a library name or a "
        ".toml file), load it, which checks it, and show its contents.",
    )
    parser.add_argument("model", nargs="?", metavar="MODEL", help="a library name (e.g. car) or a .toml model file")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """List the library or show one model; return the exit code.

    Parameters
    ----------
    args:
        Parsed arguments with ``model`` (``None`` to list) and ``json``.

    Returns
    -------
    int
        0; a bad model raises a :class:`~designer.errors.DesignerError`, which the CLI
        reports on one line with exit code 2.
    """
    if args.model is None:
        models = library_models()
        if args.json:
            print(json.dumps([{"name": k, "description": v} for k, v in models.items()], indent=2))
        else:
            width = max(map(len, models), default=0)
            for name, description in models.items():
                print(f"{name:<{width}}  {description}")
        return 0
    summary = model_summary(load_model(args.model))
    print(json.dumps(summary, indent=2) if args.json else _format(summary))
    return 0


def model_summary(model: Model) -> dict[str, Any]:
    """A JSON-ready description of a model (expressions as strings).

    Parameters
    ----------
    model:
        The model to describe.

    Returns
    -------
    dict
        Keys ``name``, ``source``, ``description``, ``kind``, ``states``, ``inputs``,
        ``parameters``, ``setpoint``, ``G`` or ``f``, ``actuation``, ``bounds``, ``pose``
        (``position``, ``heading``, ``angles`` of the file's ``[pose]``, or ``None``).
    """
    summary: dict[str, Any] = {**model.header(), "source": model.source, "description": model.description}
    if model.G is not None:
        summary["G"] = [[str(e) for e in model.G.row(i)] for i in range(model.n)]
    else:
        summary["f"] = [str(e) for e in model.f]
    if model.actuation is not None:
        summary["actuation"] = {
            "D": [str(d) for d in model.actuation.D],
            "inputs": [u.name for u in model.actuation.inputs],
        }
    summary["bounds"] = {s.name: [str(i.start), str(i.end)] for s, i in model.state_bounds}
    pose = model.pose
    summary["pose"] = None if pose is None else {
        "position": list(pose.position) if pose.position else None,
        "heading": pose.heading,
        "angles": list(pose.angles),
    }
    return summary


def _format(summary: dict[str, Any]) -> str:
    """Plain-text rendering of :func:`model_summary`."""
    lines = [
        f"{summary['name']}  ({summary['source'] or 'no source'})",
        *(f"  {line}" for line in summary["description"].splitlines()),
        f"kind:        {summary['kind']}",
        f"states:      {', '.join(summary['states'])}",
        f"inputs:      {', '.join(summary['inputs'])}",
        f"parameters:  {_pairs(summary['parameters']) or 'none'}",
        f"setpoint:    {_pairs(summary['setpoint'])}",
    ]
    if "G" in summary:
        lines.append("G:")
        lines += _table(summary["states"], summary["G"])
    else:
        lines.append("f:")
        lines += [f"  {state}' = {entry}" for state, entry in zip(summary["states"], summary["f"])]
    if "actuation" in summary:
        act = summary["actuation"]
        lines.append(f"actuation:   vdot = diag({', '.join(act['D'])}) ({', '.join(act['inputs'])})")
    if summary["bounds"]:
        lines.append("bounds:      " + ", ".join(f"{k} in [{lo}, {hi}]" for k, (lo, hi) in summary["bounds"].items()))
    lines.append("pose:        " + _pose(summary["pose"]))
    return "\n".join(lines)


def _pose(pose: dict[str, Any] | None) -> str:
    """The ``[pose]`` in words; without one the start and the accuracy fall back (docs/model-format.md)."""
    if pose is None:
        return "none declared (the start displaces the first state; no paper-style pose accuracy)"
    parts = []
    if pose["position"]:
        parts.append(f"position ({', '.join(pose['position'])})")
    if pose["heading"]:
        parts.append(f"heading {pose['heading']}")
    if pose["angles"]:
        parts.append(f"angles {', '.join(pose['angles'])}")
    return ", ".join(parts)


def _table(labels: list[str], rows: list[list[str]]) -> list[str]:
    """Rows of a matrix, labelled and with aligned columns."""
    widths = [max(len(row[j]) for row in rows) for j in range(len(rows[0]))] if rows else []
    label_width = max(map(len, labels), default=0)
    return [
        f"  {label:<{label_width}}  " + "  ".join(entry.ljust(w) for entry, w in zip(row, widths)).rstrip()
        for label, row in zip(labels, rows)
    ]


def _pairs(mapping: dict[str, str]) -> str:
    return ", ".join(f"{k} = {v}" for k, v in mapping.items())

