"""tools/scrape_study.py: the scraping study's table, figure and acceptance lines from its run records."""
import json
import subprocess
import sys

import pytest

from conftest import assert_study_refuses, load_tool


@pytest.fixture(scope="module")
def scrape_study():
    return load_tool("scrape_study")


def record(goal, variant, seed, mass, footprint, touched=False, reason="goal reached"):
    return {"goal": goal, "tool": "train_a", "variant": variant, "seed": seed, "exit_reason": reason, "iou": 0.5,
            "steps": 40, "twin_time_s": 20.0, "run_wall_s": 10.0, "wall_s": 14.0, "line": f"ecs-runtime: {goal}",
            "run_dir": None, "scrape": {"mass_removed_pct": mass, "footprint_removed_pct": footprint,
                                        "obstacle_touched": touched, "obstacle_peak_force_n": 1.5 if touched else 0.0}}


def test_the_table_holds_each_goal_and_variant_with_its_runs(scrape_study):
    records = [record("scrape_target", "full", s, 100.0, 90.0 + s) for s in (1, 2, 3)]
    records += [record("scrape_obstacles", "full", 1, 80.0, 40.0, touched=True),
                record("scrape_obstacles", "full", 2, 100.0, 60.0, reason="fault")]
    rows = {(r["goal"], r["variant"]): r for r in scrape_study.summarise(records)}
    target, obstacles = rows["scrape_target", "full"], rows["scrape_obstacles", "full"]
    assert target["runs"] == 3 and target["footprint_removed_pct"]["mean"] == 92.0
    assert target["footprint_removed_pct"]["min"] == 91.0 and target["obstacle_touched"] == 0
    assert obstacles["mass_removed_pct"]["mean"] == 90.0 and obstacles["obstacle_touched"] == 1
    assert obstacles["failed"] == 1 and obstacles["faults"] == 1 and obstacles["obstacle_peak_force_n"] == 1.5
    assert target["wall_s_per_action_median"] == 0.25 and target["realtime_factor_median"] == 2.0


def test_a_run_without_figures_counts_as_nothing_removed(scrape_study):
    bare = record("scrape_target", "full", 1, 0, 0, reason="no run")
    bare["scrape"] = None
    rows = scrape_study.summarise([bare, record("scrape_target", "full", 2, 100.0, 100.0)])
    assert rows[0]["mass_removed_pct"]["mean"] == 50.0 and rows[0]["failed"] == 1


def test_every_acceptance_figure_is_printed_next_to_its_target(scrape_study, capsys):
    rows = scrape_study.summarise([record("scrape_obstacles", "full", 1, 96.0, 50.0, touched=True),
                                   record("scrape_obstacles", "aug", 1, 60.0, 20.0, touched=True)])
    misses = scrape_study.report(rows)
    out = capsys.readouterr().out
    assert misses == 2  # Full's footprint under 70 %, an obstacle touched; the variant is not judged
    assert "mass_removed_pct mean" in out and "PASS" in out and out.count("FAIL") == 2
    aug = [line for line in out.splitlines() if " aug " in line]
    assert any("footprint_removed_pct mean" in line and line.endswith("Full 50.0") for line in aug)
    assert any("obstacle touched" in line and line.endswith("Full 1/1") for line in aug)
    assert not any("PASS" in line or "FAIL" in line for line in aug)
    assert "twin real-time factor 2.0" in out


def test_the_report_is_written_from_the_records_on_file(repo, tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    with (runs / "runs.jsonl").open("w") as f:
        for s in (1, 2):
            f.write(json.dumps(record("scrape_target", "full", s, 100.0, 80.0)) + "\n")
    proc = subprocess.run([sys.executable, str(repo / "tools" / "scrape_study.py"), "--goals", "scrape_target",
                           "--variants", "full", "--seeds", "2", "--runs-dir", str(runs), "--out",
                           str(tmp_path / "scraping_study"), "--report-only"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    md = (tmp_path / "scraping_study.md").read_text()
    assert "| scrape_target | full | 100.0 ± 0.0 (100.0) | 80.0 ± 0.0 (80.0) | 0/2 (0.00) | 0/2 |" in md
    assert (tmp_path / "scraping_study.png").stat().st_size > 0
    assert "footprint_removed_pct mean" in proc.stdout


@pytest.mark.parametrize("args, message", [
    (["--goals", "no_such_goal"], "goal no_such_goal: no such goal file"),
    (["--variants", "shiny"], "variant 'shiny'"),
    (["--set", "runtime.no_such_key=1"], "no_such_key"),
])
def test_bad_input_is_refused_in_one_line_before_any_run(tmp_path, args, message):
    assert_study_refuses("scrape_study", tmp_path, args, message)
