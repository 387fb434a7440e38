"""``pt1300 validate``: the reference engines against Kane (the validation report's own options)."""

from __future__ import annotations

import argparse
import sys


def cmd_validate(args):
    from ..validation import report

    return report.main(args.validate_args)


def report_argv(argv):
    """Arguments after ``pt1300 validate``, for the report's own parser (else None).

    argparse's REMAINDER does not pass options such as ``--states`` through a subparser.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['validate']:
        return argv[1:]
    return None


def register(sub, common):
    """Add the subcommands of this module to ``sub`` (``common``: the shared options)."""
    va = sub.add_parser(
        'validate',
        help='compare Kane with MuJoCo, Pinocchio and sympy '
        '(arguments after it go to the validation report)',
        add_help=False,
    )
    va.add_argument('validate_args', nargs=argparse.REMAINDER)
    va.set_defaults(func=cmd_validate)
