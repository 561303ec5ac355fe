"""tools/bench/speed_acceptance.py's twin rows: a study stopped early is a failed row, not a traceback."""
import sys

from conftest import REPO

sys.path.insert(0, str(REPO / "tools" / "bench"))
import speed_acceptance  # noqa: E402


def cell(goal, variant, iou, runs=5):
    return {"goal": goal, "variant": variant, "iou_mean": iou, "runs": runs}


def test_each_goal_compares_the_two_graphs_within_a_hundredth():
    summary = [cell("tilt", "planner graph", 0.850), cell("tilt", "fp32 rollout graph", 0.855),
               cell("straight", "planner graph", 0.95), cell("straight", "fp32 rollout graph", 0.97)]
    rows = speed_acceptance.graph_iou_rows(summary, ("tilt", "straight"))
    assert [(r[1], r[3]) for r in rows] == [("0.850 / 0.855", True), ("0.950 / 0.970", False)]


def test_a_goal_without_runs_of_one_graph_is_a_failed_row_naming_it():
    rows = speed_acceptance.graph_iou_rows([cell("tilt_back", "planner graph", 0.84, runs=4)], ("tilt_back", "tilt"))
    assert rows[0][1] == "no runs of the fp32 rollout graph (run again to resume)" and rows[0][3] is False
    assert rows[1][1] == "no runs of the planner graph and fp32 rollout graph (run again to resume)"
    assert rows[1][3] is False
