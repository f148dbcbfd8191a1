"""``designer proof MODEL --out DIR [--pdf]``: the proof sketch as LaTeX (and PDF)."""

from __future__ import annotations

import argparse
import sys

from ..errors import LatexNotFound
from ._common import (
    add_analysis_arguments,
    add_controller_arguments,
    add_force_argument,
    add_model_argument,
    make_design,
)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "proof",
        help="write the proof sketch (LaTeX, optionally PDF) with certified residual constants",
        description="Design MODEL (a library name, see `designer models`, or a TOML file), certify the "
        "constants rho, M, eta of the residual bound (4) and write the proof sketch DIR/proof-<model>.tex "
        "with the controller's settings; with --pdf also compile it with pdflatex.",
    )
    add_model_argument(p)
    p.add_argument("--out", required=True, metavar="DIR", help="directory for the .tex (and .pdf)")
    add_force_argument(p)
    p.add_argument("--pdf", action="store_true", help="compile with pdflatex (needs TeX Live)")
    add_analysis_arguments(p)
    add_controller_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..certificate import format_constant
    from ..products._files import OutputFolder
    from ..products.proof import write_proof

    # a bad --out is refused before any work
    out = OutputFolder(args.out, force=args.force, writes=("proof-*.tex", "proof-*.pdf", "proof-*.log"))
    d = make_design(args, certify=True)
    cert = d.certificate
    print(f"residual bound (4): rho = {cert.rho}, eta = {cert.eta}, M = {format_constant(cert.M)}")
    try:
        files = write_proof(d.analysis, out, pdf=args.pdf, certificate=cert, controller=d.controller)
    except LatexNotFound as exc:
        # the .tex is there; say so, then how to get the PDF (exit code 2 as for any DesignerError)
        print(f"wrote {exc.tex}")
        print(f"designer: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {files.tex}")
    if files.pdf is not None:
        print(f"wrote {files.pdf}")
    for warning in files.warnings:
        print(f"pdflatex: {warning}")
    return 0
