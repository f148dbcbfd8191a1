"""Command-line entry point ``designer``.

Each sub-command lives in ``designer/cli/<name>.py`` with two functions,
``add_parser(subparsers)`` and ``run(args) -> int``.  A :class:`DesignerError`
raised anywhere becomes one clear line on stderr and exit code 2: a user mistake
never produces a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ..errors import DesignerError

COMMANDS = ("models", "analyze", "design", "simulate", "horizon", "controller", "paper", "proof")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="designer",
        description="From a kinematic model to a provably stabilizing MPC (Ebel, Rosenfelder, Eberhard 2023).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"designer.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"designer.cli.{name}":
                continue  # command not built yet
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except DesignerError as exc:
        print(f"designer: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("designer: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `designer models | head`
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
