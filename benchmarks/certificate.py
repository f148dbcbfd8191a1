"""Certificates of the residual bound (4): time, certified M, sampled supremum (run by hand).

``python benchmarks/certificate.py [--only NAME] [--subdivisions N] [--points N]``

Prints, per model (the library's models with a nonzero residual, and the cars with 4 and 5
trailers of ``benchmarks/models/``), the wall time of ``analyze`` and of the certificate
(``designer.certificate.analysis_certificate``), the certified ``M``, the sampled supremum
of ``|R_i(Lambda_a z, Delta_a v)| / a^(r_i + tau + eta)`` (``sample_violations``: random
points of the box at a grid of ``a``, then a local search from the largest) and their ratio.
The targets (docs/benchmarks.md, "Residual certificates"): ratio <= 1.5 for every library
model; the car with 3 trailers certified in a few seconds; the car with 5 trailers analysed
and certified in under 30 s.  A sampled value above ``M`` would be a failure of the
certificate and is marked ``VIOLATED``.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from designer import analyze, library_models, load_model  # noqa: E402
from designer.certificate import analysis_certificate, sample_violations  # noqa: E402

EXTRA = ("car-trailer-4.toml", "car-trailer-5.toml")


def cases(only: str | None):
    names = list(library_models()) + [str(HERE / "models" / f) for f in EXTRA]
    for name in names:
        label = Path(name).stem if name.endswith(".toml") else name
        if only is None or only in label:
            yield label, name


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", default=None, help="models whose name contains this")
    ap.add_argument("--subdivisions", type=int, default=None, help="the certificate's budget of pieces")
    ap.add_argument("--points", type=int, default=10**5, help="sampled points of the box")
    args = ap.parse_args()
    options = {} if args.subdivisions is None else {"subdivisions": args.subdivisions}
    print(f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print(f"{'model':22s} {'analyze/s':>9s} {'cert/s':>7s} {'M':>9s} {'sampled':>9s} {'ratio':>6s}")
    ok = True
    for label, name in cases(args.only):
        start = time.perf_counter()
        a = analyze(load_model(name))
        t_analysis = time.perf_counter() - start
        cert = analysis_certificate(a, progress=False, **options)
        report = sample_violations(a.residual, cert, n_points=args.points)
        sup = max((m for m in report.max_ratio if m is not None), default=0.0)
        if cert.M == 0:
            print(f"{label:22s} {t_analysis:9.2f} {cert.seconds:7.2f} {'0':>9s} {'0':>9s} {'-':>6s}  (zero residual)")
            continue
        ratio = cert.M / sup if sup > 0 else float("inf")
        flag = "" if report.ok else "  VIOLATED"
        ok = ok and report.ok
        print(f"{label:22s} {t_analysis:9.2f} {cert.seconds:7.2f} {cert.M:9.4g} {sup:9.4g} {ratio:6.3f}{flag}", flush=True)
    return 0 if ok else 3


if __name__ == "__main__":
    raise SystemExit(main())
