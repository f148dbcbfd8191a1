"""``designer proof MODEL --out DIR [--pdf] [--rho R] [--eta E]``: the proof sketch as LaTeX (and PDF)."""

from __future__ import annotations

import argparse
import sys


def add_parser(sub) -> None:
    p = sub.add_parser(
        "proof",
        help="write the proof sketch (LaTeX, optionally PDF) with certified residual constants",
        description="Run the analysis of MODEL (a library name, see `designer models`, or a TOML file), "
        "certify the constants rho, M, eta of the residual bound (4) and write the proof sketch "
        "DIR/proof-<model>.tex; with --pdf also compile it with pdflatex.",
    )
    p.add_argument("model", metavar="MODEL", help="library name or path to a .toml model file")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for the .tex (and .pdf)")
    p.add_argument("--pdf", action="store_true", help="compile with pdflatex (needs TeX Live)")
    p.add_argument("--rho", default=None, help="radius of the box |z|, |v| <= rho (default min(1, 3/4 of the admissible radius))")
    p.add_argument("--eta", default=None, help="exponent eta of (4) (default: the residual's, the largest possible)")
    p.add_argument(
        "--subdivisions", type=int, default=None, help="box pieces per residual component for the certificate"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..analysis import analyze
    from ..certificate import analysis_certificate, format_constant
    from ..model._loading import load_model
    from ..products.proof import LatexNotFound, write_proof

    model = load_model(args.model)
    analysis = analyze(model)
    options = {}
    if args.subdivisions is not None:
        options["subdivisions"] = args.subdivisions
    cert = analysis_certificate(analysis, rho=args.rho, eta=args.eta, **options)
    print(f"residual bound (4): rho = {cert.rho}, eta = {cert.eta}, M = {format_constant(cert.M)}")
    try:
        files = write_proof(analysis, args.out, pdf=args.pdf, certificate=cert)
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
