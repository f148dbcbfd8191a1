"""``designer controller MODEL --out FILE.py``: write a standalone controller module;
``--language c --out DIR``: the controller in C (CasADi code generation), a demo and a Makefile."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import add_controller_arguments, add_model_argument, make_design, parse_seconds
from ..errors import SettingsError

LANGUAGES = ("python", "c")
#: Seconds the generated Python module simulates when run (the C demo runs the design's closed loop).
PYTHON_DEMO_DURATION = 5.0


def add_parser(sub) -> None:
    p = sub.add_parser(
        "controller",
        help="write a standalone controller: a Python module (needs only casadi and numpy) or C sources",
        description="Design the MPC for MODEL and write it as a Python module defining class Controller "
        "with step(x) -> u (`python FILE.py` simulates a short closed loop from the design's start), or "
        "with --language c as C sources, a Makefile and a demo (`make -C DIR && DIR/mpc_demo` runs the "
        "design's closed loop without Python).",
    )
    add_model_argument(p)
    p.add_argument("--language", choices=LANGUAGES, default="python",
                   help="python (default): one module FILE.py; c: a folder DIR of C sources (docs/c-controller.md)")
    p.add_argument("--out", required=True, metavar="FILE.py|DIR",
                   help="the module to write (python), or the folder to write into (c)")
    p.add_argument("--force", action="store_true",
                   help="python: replace --out even if designer did not write that file; c: write into --out even "
                   "if it holds files designer did not write (files of the same names are replaced)")
    p.add_argument("--demo-duration", default=None,
                   help=f"seconds simulated by the demo (python: {PYTHON_DEMO_DURATION:g}; c: the design's closed-loop duration)")
    add_controller_arguments(p)
    p.add_argument("--start", default=None,
                   help="start of the demonstration run, absolute, e.g. 'x=-1.5,y=0.75'; unlisted states at the setpoint")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.language == "c":
        return _run_c(args)
    from ..products._files import OutputFile
    from ..products.codegen import write_controller_module

    out = Path(args.out)
    if not out.is_dir() and (out.suffix.lower() != ".py" or args.out.endswith(("/", "\\"))):  # a folder: OutputFile says
        # a trial's --out out/ctl3/ wrote a file named ctl3, which python cannot import
        stem = out / "controller.py" if args.out.endswith(("/", "\\")) or not out.suffix else out.with_suffix(".py")
        raise SettingsError(
            f"--out {args.out}: the Python controller is one module, FILE.py; give e.g. --out {stem} "
            "(or --language c for a folder of C sources)."
        )
    # a bad --out (a folder, a file designer did not write, a place that cannot be written) before any work
    target = OutputFile(args.out, force=args.force)
    duration = PYTHON_DEMO_DURATION if args.demo_duration is None else parse_seconds(args.demo_duration, "--demo-duration")
    d = make_design(args, certify=False)
    path = write_controller_module(d.controller, target, demo_duration=duration, **d.module_options())
    s = d.settings.controller
    print(f"wrote {path} (N = {s.horizon}, dt = {s.dt} s, {s.solver}); run it with: python {path}")
    for note in d.notes:
        print(f"note: {note}", file=sys.stderr)
    return 0


def _run_c(args: argparse.Namespace) -> int:
    from ..products._files import OutputFolder
    from ..products.c_controller import C_FILES, write_c_controller

    if Path(args.out).suffix.lower() in (".py", ".c", ".h"):
        raise SettingsError(
            f"--language c writes a folder of C sources, and --out {args.out} names a file; give a folder, "
            f"e.g. --out {Path(args.out).with_suffix('')}_c (or --language python for a module)."
        )
    if args.integrator not in (None, "rk4"):
        raise SettingsError(
            f"--language c needs the RK4 interval map; --integrator {args.integrator} calls a numerical "
            "integrator CasADi cannot generate as C. Use --integrator rk4."
        )
    demo = None if args.demo_duration is None else parse_seconds(args.demo_duration, "--demo-duration")
    # a bad --out (a file, a folder holding the user's files, a place that cannot be written) before any work
    folder = OutputFolder(args.out, force=args.force, writes=C_FILES)
    d = make_design(args, certify=False)
    duration = d.duration if demo is None else demo
    files = write_c_controller(d.controller, folder, start=dict(d.start), duration=duration)
    s = d.settings.controller
    linked = f", linked against {files.casadi_dir}" if files.casadi_dir is not None else ", plain C"
    print(f"wrote {len(files.files)} files into {folder.path} (N = {s.horizon}, dt = {s.dt} s, {files.solver}{linked})")
    if files.removed:
        print(f"removed {', '.join(files.removed)}: written there by an earlier generation, not used by this one")
    print(f"build and run: make -C {folder.path} && {folder.path / 'mpc_demo'}")
    for note in (*files.notes, *d.notes):
        print(f"note: {note}", file=sys.stderr)
    return 0
