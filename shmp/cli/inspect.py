"""``shmp inspect DIR``: summarise any dataset in the UMD layout.

Tools and frames per category, labelled pixels per affordance, depth range
and hole fraction, and every bad frame with its reason
(:func:`shmp.data.inspect.summarize`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from shmp.cli.options import add_quiet

__all__ = ["add_arguments", "run"]


def add_arguments(p) -> None:
    """Options of ``shmp inspect``."""
    p.add_argument("root", metavar="DIR", help="dataset folder (tools/, clutter/, optionally under part-affordance-tools/)")
    p.add_argument("--frames", choices=("all", "labelled"), default="all",
                   help="list every frame (default) or only frames with reference labels")
    p.add_argument("--max-frames", type=int, default=None, metavar="N",
                   help="read at most N frames, evenly spread (listing still counts all)")
    p.add_argument("--no-clutter", action="store_true", help="skip clutter/ scenes")
    p.add_argument("--json", metavar="FILE", help="also write the summary as JSON ('-' for stdout only)")
    add_quiet(p)


def run(args) -> int:
    """Print the summary (or its JSON)."""
    from shmp.data.inspect import format_summary, summarize
    from shmp.data.io import atomic_write_bytes

    s = summarize(args.root, frames=args.frames, max_frames=args.max_frames,
                  progress=not args.quiet and sys.stderr.isatty(), include_clutter=not args.no_clutter)
    if args.json == "-":
        print(json.dumps(s.to_dict(), indent=2))
        return 0
    print(format_summary(s))
    if args.json:
        atomic_write_bytes(Path(args.json), json.dumps(s.to_dict(), indent=2).encode())
    return 0
