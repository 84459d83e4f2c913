"""The `sphjax` command: one parser above both packages.

`sphjax run | ensemble | plot` come from the solver (sphjax/cli.py) and `sphjax calibrate` from
the calibration package built on it (calibrate/cli.py). This module sits above both, so the
solver never imports the package that depends on it (sphjax -> calibrate would be a cycle).
Bad input (argparse's errors, CaseError, FitError) ends with one line `error: ...` and exit
code 2; a fit whose rollout went unstable (FitUnstable) with exit code 3, as a run.
"""
from __future__ import annotations

import sys

import calibrate.cli
import sphjax.cli
from sphjax import __version__, compile_cache
from sphjax.case import CaseError
from sphjax.cli import Parser  # argparse's errors in one line


def parser() -> Parser:
    p = Parser(prog="sphjax", description="Differentiable 2D SPH for dam breaks")
    p.add_argument("--version", action="version", version=__version__)
    sub = p.add_subparsers(dest="command", required=True)
    sphjax.cli.add_parsers(sub)
    calibrate.cli.add_parser(sub)
    p.commands = sub.choices  # name -> its parser, for `parse`
    return p


def parse(argv=None):
    """The arguments, or a one-line error. An argument no subcommand knows is argparse's top
    parser's error, which would point at `sphjax --help`: the subcommand's parser says it."""
    p = parser()
    args, unknown = p.parse_known_args(argv)
    if unknown:
        p.commands[args.command].error(f"unrecognized arguments: {' '.join(unknown)}")
    return args


def main(argv=None) -> int:
    args = parse(argv)
    compile_cache.enable()  # sets JAX's config only: starts nothing (see --coordinator below)
    try:
        return args.func(args)
    except Exception as e:
        # imported only now: it imports jax_md, which starts JAX's backend, and
        # `sphjax ensemble --coordinator ...` must call jax.distributed.initialize before that
        from calibrate.evaluate import FitUnstable
        from calibrate.fit import FitError

        if not isinstance(e, (CaseError, FitError)):
            raise
        print(f"error: {e}", file=sys.stderr)
        return 3 if isinstance(e, FitUnstable) else 2  # 3: as a run that goes unstable


if __name__ == "__main__":
    sys.exit(main())
