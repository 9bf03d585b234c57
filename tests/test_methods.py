"""The method table: every row a preset reports, what builds it and what it is."""

from dataclasses import replace

import pytest

from amorsyn.pipeline.methods import Method, ablation_weights, method_table, report_order
from amorsyn.problems.soft_robot.problem import SoftRobot


def test_the_method_table_says_what_each_row_is():
    table = method_table(SoftRobot.presets["fast"], ("no-planning",))
    corrected = table["encoder-refined+corrected2x10"]
    assert (corrected.kind, corrected.start, corrected.steps, corrected.corrections) == (
        "refine-after",
        "encoder-refined",
        10,
        2,
    )
    assert corrected.judged_by == "refined" and corrected.refined_surrogate
    assert table["encoder-linear"].kind == "ablation" and table["encoder-linear"].reg_weight == 0.05
    assert table["encoder-linear"].trains.architecture == {"kind": "linear"}
    assert {n for n, m in table.items() if not m.needs_network} == {
        "direct-optimization",
        "direct-optimization-batched",
        "nearest-neighbour",
        "no-planning",
    }
    assert {n for n, m in table.items() if m.weight_shared} == {"direct-optimization", "direct-optimization-batched"}
    # report order comes from the families, not from the names
    names = [
        "nearest-neighbour",
        "true-optimization",
        "direct-optimization-refined",
        "encoder-linear",
        "direct-learning",
        "no-planning",
        "encoder",
    ]
    assert sorted(names, key=lambda n: report_order(n, table)) == [
        "encoder",
        "encoder-linear",
        "direct-learning",
        "direct-optimization-refined",
        "true-optimization",
        "nearest-neighbour",
        "no-planning",
    ]


def test_ablation_weights_are_each_ablation_rows_own_in_table_order():
    table = method_table(SoftRobot.presets["fast"], ("no-planning",))
    assert ablation_weights(table) == {"encoder-linear": 0.05}
    assert ablation_weights(method_table(replace(SoftRobot.presets["fast"], ablations={}))) == {}
    broken = {"odd": Method("odd", "ablation", "encoder", "an ablation row without its weight")}
    with pytest.raises(ValueError, match="ablation row 'odd' has no weight"):
        ablation_weights(broken)
