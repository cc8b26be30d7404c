"""The ``shmp`` command line.

Each subcommand lives in the module of its stage, which defines
``add_arguments(parser)`` and ``run(args) -> int``; this file only lists them,
so ``shmp --help`` starts without importing numba or scikit-learn.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from shmp import __version__
from shmp.errors import ShmpError

#: name -> (module, one-line help). The contract is in ARCHITECTURE.md.
COMMANDS = {
    "generate": ("shmp.data.synthetic.cli", "write a synthetic RGB-D tool dataset in the UMD layout"),
    "inspect": ("shmp.data.inspect", "summarise a dataset folder in the UMD layout"),
    "train": ("shmp.batch", "train an S-HMP model on the training side of a split"),
    "predict": ("shmp.batch", "batch inference over UMD folders, RGB-D pairs or single files"),
    "evaluate": ("shmp.experiments.evaluate", "score a model on the test side of a split"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shmp",
        description="Superpixel hierarchical matching pursuit (S-HMP): tool-part affordances in RGB-D images.",
    )
    parser.add_argument("--version", action="version", version=f"shmp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (modname, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if only is None or name == only:
            mod = importlib.import_module(modname)
            adder = getattr(mod, f"add_{name}_arguments", None) or mod.add_arguments
            adder(p)
            p.set_defaults(_run=getattr(mod, f"run_{name}", None) or mod.run)
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    name = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(only=name if name in COMMANDS else "")
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except ShmpError as e:
        print(f"shmp {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"shmp {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
