"""The `sphjax` command: one parser above both packages.

`sphjax run | ensemble | plot` come from the solver (sphjax/cli.py) and `sphjax calibrate` from
the calibration package built on it (calibrate/cli.py). This module sits above both, so the
solver never imports the package that depends on it (sphjax -> calibrate would be a cycle).
Bad input (argparse's errors, CaseError, FitError) ends with one line `error: ...` and exit
code 2.
"""
from __future__ import annotations

import argparse
import sys

import calibrate.cli
import sphjax.cli
from sphjax import __version__, compile_cache
from sphjax.case import CaseError


class Parser(argparse.ArgumentParser):
    """argparse's errors as the rest of the command's: one line `error: ...` and exit code 2,
    not its usage (2-10 lines that bury the message). The subcommands' parsers are made by
    add_parser with this class too (argparse passes the parent's class on)."""

    def error(self, message):
        self.exit(2, f"error: {message}; see {self.prog} --help\n")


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
        from calibrate.fit import FitError

        if not isinstance(e, (CaseError, FitError)):
            raise
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
