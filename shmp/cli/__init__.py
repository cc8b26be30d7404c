"""The ``shmp`` command line: one module per command.

Each command is a module of this package with ``add_arguments(parser)`` and
``run(args) -> int``; :data:`COMMANDS` lists them by name, and a command's
module is imported only when that command is asked for, so ``shmp --help`` starts
without importing numba or scikit-learn.

- ``shmp generate``: :mod:`shmp.cli.generate` (synthetic dataset);
- ``shmp inspect``: :mod:`shmp.cli.inspect` (dataset summary);
- ``shmp train``: :mod:`shmp.cli.train` (a model on the training side of a split);
- ``shmp predict``: :mod:`shmp.cli.predict` (batch inference);
- ``shmp evaluate``: :mod:`shmp.cli.evaluate` (scores on the test side of a split).

Exit codes: 0 all good, 1 some items failed (reported), 2 nothing usable
(a :class:`~shmp.errors.ShmpError`: bad option or input), 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from shmp import __version__
from shmp.errors import ShmpError

__all__ = ["COMMANDS", "build_parser", "main"]

#: Command name -> (module with ``add_arguments`` and ``run``, one-line help).
COMMANDS: dict[str, tuple[str, str]] = {
    "generate": ("shmp.cli.generate", "write a synthetic RGB-D tool dataset in the UMD layout"),
    "inspect": ("shmp.cli.inspect", "summarise a dataset folder in the UMD layout"),
    "train": ("shmp.cli.train", "train an S-HMP model on the training side of a split"),
    "predict": ("shmp.cli.predict", "batch inference over UMD folders, RGB-D pairs or single files"),
    "evaluate": ("shmp.cli.evaluate", "score a model on the test side of a split"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``shmp`` parser.

    Parameters
    ----------
    only : str or None
        Import and set up the options of this command alone (the others get
        their one-line help only); None sets up every command.
    """
    parser = argparse.ArgumentParser(
        prog="shmp",
        description="Superpixel hierarchical matching pursuit (S-HMP): tool-part affordances in RGB-D images.",
    )
    parser.add_argument("--version", action="version", version=f"shmp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if only is None or name == only:
            module = importlib.import_module(module_name)
            module.add_arguments(p)
            p.set_defaults(run=module.run)
    return parser


def main(argv=None) -> int:
    """Run ``shmp`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    name = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(only=name if name in COMMANDS else "")
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args.run(args) or 0)
    except ShmpError as e:
        print(f"shmp {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"shmp {args.command}: interrupted", file=sys.stderr)
        return 130
