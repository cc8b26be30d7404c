"""``shmp generate``: write a synthetic RGB-D tool dataset in the UMD layout.

The dataset is :func:`shmp.synthetic.generate`; the QA sheets
(``contact_sheet.png``, ``comparison.png`` against the bundled real samples)
are :func:`shmp.synthetic.qa.sheets.write_sheets`, run on the finished
dataset unless ``--no-sheets``. ``--extended`` adds the synthetic data of
thesis chapter 4 (material maps ``<stem>_material.png``, non-tool objects,
material-aware depth noise); ``--materials`` only the material maps;
``--sensor tof`` the close-range time-of-flight camera instead of the
Kinect-like one, ``--sensor other`` another lab's close-range camera (ripple
noise, thin parts missing from the depth). Capture conditions beyond UMD's:
``--support cloth`` (a folded cloth or towel instead of the board),
``--depth-offset`` (depth not registered to colour) and
``--distance-scale`` (the camera nearer or farther).
"""

from __future__ import annotations

import argparse
import time

from shmp.core.options import add_jobs, add_quiet, resolve_jobs, seed_value
from shmp.synthetic.generator import PRESETS, RANDOMIZATION_LEVELS, data_options, generate
from shmp.synthetic.qa.sheets import write_sheets
from shmp.synthetic.sensor import SENSORS
from shmp.synthetic.support import SUPPORTS

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``shmp generate``."""

    parser.add_argument("--preset", choices=sorted(PRESETS), default="demo",
                        help="tiny: unit tests (34 tools x 2 views, 160x120); demo: all 105 tools x 3 views + "
                             "3 clutter scenes at 640x480; thesis: the size of the real dataset")
    parser.add_argument("--out", required=True,
                        help="dataset root to write: a new or empty folder, or an earlier output of shmp generate")
    parser.add_argument("--overwrite", action="store_true",
                        help="write into --out even when it holds other files (frames of the same names are "
                             "replaced)")
    parser.add_argument("--seed", type=seed_value, default=0, help="same seed and preset give the same bytes")
    parser.add_argument("--randomize", choices=list(RANDOMIZATION_LEVELS), default=None,
                        help="domain randomisation of appearance, lights, camera pose and sensor: none (fixed "
                             "scenes, no randomisation), default, strong (default: the preset's, 'default')")
    parser.add_argument("--views", type=int, default=None, metavar="N",
                        help="turntable views of each tool (default: the preset's: 2 tiny, 3 demo, 300 thesis)")
    parser.add_argument("--part-ranges", default=None, metavar="JSON",
                        help="part ranges that replace the catalogue's (a file written by python -m "
                             "shmp.synthetic.qa.calibration --write-ranges; default: the catalogue's)")
    parser.add_argument("--extended", action="store_true",
                        help="the synthetic extended dataset of thesis chapter 4: material maps "
                             "(<stem>_material.png), non-tool objects that afford nothing (alone on the turntable, "
                             "beside half the tools and in the clutter scenes) and material-aware depth noise")
    parser.add_argument("--materials", action="store_true",
                        help="write the per-pixel material maps (<stem>_material.png) without the rest of "
                             "--extended")
    parser.add_argument("--sensor", choices=list(SENSORS), default="kinect",
                        help="depth sensor: kinect (structured light, as the UMD captures; default), tof "
                             "(close-range time of flight, 0.3 to 1.2 m, the camera nearer) or other (another "
                             "lab's close-range camera: ripple noise, parts thinner than 1 cm merged into the "
                             "support, the camera nearer)")
    parser.add_argument("--support", choices=list(SUPPORTS), default="board",
                        help="what the tools lie on: board (the UMD captures' blue board; default) or cloth (a "
                             "folded cloth or towel, over a box or on the table)")
    parser.add_argument("--distance-scale", type=float, default=0.0, metavar="F",
                        help="factor on the camera's distance (default 0: the sensor's own, 0.6 for tof and other, "
                             "1 for kinect, whose range starts at 0.45 m)")
    parser.add_argument("--depth-offset", type=float, default=0.0, metavar="M",
                        help="render the depth from a second camera this many metres to the right of the colour "
                             "camera, not registered to it (0.025: an uncalibrated Kinect pair; default 0)")
    add_jobs(parser)
    parser.add_argument("--no-sheets", action="store_true", help="skip contact_sheet.png and comparison.png")
    add_quiet(parser)


def run(args) -> int:
    """Write the dataset, then its QA sheets."""

    t0 = time.perf_counter()
    jobs = resolve_jobs(args.jobs, None, "shmp generate")
    out = generate(args.preset, args.out, seed=args.seed, progress=not args.quiet, jobs=jobs,
                   randomize=args.randomize, views=args.views, overwrite=args.overwrite,
                   options=data_options(args.extended, True if args.materials else None, sensor=args.sensor,
                                        support=args.support, distance_scale=args.distance_scale,
                                        depth_offset=args.depth_offset),
                   part_ranges=args.part_ranges)
    if not args.no_sheets:
        write_sheets(out)
    if not args.quiet:
        print(f"wrote {args.preset} dataset to {out} in {time.perf_counter() - t0:.1f} s")
    return 0
