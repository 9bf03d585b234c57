"""The corpus of real drawings (DejaVu glyphs, an ezdxf DXF with blocks, bulges and a spline, a rotated
plate with cloned holes): every contour planned or skipped with its reason, every program line read by
gcodeparser, and the laid fiber compared with the drawing's own geometry, read without amorsyn."""

import numpy as np
import pytest
from gcodeparser import parse_gcode_lines
from printing_corpus import CORPUS, table

from amorsyn.applications.printing.job import PRINTABLE_CHAMFER_MM, PRINTABLE_DEVIATION_MM


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    directory = tmp_path_factory.mktemp("corpus")
    return directory, table(directory)


@pytest.mark.parametrize("name", list(CORPUS))
def test_every_contour_is_planned_or_skipped_with_its_reason(rows, name):
    _, all_rows = rows
    (counts,) = [r for r in all_rows if r["drawing"] == name and "contours" in r]
    paths = [r for r in all_rows if r["drawing"] == name and "contours" not in r]
    planned = [r for r in paths if r["status"] == "planned"]
    skipped = [r for r in paths if r["status"] != "planned"]
    assert counts["matched"] == len(planned), "each planned path is a contour of its own"
    assert counts["matched"] + len(skipped) == counts["contours"]
    assert all(r["status"].startswith("skipped: ") and len(r["status"]) > 20 for r in skipped)


def test_the_dot_of_the_i_is_skipped_and_the_other_glyph_contours_are_planned(rows):
    _, all_rows = rows
    glyphs = [r for r in all_rows if r["drawing"] == "glyphs.svg" and "contours" not in r]
    skipped = [r for r in glyphs if r["status"] != "planned"]
    assert len(glyphs) == 6 and len(skipped) == 1 and "shorter than the 30 mm" in skipped[0]["status"]


@pytest.mark.parametrize("name", list(CORPUS))
def test_the_laid_fiber_follows_the_drawing_or_is_reported_not_printable_as_drawn(rows, name):
    _, all_rows = rows
    for row in (r for r in all_rows if r["drawing"] == name and r.get("status") == "planned"):
        within = row["chamfer"] <= PRINTABLE_CHAMFER_MM and row["deviation"] <= PRINTABLE_DEVIATION_MM
        # the job's verdict, computed on the drawing as amorsyn read it, is the independent one
        assert row["printable_as_drawn"] == within, row["path"]
        assert row["job"]["chamfer_drawn"] == pytest.approx(row["chamfer"], abs=0.05)
        assert row["job"]["deviation_drawn"] == pytest.approx(row["deviation"], abs=0.3)


@pytest.mark.parametrize("name", list(CORPUS))
def test_every_program_line_parses_and_every_move_stays_on_the_bed(rows, name):
    directory, _ = rows
    text = (directory / f"out-{name}" / "job.gcode").read_text()
    commands = [line.split(";")[0].strip() for line in text.splitlines() if line.split(";")[0].strip()]
    assert all(len(list(parse_gcode_lines(c))) == 1 for c in commands)
    xy = np.array([[g.params[k] for k in "XY"] for g in parse_gcode_lines(text) if "X" in g.params])
    assert len(xy) > 100 and xy.min() >= 0 and xy.max() <= 220  # the generic-marlin bed
