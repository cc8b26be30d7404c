"""``shmp inspect DIR``: summarise any dataset in the UMD layout.

Tools and frames per category, labelled pixels per affordance, depth range
and hole fraction, and every bad frame with its reason
(:func:`shmp.io.inspect.summarize`).

Exit status: 0 when every frame read was good; 1 when some were bad (they
are listed); 2 when the folder is not a dataset, its ``tools/`` (and
``clutter/``) hold no frames (the message names them), or no frame could be
read.
Piped into a reader that stops early (``shmp inspect DIR | head``) it ends
quietly (status 141).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from shmp.core.options import add_max_pixels, add_quiet, apply_max_pixels, positive_int
from shmp.io.inspect import format_summary, summarize
from shmp.io.umd import atomic_write_bytes
from shmp.outputs.batch import check_output_file

__all__ = ["add_arguments", "run"]


def add_arguments(p) -> None:
    """Options of ``shmp inspect``."""
    p.add_argument("root", metavar="DIR", help="dataset folder (tools/, clutter/, optionally under part-affordance-tools/)")
    p.add_argument("--frames", choices=("all", "labelled"), default="all",
                   help="list every frame (default) or only frames with reference labels")
    p.add_argument("--max-frames", type=positive_int, default=None, metavar="N",
                   help="read at most N frames (N >= 1), evenly spread (listing still counts all)")
    p.add_argument("--no-clutter", action="store_true", help="skip clutter/ scenes")
    p.add_argument("--json", metavar="FILE", help="also write the summary as JSON ('-' for stdout only)")
    add_max_pixels(p)
    add_quiet(p)


def run(args) -> int:
    """Print the summary (or its JSON); the exit status of the module docstring."""

    apply_max_pixels(args)
    if args.json and args.json != "-":
        check_output_file(args.json, "--json")
    s = summarize(args.root, frames=args.frames, max_frames=args.max_frames,
                  progress=not args.quiet and sys.stderr.isatty(), include_clutter=not args.no_clutter)
    text = json.dumps(s.to_dict(), indent=2, ensure_ascii=True)
    if args.json == "-":
        print(text)
    else:
        print(format_summary(s))
        if args.json:
            atomic_write_bytes(Path(args.json), text.encode("ascii"))
    if s.bad and s.n_read == 0:
        return 2
    return 1 if s.bad else 0
