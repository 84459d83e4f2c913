"""The `sphjax` command: one parser above both packages.

`sphjax run | ensemble | plot` come from the solver (sphjax/cli.py) and `sphjax calibrate` from
the calibration package built on it (calibrate/cli.py). This module sits above both, so the
solver never imports the package that depends on it (sphjax -> calibrate would be a cycle).
Bad input (CaseError, FitError) ends with one line `error: ...` and exit code 2.
"""
from __future__ import annotations

import argparse
import sys

import calibrate.cli
import sphjax.cli
from sphjax import __version__, compile_cache
from sphjax.case import CaseError


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sphjax", description="Differentiable 2D SPH for dam breaks")
    p.add_argument("--version", action="version", version=__version__)
    sub = p.add_subparsers(dest="cmd", required=True)
    sphjax.cli.add_parsers(sub)
    calibrate.cli.add_parser(sub)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    compile_cache.enable()  # sets JAX's config only: starts nothing (see --coordinator below)
    try:
        return args.func(args)
    except Exception as e:
        # imported only now: it imports jax_md, which starts JAX's backend, and
        # `sphjax ensemble --coordinator ...` must call jax.distributed.initialize before that
        from calibrate.fit import FitError

        if not isinstance(e, (CaseError, FitError)):
            raise
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
