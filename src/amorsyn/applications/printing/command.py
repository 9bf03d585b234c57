"""``amorsyn plan``, the printing application's subcommand (registered in ``amorsyn.commands``).

Only argparse at module level: ``amorsyn --help`` imports this module. The planner and its
PyTorch, NumPy and problem are imported when the command runs.
"""

from __future__ import annotations

import argparse


class PlanCommand:
    """``amorsyn plan TARGET --out DIR``: :func:`amorsyn.applications.printing.plan.plan` on one target."""

    name = "plan"
    help = "plan an extruder path that lays fiber along a target shape"

    def add_arguments(self, p: argparse.ArgumentParser) -> None:
        p.add_argument("target", help="target shape: CSV of x,y points or an SVG file (its first path)")
        p.add_argument("--out", required=True, help="output directory")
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
        p.add_argument("--units", default="mm", help="units of the target and the outputs: mm, cm, in or unit (10 cm)")
        p.add_argument("--feed-rate", type=float, help="G-code feed rate F (units per minute)")
        p.add_argument("--origin", help="X,Y bed position of the first point in the G-code (default: as in the target)")

    def run(self, args: argparse.Namespace) -> int:
        import json
        from pathlib import Path

        from .plan import plan

        origin = None
        if args.origin:
            try:
                origin = [float(v) for v in args.origin.split(",")]
                assert len(origin) == 2
            except (ValueError, AssertionError):
                raise ValueError(f"--origin expects X,Y, got {args.origin!r}") from None
        summary = plan(
            Path(args.target),
            Path(args.out),
            material=args.material,
            model_dir=Path(args.model) if args.model else None,
            refine_steps=args.refine_steps,
            corrections=args.corrections,
            simulator=args.simulator,
            units=args.units,
            feed_rate=args.feed_rate,
            origin=origin,
        )
        print(json.dumps(summary, indent=2, default=float))
        return 0
