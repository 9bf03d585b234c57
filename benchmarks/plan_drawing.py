"""Time of ``amorsyn plan DRAWING --printer``: a drawing of 20 closed and open fiber paths in millimetres.

Run from the repository root:

    python benchmarks/plan_drawing.py [--paths 20] [--printer cutter-mcode-axis] [--no-figures]

Writes the drawing (an SVG of ``--paths`` paths on a 300 x 300 mm page: circles, rounded squares
and hexagons, arcs, waves and zig-zags, half closed and half open) to a temporary directory, plans
it with the shipped carbon-fiber encoder into one program for the printer profile, reads the
program back with gcodeparser (when installed: the ``test`` extra) and prints, each on one line:

* the seconds of the whole job (reading, checks, ordering, the encoder, laying every planned and
  unplanned fiber, G-code, CSVs, figures and plan.json), and of the encoder batch alone;
* the same for a job of the drawing's first path alone, measured in the same run (after a warm-up
  job that pays the imports and the model's loading once), and the ratios: the job's fixed costs
  are paid once, the encoder (on CPU) and the laying of fibers grow with the paths;
* the program's lines and moves as parsed, and the travel of the chosen order against the drawing's.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402

from amorsyn.applications.printing.job import plan_job  # noqa: E402


def shape(k: int, cx: float, cy: float) -> str:
    """The SVG element of path ``k`` centred at (cx, cy) mm: even k closed, odd k open."""
    kind = (k // 2) % 3
    if k % 2 == 0:
        if kind == 0:
            return f'<circle id="p{k}" cx="{cx}" cy="{cy}" r="{14 + k % 5}"/>'
        if kind == 1:
            return f'<rect id="p{k}" x="{cx - 20}" y="{cy - 20}" width="40" height="40" rx="6"/>'
        corners = " ".join(
            f"{cx + 20 * math.cos(a * math.pi / 3):.3f},{cy + 20 * math.sin(a * math.pi / 3):.3f}" for a in range(6)
        )
        return f'<polygon id="p{k}" points="{corners}"/>'
    if kind == 0:
        return f'<path id="p{k}" d="M {cx - 22} {cy} A 22 22 0 0 1 {cx + 22} {cy}"/>'
    if kind == 1:
        wave = f"M {cx - 24} {cy} C {cx - 12} {cy - 20} {cx} {cy - 20} {cx} {cy} S {cx + 12} {cy + 20} {cx + 24} {cy}"
        return f'<path id="p{k}" d="{wave}"/>'
    points = " ".join(f"{cx - 24 + 8 * i},{cy + (8 if i % 2 else -8)}" for i in range(7))
    return f'<polyline id="p{k}" points="{points}"/>'


def drawing(n: int) -> str:
    cells = [(60 + 60 * (i % 4), 50 + 50 * (i // 4)) for i in range(n)]
    body = "".join(shape(k, cx, cy) for k, (cx, cy) in enumerate(cells))
    return f'<svg xmlns="http://www.w3.org/2000/svg" width="300mm" height="300mm" viewBox="0 0 300 300">{body}</svg>'


def timed_job(svg: Path, out: Path, printer: str, figures: bool, ids: list[str] | None = None):
    t0 = time.perf_counter()
    summary = plan_job(svg, out, printer=printer, figures=figures, path_ids=ids)
    return time.perf_counter() - t0, summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=20, help="paths in the drawing (at most 24)")
    parser.add_argument("--printer", default="cutter-mcode-axis", help="printer profile")
    parser.add_argument("--no-figures", action="store_true", help="skip preview.png and paths.png")
    args = parser.parse_args()
    if not 1 <= args.paths <= 24:
        parser.error("--paths must be in 1..24")
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        svg = Path(tmp) / "drawing.svg"
        svg.write_text(drawing(args.paths))
        timed_job(svg, Path(tmp) / "warm-up", args.printer, True, ["p0"])  # imports, model and figure set-up
        one, one_summary = timed_job(svg, Path(tmp) / "one", args.printer, not args.no_figures, ["p0"])
        many, summary = timed_job(svg, Path(tmp) / "all", args.printer, not args.no_figures)
        job = summary["job"]
        print(f"job of {job['n_paths']} paths ({args.printer}): {many:.2f} s, encoder batch {job['seconds']:.3f} s")
        print(f"job of 1 path: {one:.2f} s, encoder {one_summary['job']['seconds']:.3f} s")
        print(
            f"ratio {job['n_paths']} paths / 1 path: whole job {many / one:.1f}x, "
            f"encoder {job['seconds'] / one_summary['job']['seconds']:.1f}x"
        )
        try:
            from gcodeparser import parse_gcode_lines
        except ImportError:
            print("gcodeparser not installed (pip install -e '.[test]'): program not parsed")
        else:
            lines = list(parse_gcode_lines((Path(tmp) / "all" / "job.gcode").read_text()))
            moves = sum(line.command in (("G", 0), ("G", 1)) for line in lines)
            print(f"program: {len(lines)} lines parsed by gcodeparser, {moves} moves")
        print(
            f"travel {job['travel_length']:.1f} mm in the chosen order, "
            f"{job['travel_length_drawing_order']:.1f} mm in the drawing's"
        )


if __name__ == "__main__":
    main()
