"""A corpus of drawings written by other tools, each with its geometry known independently of amorsyn's readers.

* ``glyphs.svg``: the outlines of "Rie" in DejaVu Sans (the font matplotlib ships), through
  matplotlib's TextPath, written as SVG path data; its contours (the R's counter, the i's dot, the
  e's counter among them) from TextPath's own polygons;
* ``blocks.dxf``: made by ezdxf: a block of a hole inserted twice (scaled, rotated), a slot of two
  bulges, an open cubic B-spline; its geometry from the entities' parameters (circles and arcs
  analytically, the spline evaluated by scipy from its control points and knots);
* ``plate.svg``: a rounded 100 x 60 mm plate rotated 30 degrees as Inkscape writes it, with two
  ``<use>`` clones of a hole; its geometry analytically.

``python tests/applications/printing/printing_corpus.py`` plans every drawing with the default
profile and prints the table of the fiber-printing page: per path whether it was planned or
skipped (and why), the Chamfer distance and largest deviation between the drawing and the laid
fiber, and whether the program parses.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

SIZE = 200.0  # mm, the page of the SVG drawings


def _svg(body: str) -> str:
    return (
        '<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" '
        f'width="{SIZE:g}mm" height="{SIZE:g}mm" viewBox="0 0 {SIZE:g} {SIZE:g}">{body}</svg>'
    )


def glyphs(directory: Path) -> tuple[Path, list[np.ndarray]]:
    """``glyphs.svg`` and its contours (mm, y up), from matplotlib's TextPath of DejaVu Sans."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.path import Path as MplPath
    from matplotlib.textpath import TextPath

    text = TextPath((20, 60), "Rie", size=70, prop=FontProperties(family="DejaVu Sans"))
    d, contours, s = [], [], np.linspace(0, 1, 200)[1:, None]
    for vertices, code in text.iter_segments(curves=True, simplify=False):
        points = vertices.reshape(-1, 2)
        xy = [f"{x:.4f} {SIZE - y:.4f}" for x, y in points]
        letter = {MplPath.MOVETO: "M", MplPath.LINETO: "L", MplPath.CURVE3: "Q", MplPath.CURVE4: "C"}.get(code)
        d.append("Z" if code == MplPath.CLOSEPOLY else f"{letter} {' '.join(xy)}")
        # the contours from the font's own control points: Bezier curves evaluated here
        if code == MplPath.MOVETO:
            contours.append([points[0]])
            continue
        start = contours[-1][-1]
        if code == MplPath.CLOSEPOLY:
            contours[-1].append(contours[-1][0])
        elif code == MplPath.LINETO:
            contours[-1].append(points[0])
        elif code == MplPath.CURVE3:
            contours[-1] += list((1 - s) ** 2 * start + 2 * s * (1 - s) * points[0] + s**2 * points[1])
        elif code == MplPath.CURVE4:
            c1, c2, end = points
            contours[-1] += list(
                (1 - s) ** 3 * start + 3 * s * (1 - s) ** 2 * c1 + 3 * s**2 * (1 - s) * c2 + s**3 * end
            )
    path = directory / "glyphs.svg"
    path.write_text(_svg(f'<path id="Rie" d="{" ".join(d)}"/>'))
    return path, [np.asarray(c) for c in contours]


def blocks(directory: Path) -> tuple[Path, list[np.ndarray]]:
    """``blocks.dxf`` and its curves (mm)."""
    import ezdxf
    from scipy.interpolate import BSpline

    doc = ezdxf.new()
    doc.header["$INSUNITS"] = 4
    hole = doc.blocks.new("HOLE")
    hole.add_circle((0, 0), 8)
    msp = doc.modelspace()
    msp.add_blockref("HOLE", (40, 40))
    msp.add_blockref("HOLE", (100, 40), dxfattribs={"xscale": 1.5, "yscale": 1.5, "rotation": 30})
    msp.add_lwpolyline([(20, 90, 0, 0, 1), (100, 90, 0, 0, 1), (100, 110)], format="xyseb", close=False)
    msp.add_lwpolyline([(100, 110, 0, 0, 0), (20, 110)], format="xyseb")  # the slot's upper side
    control = [(20, 140), (50, 170), (80, 130), (110, 170), (140, 140)]
    spline = msp.add_open_spline(control, degree=3)
    path = directory / "blocks.dxf"
    doc.saveas(path)
    t = np.linspace(0, 2 * np.pi, 2000)
    circles = [
        np.stack([40 + 8 * np.cos(t), 40 + 8 * np.sin(t)], 1),
        np.stack([100 + 12 * np.cos(t), 40 + 12 * np.sin(t)], 1),
    ]
    slot = _bulge_slot()
    knots = np.asarray(spline.knots, dtype=float)
    curve = BSpline(knots, np.asarray(control, dtype=float), 3)(np.linspace(knots[3], knots[-4], 4000))
    return path, [*circles, slot, curve]


def _bulge_slot() -> np.ndarray:
    """The open slot of ``blocks.dxf``: a bulge of 1 is a half circle on its chord, counter-clockwise
    from start to end; then the upper side, a second polyline that the reader chains to the first."""
    t1 = np.linspace(np.pi, 2 * np.pi, 2000)  # counter-clockwise from (20, 90) to (100, 90), below the chord
    first = np.stack([60 + 40 * np.cos(t1), 90 + 40 * np.sin(t1)], 1)
    t2 = np.linspace(-np.pi / 2, np.pi / 2, 1000)  # counter-clockwise from (100, 90) to (100, 110), right of it
    second = np.stack([100 + 10 * np.cos(t2), 100 + 10 * np.sin(t2)], 1)
    top = np.stack([np.linspace(100, 20, 800), np.full(800, 110.0)], 1)
    return np.concatenate([first, second, top])


