"""Certificates of the residual bound (4): time, certified M, sampled supremum (run by hand).

``python benchmarks/certificate.py [--only NAME] [--subdivisions N] [--points N]``

Prints, per model (the library's models with a nonzero residual, the cars with 4 and 5
trailers and the generic 12-state system of ``benchmarks/models/``, and the 3-trailer system
at its degree-8 point of ``benchmarks/symbolic.py``), the wall time of ``analyze`` and of the
certificate (``designer.certificate.analysis_certificate``), the certified ``M``, the sampled
supremum of ``|R_i(Lambda_a z, Delta_a v)| / a^(r_i + tau + eta)`` (``sample_violations``:
random points of the box at a grid of ``a``, then a local search from the largest), the
largest value the certificate attained (confirmed in ball arithmetic, so also a lower bound of
the supremum), the ratio of ``M`` to the larger of the two, and why refinement stopped
(``ResidualCertificate.stopped``).  The targets (docs/benchmarks.md, "Residual certificates"):
ratio <= 1.5 for every library model; the car with 5 trailers analysed and certified in under
30 s, the degree-8 trailers in under 20 s, the generic system in under 60 s.  A sampled value
above ``M`` would be a failure of the certificate and is marked ``VIOLATED``.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from designer import analyze, library_models, load_model  # noqa: E402
from designer.certificate import analysis_certificate, sample_violations  # noqa: E402

EXTRA = ("car-trailer-4.toml", "car-trailer-5.toml", "generic-12x3.toml")


def cases(only: str | None):
    from symbolic import unicycle_with_trailers

    names = list(library_models()) + [str(HERE / "models" / f) for f in EXTRA]
    for name in names:
        label = Path(name).stem if name.endswith(".toml") else name
        if only is None or only in label:
            yield label, lambda name=name: load_model(name)
    if only is None or only in "perpendicular-3":
        yield "perpendicular-3", lambda: unicycle_with_trailers(3)


def _why(stopped: str) -> str:
    for key, short in (("diminishing", "diminishing returns"), ("CPU", "CPU time"), ("whole budget", "pieces spent"),
                       ("within 1.25", "within 1.25")):
        if key in stopped:
            return short
    return "converged" if not stopped else stopped[:30]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", default=None, help="models whose name contains this")
    ap.add_argument("--subdivisions", type=int, default=None, help="the certificate's budget of pieces")
    ap.add_argument("--points", type=int, default=10**5, help="sampled points of the box")
    args = ap.parse_args()
    options = {} if args.subdivisions is None else {"subdivisions": args.subdivisions}
    print(f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print(f"{'model':22s} {'analyze/s':>9s} {'cert/s':>7s} {'M':>9s} {'sampled':>9s} {'attained':>9s} {'ratio':>6s}  stopped")
    ok = True
    for label, make in cases(args.only):
        start = time.perf_counter()
        a = analyze(make())
        t_analysis = time.perf_counter() - start
        cert = analysis_certificate(a, progress=False, **options)
        report = sample_violations(a.residual, cert, n_points=args.points)
        sup = max((m for m in report.max_ratio if m is not None), default=0.0)
        if cert.M == 0:
            print(f"{label:22s} {t_analysis:9.2f} {cert.seconds:7.2f} {'0':>9s} {'0':>9s} {'-':>6s}  (zero residual)")
            continue
        attained = max((x for x in cert.lower if x is not None), default=0.0)
        best = max(sup, attained)
        ratio = cert.M / best if best > 0 else float("inf")
        flag = "" if report.ok else "  VIOLATED"
        ok = ok and report.ok
        print(f"{label:22s} {t_analysis:9.2f} {cert.seconds:7.2f} {cert.M:9.4g} {sup:9.4g} {attained:9.4g} {ratio:6.3f}  "
              f"{_why(cert.stopped)}{flag}", flush=True)
    return 0 if ok else 3


if __name__ == "__main__":
    raise SystemExit(main())
