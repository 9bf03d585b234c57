"""``amorsyn plan``, the printing application's subcommand (registered in ``amorsyn.cli.commands``).

Only argparse at module level: ``amorsyn --help`` imports this module. The planner and its
PyTorch, NumPy and problem are imported when the command runs.
"""

from __future__ import annotations

import argparse

ORIGIN = r"^-?\d*\.?\d+(e[-+]?\d+)?,\s*-?\d*\.?\d+(e[-+]?\d+)?$"
"""An X,Y pair (a pattern): ``--origin -8,-8`` is read as the option's value, not as an unknown option."""


class PlanCommand:
    """``amorsyn plan DRAWING --out DIR``: :func:`amorsyn.applications.printing.job.plan_job` on every
    path of a drawing (SVG, DXF or CSV) for a printer profile (default ``generic-marlin``);
    ``--list``: :func:`amorsyn.applications.printing.job.list_drawing`, the paths as read."""

    name = "plan"
    help = "plan a printer program that lays fiber along every path of a drawing (SVG, DXF or CSV)"

    def add_arguments(self, p: argparse.ArgumentParser) -> None:
        # argparse takes "-8,-8" for an option unless it looks like a negative number: the pattern
        # argparse checks is widened to X,Y pairs on this subcommand's parser only
        import re

        default = p._negative_number_matcher  # argparse has no public hook for this
        p._negative_number_matcher = re.compile(f"(?:{default.pattern})|(?:{ORIGIN})", re.IGNORECASE)
        p.add_argument("target", help="the drawing: an SVG, a DXF, or a CSV of x,y points (one path)")
        p.add_argument("--out", help="output directory (replaced whole; required unless --list)")
        p.add_argument(
            "--printer",
            metavar="PROFILE",
            default="generic-marlin",
            help="printer profile: a shipped one (generic-marlin, cutter-mcode-axis, servo-cut-e, klipper-cut) "
            "or a profile .toml (default: generic-marlin)",
        )
        p.add_argument(
            "--path", action="append", metavar="ID", help="plan only this drawing path (SVG id, DXF handle); repeatable"
        )
        p.add_argument(
            "--layer",
            action="append",
            metavar="NAME",
            help="plan only the paths in this layer (SVG group id or label, DXF layer); repeatable",
        )
        p.add_argument(
            "--list", action="store_true", help="list the drawing's paths as read, with their lengths; no plan"
        )
        p.add_argument(
            "--strict", action="store_true", help="a path that cannot be laid fails the job (default: skipped)"
        )
        p.add_argument("--quiet", action="store_true", help="no progress bar and no summary; warnings and errors only")
        p.add_argument("--material", default="carbon-fiber", help="carbon-fiber, kevlar or a preset .toml")
        p.add_argument("--model", help="encoder run directory (default: the model shipped for the material)")
        p.add_argument("--refine-steps", type=int, default=0, help="BFGS steps through the surrogate after the encoder")
        p.add_argument(
            "--corrections",
            type=int,
            default=0,
            metavar="K",
            help="repeat the --refine-steps K times, each checked by laying the fiber with the true "
            "simulator (K + 1 simulations)",
        )
        p.add_argument("--simulator", default="leash", help="true simulator used to lay the fibers (leash or bullet)")
        p.add_argument(
            "--units",
            default="mm",
            help="unit of a CSV and of a drawing without a physical size: mm, cm, in or unit (10 cm); outputs in mm",
        )
        p.add_argument(
            "--feed-rate", type=float, help="laying speed F, the profile's units per minute (default: its print_speed)"
        )
        p.add_argument(
            "--origin",
            metavar="X,Y",
            help="bed position (mm) of the drawing's origin (default: the drawing centred on the bed)",
        )

    def run(self, args: argparse.Namespace) -> int:
        import json
        import sys
        from pathlib import Path

        from .job import list_drawing, plan_job

        selection = dict(printer=args.printer, material=args.material, units=args.units)
        selection |= dict(path_ids=args.path, layers=args.layer)
        if args.list:
            for row in list_drawing(Path(args.target), **selection):
                print(_row(row))
            return 0
        if not args.out:
            raise ValueError("--out DIR is required (or --list to see the drawing's paths)")
        origin = None
        if args.origin:
            try:
                origin = [float(v) for v in args.origin.split(",")]
                assert len(origin) == 2
            except (ValueError, AssertionError):
                raise ValueError(f"--origin expects X,Y, got {args.origin!r}") from None
        summary = plan_job(
            Path(args.target),
            Path(args.out),
            model_dir=Path(args.model) if args.model else None,
            refine_steps=args.refine_steps,
            corrections=args.corrections,
            simulator=args.simulator,
            origin=origin,
            feed_rate=args.feed_rate,
            strict=args.strict,
            warn=lambda line: print(f"amorsyn plan: warning: {line}", file=sys.stderr),
            progress=not args.quiet,
            **selection,
        )
        if not args.quiet:
            print(json.dumps(summary["job"], indent=2, default=float))
        return 0


def _row(row: dict) -> str:
    """One line of ``--list``: name, kind, layers, open/closed, length, and the reason it is skipped."""
    layers = ",".join(row["layers"]) or "-"
    shape = "" if row["closed"] is None else ("closed" if row["closed"] else "open")
    length = "" if row["length"] is None else f"{row['length']:.1f} mm"
    status = f"skipped: {row['skip']}" if row["skip"] else "planned"
    return f"{row['name']}\t{row['kind']}\t{layers}\t{shape}\t{length}\t{status}"
