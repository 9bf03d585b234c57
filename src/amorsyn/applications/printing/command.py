"""``amorsyn plan``, the printing application's subcommand (registered in ``amorsyn.commands``).

Only argparse at module level: ``amorsyn --help`` imports this module. The planner and its
PyTorch, NumPy and problem are imported when the command runs.
"""

from __future__ import annotations

import argparse


class PlanCommand:
    """``amorsyn plan TARGET --out DIR``: :func:`amorsyn.applications.printing.plan.plan` on one target;
    with ``--printer`` (or ``--path``, ``--layer``, a DXF): :func:`amorsyn.applications.printing.job.plan_job`
    on every path of a drawing."""

    name = "plan"
    help = "plan an extruder path that lays fiber along a target shape, or a printer program for a drawing"

    def add_arguments(self, p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "target",
            help="target shape: CSV of x,y points or an SVG file (its first path); with --printer a drawing "
            "(SVG, DXF or CSV) whose every path is planned",
        )
        p.add_argument("--out", required=True, help="output directory")
        p.add_argument(
            "--printer",
            metavar="PROFILE",
            help="plan every path of the drawing into one program for this printer: a shipped profile "
            "(generic-marlin, cutter-mcode-axis, servo-cut-e) or a profile .toml",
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
            help="units of the target and the outputs: mm, cm, in or unit (10 cm); with --printer the unit of a "
            "CSV or of a drawing without a physical size (outputs in mm)",
        )
        p.add_argument("--feed-rate", type=float, help="G-code feed rate F (units per minute); without --printer only")
        p.add_argument(
            "--origin",
            help="X,Y bed position of the first point in the G-code (default: as in the target); with --printer "
            "the bed position (mm) of the drawing's origin",
        )

    def run(self, args: argparse.Namespace) -> int:
        import json
        from pathlib import Path

        origin = None
        if args.origin:
            try:
                origin = [float(v) for v in args.origin.split(",")]
                assert len(origin) == 2
            except (ValueError, AssertionError):
                raise ValueError(f"--origin expects X,Y, got {args.origin!r}") from None
        common = dict(
            material=args.material,
            model_dir=Path(args.model) if args.model else None,
            refine_steps=args.refine_steps,
            corrections=args.corrections,
            simulator=args.simulator,
            units=args.units,
            origin=origin,
        )
        if args.printer or args.path or args.layer or Path(args.target).suffix.lower() == ".dxf":
            if args.feed_rate is not None:
                raise ValueError("--feed-rate is the printer profile's print_speed with --printer")
            from .job import plan_job

            summary = plan_job(
                Path(args.target),
                Path(args.out),
                printer=args.printer or "generic-marlin",
                path_ids=args.path,
                layers=args.layer,
                **common,
            )
            print(json.dumps(summary["job"], indent=2, default=float))
            return 0
        from .plan import plan

        summary = plan(Path(args.target), Path(args.out), feed_rate=args.feed_rate, **common)
        print(json.dumps(summary, indent=2, default=float))
        return 0
