"""``designer analyze MODEL [--json] [--rho R] [--eta E] [--no-certificate]``: the symbolic design of one model."""

from __future__ import annotations

import argparse
import json
import sys

from ..errors import SettingsError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "analyze",
        help="brackets, privileged coordinates, homogeneous approximation, residual, stage cost",
        description="Run the symbolic design (theory sections 2-9) for MODEL, a library name "
        "(see `designer models`) or a TOML file.",
    )
    p.add_argument("model", metavar="MODEL", help="library name or path to a .toml model file")
    p.add_argument("--json", action="store_true", help="print one JSON object (schema: docs/json-schema.md)")
    p.add_argument("--tau", default="0", help="degree of homogeneity (Remark 3.2), default 0")
    p.add_argument("--d", default=None, help="degree d of the stage cost (default 2 lcm(r, s))")
    p.add_argument("--d-rule", choices=("lcm", "prod"), default="lcm", help="rule for d when not given")
    p.add_argument("--setpoint", default=None, help="override the setpoint, e.g. 'phi=pi/6,theta=0'")
    p.add_argument("--no-progress", action="store_true", help="do not show the progress bar")
    p.add_argument(
        "--rho", default=None, help="radius of the box |z|, |v| <= rho of the residual certificate (default: chosen)"
    )
    p.add_argument("--eta", default=None, help="exponent eta of the residual bound (4) (default: the largest possible)")
    p.add_argument(
        "--no-certificate", action="store_true", help="skip the certified constants rho, M, eta of the residual bound (4)"
    )
    p.set_defaults(func=run)


def parse_assignments(text: str | None, what: str) -> dict[str, str]:
    """``"a=1,b=pi/6"`` -> ``{"a": "1", "b": "pi/6"}``."""
    if not text:
        return {}
    out = {}
    for part in text.split(","):
        if "=" not in part:
            raise SettingsError(f"{what}: expected NAME=VALUE pairs separated by commas, got {part!r}.")
        k, v = part.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def load_analysis(args: argparse.Namespace):
    from ..analysis import AnalysisSettings, analyze
    from ..model._loading import load_model
    from ..model._parsing import parse_number
    from ..progress import stage_progress

    model = load_model(args.model)
    sp_over = parse_assignments(getattr(args, "setpoint", None), "--setpoint")
    if sp_over:
        model = model.with_setpoint({k: parse_number(v, where=f"--setpoint {k}") for k, v in sp_over.items()})
    settings = AnalysisSettings(
        tau=parse_number(args.tau, where="--tau"),
        d=None if args.d is None else parse_number(args.d, where="--d"),
        d_rule=args.d_rule,
    )
    if model.kind == "drift":
        from ..drift import DRIFT_STAGES as stages
    else:
        from ..progress import STAGES as stages
    with stage_progress(disable=getattr(args, "no_progress", False) or args.json, stages=stages) as step:
        return analyze(model, settings, progress=step)


def run(args: argparse.Namespace) -> int:
    from ..products.report import format_report

    if args.no_certificate and (args.rho is not None or args.eta is not None):
        raise SettingsError("--rho and --eta set the residual certificate; drop them or drop --no-certificate.")
    analysis = load_analysis(args)
    certificate = None
    if not args.no_certificate:
        from ..certificate import analysis_certificate

        certificate = analysis_certificate(analysis, rho=args.rho, eta=args.eta)
    doc = analysis.to_dict(certificate)
    if args.json:
        json.dump(doc, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_report(doc))
    return 0