def plate(directory: Path) -> tuple[Path, list[np.ndarray]]:
    """``plate.svg`` and its outlines (mm, y up)."""
    body = (
        '<defs><circle id="hole" cx="0" cy="0" r="9"/></defs>'
        '<g id="layer1" transform="translate(100,100)">'
        '<rect id="plate" x="-50" y="-30" width="100" height="60" rx="8" transform="rotate(30)"/>'
        '<use xlink:href="#hole" id="hole-a" transform="rotate(30) translate(-28,0)"/>'
        '<use xlink:href="#hole" id="hole-b" transform="rotate(30) translate(28,0)"/></g>'
    )
    path = directory / "plate.svg"
    path.write_text(_svg(body))
    a = np.radians(-30)  # rotate(30) in SVG's y-down frame turns clockwise once y points up
    turn = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    centre = np.array([100.0, SIZE - 100.0])
    t = np.linspace(0, 2 * np.pi, 2000)
    holes = [np.stack([x + 9 * np.cos(t), 9 * np.sin(t)], 1) @ turn.T + centre for x in (-28, 28)]
    return path, [_rounded_rectangle(100, 60, 8) @ turn.T + centre, *holes]


def _rounded_rectangle(w: float, h: float, r: float) -> np.ndarray:
    pieces = []
    for cx, cy, start in ((w / 2 - r, h / 2 - r, 0), (-w / 2 + r, h / 2 - r, 90), (-w / 2 + r, -h / 2 + r, 180),
                          (w / 2 - r, -h / 2 + r, 270)):  # fmt: skip
        t = np.radians(np.linspace(start, start + 90, 200))
        pieces.append(np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], 1))
    ring = np.concatenate([*pieces, pieces[0][:1]])
    dense = [np.linspace(a, b, 50) for a, b in zip(ring[:-1], ring[1:], strict=True)]
    return np.concatenate(dense)


CORPUS = {"glyphs.svg": glyphs, "blocks.dxf": blocks, "plate.svg": plate}


def deviation(drawn: np.ndarray, fiber: np.ndarray, step: float = 0.25) -> tuple[float, float]:
    """(Chamfer distance, largest deviation) in mm between two polylines, each sampled evenly by arc length."""
    from scipy.interpolate import interp1d
    from scipy.spatial import KDTree

    def sampled(points: np.ndarray) -> np.ndarray:
        run = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
        keep = np.concatenate([[True], np.diff(run) > 0])
        return interp1d(run[keep], points[keep], axis=0)(np.linspace(0, run[-1], int(run[-1] / step) + 2))

    a, b = sampled(np.asarray(drawn, float)), sampled(np.asarray(fiber, float))
    to_b, _ = KDTree(b).query(a)
    to_a, _ = KDTree(a).query(b)
    return 0.5 * (float(to_b.mean()) + float(to_a.mean())), float(max(to_b.max(), to_a.max()))


def parse_program(text: str) -> tuple[int, int]:
    """(lines with a command, of them the ones gcodeparser reads) of a program."""
    from gcodeparser import parse_gcode_lines

    commands = [line.split(";")[0].strip() for line in text.splitlines()]
    commands = [c for c in commands if c]
    parsed = sum(1 for c in commands if list(parse_gcode_lines(c)))
    return len(commands), parsed


def match(planned: np.ndarray, contours: list[np.ndarray]) -> int:
    """The contour nearest a planned target (by the mean distance of its points to the contour)."""
    from scipy.spatial import KDTree

    return int(np.argmin([KDTree(c).query(planned)[0].mean() for c in contours]))


def table(directory: Path) -> list[dict]:
    """Every drawing of the corpus planned with the default profile: one row per contour."""
    from amorsyn.applications.printing.job import plan_job

    rows = []
    for name, make in CORPUS.items():
        drawing, contours = make(directory)
        out = directory / f"out-{name}"
        summary = plan_job(drawing, out, figures=False)
        shift = np.asarray(summary["job"]["origin"])
        placed = [c + shift for c in contours]
        total, parsed = parse_program((out / "job.gcode").read_text())
        seen = set()
        for entry in summary["paths"]:
            fiber = np.loadtxt(out / entry["dir"] / "fiber_planned.csv", delimiter=",", skiprows=1)
            k = match(fiber, placed)
            seen.add(k)
            chamfer, worst = deviation(placed[k], fiber)
            rows.append({"drawing": name, "path": entry["name"], "status": "planned", "chamfer": chamfer,
                         "deviation": worst, "printable_as_drawn": entry["printable_as_drawn"],
                         "job": entry, "parsed": f"{parsed}/{total}"})  # fmt: skip
        for skipped in summary["skipped"]:
            rows.append({"drawing": name, "path": skipped["name"], "status": f"skipped: {skipped['reason']}",
                         "chamfer": None, "deviation": None, "printable_as_drawn": None, "job": None,
                         "parsed": f"{parsed}/{total}"})  # fmt: skip
        rows.append({"drawing": name, "contours": len(contours), "matched": len(seen)})
    return rows


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        rows = table(Path(tmp))
    print("| drawing | path | planned / skipped | Chamfer (mm) | largest deviation (mm) | as drawn | G-code parsed |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        if "contours" in row:
            continue
        number = lambda v: "" if v is None else f"{v:.2f}"  # noqa: E731
        verdict = {True: "yes", False: "not printable as drawn", None: ""}[row["printable_as_drawn"]]
        print(f"| {row['drawing']} | {row['path']} | {row['status']} | {number(row['chamfer'])} | "
              f"{number(row['deviation'])} | {verdict} | {row['parsed']} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
