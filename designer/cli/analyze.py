"""``designer analyze MODEL [--json]``: the symbolic design of one model, through the one design path."""

from __future__ import annotations

import argparse
import json
import sys

from ..errors import SettingsError
from ._common import (
    add_analysis_arguments,
    add_closed_loop_arguments,
    add_controller_arguments,
    add_model_argument,
    make_design,
)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "analyze",
        help="brackets, privileged coordinates, homogeneous approximation, residual, stage cost",
        description="Run the symbolic design (theory sections 2-9) for MODEL, a library name "
        "(see `designer models`) or a TOML file, with the settings its file states.",
    )
    add_model_argument(p)
    p.add_argument("--json", action="store_true", help="print one JSON object (schema: docs/json-schema.md)")
    add_analysis_arguments(p)
    p.add_argument(
        "--no-certificate", action="store_true", help="skip the certified constants rho, M, eta of the residual bound (4)"
    )
    # the settings a design would use are part of the report: the same options as `design`
    add_controller_arguments(p)
    add_closed_loop_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.no_certificate and (args.rho is not None or args.eta is not None):
        raise SettingsError("--rho and --eta set the residual certificate; drop them or drop --no-certificate.")
    d = make_design(args, certify=not args.no_certificate, quiet=args.json)
    if args.json:
        json.dump(d.to_dict(), sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
    else:
        print(d.report())
    return 0
