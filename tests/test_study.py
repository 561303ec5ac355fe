"""Goal families and the servoing study's bookkeeping (the runs themselves are ecs-runtime's, tested elsewhere)."""
import json

import numpy as np
import pytest

from conftest import assert_study_refuses
from ecs_runtime.config import EcsConfig, load_config
from ecs_runtime.planning.goals import GoalLimits, load_goal
from ecs_twin import goal_families as gf
from ecs_twin import study


@pytest.fixture(scope="module")
def limits():
    return GoalLimits.of(load_config(EcsConfig))


@pytest.mark.parametrize("name", sorted(gf.PAPER))
def test_the_paper_goals_are_family_members_at_8_cm(repo, name):
    family, params = gf.PAPER[name]
    made = np.array(gf.goal_document(name, family, params, 0.08)["lines"])
    shipped = np.array(json.loads((repo / "goals" / f"{name}.json").read_text())["lines"])
    np.testing.assert_allclose(made, shipped, atol=1e-9)


def test_a_narrower_tool_gets_the_same_goal_at_its_width():
    family, params = gf.PAPER["tilt"]
    wide = np.array(gf.goal_document("tilt", family, params, 0.08)["lines"])
    narrow = np.array(gf.goal_document("tilt", family, params, 0.06)["lines"])
    np.testing.assert_allclose(np.linalg.norm(narrow[0, 1] - narrow[0, 0]), 0.06)  # the full edge ...
    np.testing.assert_allclose(narrow[-1, :, 1], [-0.03, -0.015], atol=1e-12)  # ... to a quarter at the same corner
    np.testing.assert_allclose(wide[-1, :, 1], [-0.04, -0.02], atol=1e-12)
    np.testing.assert_allclose(narrow.mean(axis=1)[:, 0], wide.mean(axis=1)[:, 0])  # the same travel


def test_lines_lie_across_the_heading():
    st = gf.FAMILIES["s_path"].build(gf.FAMILIES["s_path"].nominal)
    lines = gf.lines_for_width(st, 0.08)
    along = lines[:, 1, :2] - lines[:, 0, :2]
    forward = np.stack([np.cos(st.heading), np.sin(st.heading)], 1)
    np.testing.assert_allclose(np.sum(along * forward, axis=1), 0.0, atol=1e-12)
    s = np.arange(len(st.heading)) * gf.STATION_SPACING_M  # the heading is the S's: 30 deg * sin(2 pi s / 10 cm)
    np.testing.assert_allclose(np.degrees(st.heading), 30.0 * np.sin(2 * np.pi * s / 0.10), atol=1e-9)
    steps = np.linalg.norm(np.diff(st.center, axis=0), axis=1)
    np.testing.assert_allclose(steps, gf.STATION_SPACING_M, rtol=0.05)  # stations a centimetre of travel apart


@pytest.mark.parametrize("family", sorted(gf.FAMILIES))
def test_nominal_and_drawn_instances_are_valid_goals_for_every_shipped_width(tmp_path, limits, family):
    rng = np.random.default_rng(7)
    for k, params in enumerate([gf.FAMILIES[family].nominal] + [gf.draw(family, rng) for _ in range(20)]):
        for width in (0.06, 0.08, 0.10):
            path = gf.write_goal(tmp_path / f"{family}_{k}_{width}.json",
                                 gf.goal_document(f"{family}_{k}", family, params, width))
            goal = load_goal(path, limits)
            spans = gf.FAMILIES[family].build(params).span
            assert np.all(spans[:, 0] < spans[:, 1]) and np.all(np.abs(spans) <= 0.5 + 1e-12)
            assert len(goal.lines) >= 6


def test_shipped_family_instances_are_the_nominal_ones(repo, limits):
    folder = repo / "goals" / "families"
    assert sorted(p.stem for p in folder.glob("*.json")) == sorted(gf.FAMILIES)
    for family, f in gf.FAMILIES.items():
        shipped = load_goal(folder / f"{family}.json", limits)
        made = gf.goal_document(family, family, f.nominal, 0.08)
        np.testing.assert_allclose(shipped.lines, np.array(made["lines"]), atol=1e-9)


def test_goal_specs_sets_names_draws_and_errors():
    specs = study.goal_specs(["paper"])
    assert [s.name for s in specs] == list(gf.PAPER)
    drawn = study.goal_specs(["narrow_fast", "tilt"], draws=3, seed=1)
    assert [s.name for s in drawn] == ["narrow_fast", "tilt", "narrow_fast_draw1", "narrow_fast_draw2",
                                       "narrow_fast_draw3"]
    assert drawn[2].params != drawn[3].params
    assert study.goal_specs(["narrow_fast"], 2, seed=1) == study.goal_specs(["narrow_fast"], 2, seed=1)
    with pytest.raises(study.StudyError, match="'zigzag': not a goal set"):
        study.goal_specs(["zigzag"])


def test_variants_by_name_or_by_config():
    assert study.parse_variant("rigid") == ("rigid", ("runtime.model.kind=rigid",))
    assert study.parse_variant("k256:runtime.mppi.num_samples=256;runtime.mppi.noise_sigma=[0.1, 0.2]") == (
        "k256", ("runtime.mppi.num_samples=256", "runtime.mppi.noise_sigma=[0.1, 0.2]"))
    with pytest.raises(study.StudyError, match="not one of"):
        study.parse_variant("fancy")
    with pytest.raises(study.StudyError, match="NAME:key=value"):
        study.parse_variant("x:nonsense")


def record(goal, tool, variant, seed, reason="goal reached", iou=0.9):
    return {"goal": goal, "tool": tool, "variant": variant, "seed": seed, "exit_reason": reason, "iou": iou,
            "steps": 10, "twin_time_s": 20.0, "wall_s": 30.0, "line": f"ecs-runtime: {reason}", "rc": 0}


def test_resume_skips_runs_on_record_and_a_cut_record_is_redone(tmp_path):
    specs = study.goal_specs(["straight", "tilt"])
    (tmp_path / "runs.jsonl").write_text(json.dumps(record("straight", "train_a", "full", 1)) + "\n"
                                         + '{"goal": "tilt", "tool": "tr')  # killed mid-write
    done = {(r["goal"], r["tool"], r["variant"], r["seed"]) for r in study.load_records(tmp_path / "runs.jsonl")}
    jobs = study.plan_jobs(specs, ["train_a"], ["full"], [1, 2], done)
    assert [j.key for j in jobs] == [("straight", "train_a", "full", 2), ("tilt", "train_a", "full", 1),
                                     ("tilt", "train_a", "full", 2)]


def test_resume_redoes_runs_that_gave_no_outcome_and_keeps_failed_ones(tmp_path):
    specs = study.goal_specs(["straight"])
    records = [record("straight", "train_a", "full", 1, "no run", None),  # the runtime wrote no summary
               record("straight", "train_a", "full", 2, "disk", 0.9),  # its log could not be written
               record("straight", "train_a", "full", 3, "max steps", 0.4)]  # an outcome: a failed run
    jobs = study.plan_jobs(specs, ["train_a"], ["full"], [1, 2, 3], study.done_keys(records))
    assert [j.seed for j in jobs] == [1, 2]


def test_a_full_disk_starts_no_run_and_says_so(tmp_path, monkeypatch):
    monkeypatch.setattr(study, "MIN_FREE_BYTES", 1 << 62)  # more than any disk has free
    monkeypatch.setattr(study, "run_job", lambda *a, **k: pytest.fail("a run was started"))
    lines = []
    jobs = study.plan_jobs(study.goal_specs(["straight"]), ["train_a"], ["full"], [1, 2, 3])
    done = study.run_study(jobs, {}, tmp_path, {"full": ()}, 2, log=lines.append)
    assert done == [] and not (tmp_path / "runs.jsonl").exists()
    assert len(lines) == 1 and "MB free in" in lines[0] and "run the study again" in lines[0]


def test_summary_counts_failed_runs_as_failed_and_keeps_their_iou():
    rows = study.summarise([record("tilt", "unseen", "full", 1, iou=0.8),
                            record("tilt", "unseen", "full", 2, "max steps", 0.4),
                            record("tilt", "unseen", "full", 3, "bridge fault", None),
                            record("tilt", "unseen", "rigid", 1, iou=0.5)])
    full = next(r for r in rows if r["variant"] == "full")
    assert (full["runs"], full["succeeded"]) == (3, 1)
    assert full["iou_mean"] == pytest.approx((0.8 + 0.4 + 0.0) / 3, abs=1e-4)
    assert full["iou_min"] == 0.0
    assert full["exit_reasons"] == {"goal reached": 1, "max steps": 1, "bridge fault": 1}


def test_outputs_name_every_failed_run_and_draw_the_figure(tmp_path):
    records = [record(g, t, v, s, "max steps" if (g, s) == ("tilt", 2) else "goal reached", 0.5 + 0.1 * s)
               for g in ("straight", "tilt") for t in ("train_a", "unseen") for v in ("full", "rigid")
               for s in (1, 2)]
    paths = study.write_outputs(records, tmp_path / "servoing_study", "tools/servo_study.py", {"k": "v"})
    assert [p.suffix for p in paths] == [".json", ".md", ".png"]
    md = (tmp_path / "servoing_study.md").read_text()
    assert md.count("max steps — ") == 4  # tilt seed 2, for each tool and variant
    assert "| tilt | 0.650 ± 0.050 (0.600) 1/2 |" in md
    data = json.loads((tmp_path / "servoing_study.json").read_text())
    assert len(data["runs"]) == 16 and len(data["table"]) == 8
    assert (tmp_path / "servoing_study.png").stat().st_size > 10_000


def test_tool_files_are_named_by_their_stem_and_get_goals_at_their_width(tmp_path):
    tool = tmp_path / "heldout_s9_00.json"
    data = json.loads((study.Path(study.__file__).parents[1] / "ecs_runtime" / "spatulas" / "unseen.json").read_text())
    tool.write_text(json.dumps({**data, "name": "heldout_s9_00", "width_m": 0.07}))
    paths = study.write_goals(study.goal_specs(["straight"]), [str(tool), "train_a"], tmp_path / "study", 0.0)
    lines = np.array(json.loads(paths["straight", str(tool)].read_text())["lines"])
    assert paths["straight", str(tool)].parent.name == "heldout_s9_00"
    np.testing.assert_allclose(np.linalg.norm(lines[0, 1] - lines[0, 0]), 0.07)
    rows = study.summarise([record("straight", str(tool), "full", 1)])
    assert rows[0]["tool"] == "heldout_s9_00"
    with pytest.raises(study.StudyError, match="share the name"):
        study.write_goals(study.goal_specs(["straight"]), [str(tool), str(tmp_path / "x" / tool.name)], tmp_path, 0)


@pytest.mark.parametrize("args, message", [
    (["--variant", "x:runtime.mppi.noise_correlation=1.5"], "variant 'x': runtime.mppi: noise_correlation"),
    (["--variant", "x:runtime.mppi.nope=1"], "variant 'x': unknown key 'runtime.mppi.nope'"),
    (["--goals", "zigzag"], "'zigzag': not a goal set"),
    (["--tools", "no_such_tool"], "no_such_tool"),
    (["--seeds", "0"], "--seeds must be >= 1"),
])
def test_the_study_command_refuses_bad_input_in_one_line_before_any_run(tmp_path, args, message):
    assert_study_refuses("servo_study", tmp_path, args, message)


def test_progress_is_a_bar_on_a_terminal_and_lines_otherwise(monkeypatch, capsys):
    import io
    import sys

    bar, progress = study.progress_bar(3, "study")  # pytest's captured stderr is no terminal
    assert progress is None and bar.disable  # run_study prints its lines instead
    bar.close()

    class Terminal(io.StringIO):
        def isatty(self):
            return True
    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    bar, progress = study.progress_bar(2, "study")
    with bar:
        progress(record("tilt", "train_a", "full", 1))
        progress(record("tilt", "train_a", "full", 2, "max steps", 0.4))
    assert "2/2" in term.getvalue() and "1 failed" in term.getvalue()  # the bar, on the terminal
    assert "tilt train_a full seed 2: max steps" in capsys.readouterr().out  # a failed run, named above it


def test_a_run_is_read_from_its_result_line_and_summary(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "summary.json").write_text(json.dumps({"exit_reason": "goal reached", "iou": 0.9}))
    out = f"log line\necs-runtime: g: done; summary {tmp_path / 'run' / 'summary.json'}; picture x.png\n"
    line, summary, run_dir = study.run_result(out)
    assert line.startswith("ecs-runtime: g: done") and summary["iou"] == 0.9 and run_dir == tmp_path / "run"
    assert study.run_result("Traceback ...\nValueError: boom") == ("Traceback ...\nValueError: boom", {}, None)


def git_repo(path):
    import subprocess
    path.mkdir()
    run = lambda *a: subprocess.run(["git", "-C", str(path), *a], check=True, capture_output=True)  # noqa: E731
    run("init", "-q")
    (path / "ecs_runtime").mkdir()
    (path / "docs").mkdir()
    (path / "ecs_runtime" / "cost.py").write_text("weight = 1.0\n")
    (path / "docs" / "servoing_study.md").write_text("old report\n")
    run("add", ".")
    run("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "one")
    return path


def test_the_source_is_the_commit_and_its_edits_but_not_the_reports(tmp_path):
    repo = git_repo(tmp_path / "repo")
    clean = study.source_state(repo)
    assert len(clean.commit) == 40 and clean.edits == ()
    (repo / "docs" / "servoing_study.md").write_text("a new report\n")  # what a resumed study rewrites
    assert study.source_state(repo) == clean
    (repo / "ecs_runtime" / "cost.py").write_text("weight = 2.0\n")
    edited = study.source_state(repo)
    assert edited.commit == clean.commit and edited.edits == ("ecs_runtime/cost.py",)
    assert edited.fingerprint != clean.fingerprint and "1 uncommitted edits" in edited.label
    (repo / "ecs_runtime" / "cost.py").write_text("weight = 3.0\n")  # another edit of the same file
    assert study.source_state(repo).fingerprint not in (clean.fingerprint, edited.fingerprint)
    assert study.source_state(tmp_path).commit == "unknown"  # no checkout: an installed copy


def test_a_study_refuses_uncommitted_edits_and_another_trees_runs(tmp_path):
    here = study.Source("a" * 40, (), "f1")
    edited = study.Source("a" * 40, ("ecs_runtime/cost.py",), "f2")
    with pytest.raises(study.StudyError, match=r"uncommitted edits \(ecs_runtime/cost.py\).*--allow-dirty"):
        study.open_records(tmp_path, edited)
    assert study.open_records(tmp_path, edited, allow_dirty=True) == []
    mine = {**record("straight", "train_a", "full", 1), "source": here.record()}
    theirs = {**record("straight", "train_a", "full", 2), "source": study.Source("b" * 40, (), "f3").record()}
    unstamped = record("tilt", "train_a", "full", 1)  # a record from before records named their tree
    (tmp_path / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in (mine, theirs, unstamped)))
    with pytest.raises(study.StudyError, match=r"2 of its 3 runs were made at another tree \(1 at bbbbbbbbbbbb; 1 at "
                                               r"a tree not on record\), not at aaaaaaaaaaaa.*--mixed-sources"):
        study.open_records(tmp_path, here)
    assert len(study.open_records(tmp_path, here, mixed_sources=True)) == 3
    assert study.sources([mine, theirs, unstamped]) == {"aaaaaaaaaaaa": 1, "bbbbbbbbbbbb": 1,
                                                          "a tree not on record": 1}


def test_runs_name_their_tree_and_none_starts_once_the_tree_changed(tmp_path, monkeypatch):
    start = study.Source("a" * 40, (), "f1")
    states = iter([start, start, study.Source("a" * 40, ("ecs_twin/study.py",), "f2")])
    monkeypatch.setattr(study, "source_state", lambda repo=None: next(states))
    started = []
    monkeypatch.setattr(study, "run_job", lambda job, *a, **k: started.append(job) or record(*job.key))
    lines = []
    jobs = study.plan_jobs(study.goal_specs(["straight"]), ["train_a"], ["full"], [1, 2, 3, 4])
    done = study.run_study(jobs, {("straight", "train_a"): tmp_path / "g.json"}, tmp_path, {"full": ()}, 1,
                           log=lines.append, source=start)
    assert [j.seed for j in started] == [1, 2]  # the third found the tree edited, the fourth was not tried
    assert [r["source"] for r in done] == [start.record()] * 2
    assert [r["source"]["fingerprint"] for r in study.load_records(tmp_path / "runs.jsonl")] == ["f1", "f1"]
    said = [line for line in lines if "no more runs started" in line]
    assert len(said) == 1 and "the checkout changed while the study ran" in said[0] and "2 left" in said[0]


@pytest.mark.parametrize("tool", ["servo_study", "scrape_study"])
def test_the_study_commands_will_not_resume_another_trees_runs(tmp_path, tool):
    import subprocess
    import sys
    theirs = {**record("straight", "train_a", "full", 1), "source": study.Source("b" * 40, (), "f").record()}
    (tmp_path / "runs.jsonl").write_text(json.dumps(theirs) + "\n")
    proc = subprocess.run([sys.executable, str(study.REPO / "tools" / f"{tool}.py"), "--runs-dir", str(tmp_path),
                           "--out", str(tmp_path / "report"), "--allow-dirty"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "1 of its 1 runs were made at another tree (1 at bbbbbbbbbbbb)" in proc.stderr
    assert (tmp_path / "runs.jsonl").read_text() == json.dumps(theirs) + "\n"  # nothing on record is lost


def test_a_tool_other_than_the_calibrations_gets_its_own_ft_calibration(tmp_path):
    """collect.py calibrated F/T for each tool, the study ran every tool on train_a's calibration: the unseen tool's
    wrenches carried 30 g and 3 cm of centre of mass that were not there, and the learned contact sat 2 cm along the
    blade from the measured one. Each tool now runs on a calibration made with it, once per runs folder."""
    from ecs_runtime.calibration.files import ft_tool, load_ft
    assert study.tool_ft_calibration("train_a", tmp_path) == ()  # the configured calibration is train_a's
    (override,) = study.tool_ft_calibration("unseen", tmp_path)
    path = tmp_path.resolve() / "calib" / "ft_unseen.toml"
    assert override == f'calibration.ft_file="{path}"'
    assert ft_tool(path) == "unseen"
    calib = load_ft(path)
    assert calib.tool_mass_kg == pytest.approx(0.17, abs=0.002)  # ecs_runtime/spatulas/unseen.json: 0.17 kg
    assert calib.tool_com_m[2] > 0.1  # train_a's is 0.088 m: the longer tool's centre is further out
    made = path.stat().st_mtime_ns
    assert study.tool_ft_calibration("unseen", tmp_path) == (override,) and path.stat().st_mtime_ns == made
    assert study.tool_ft_calibration("unseen", tmp_path, ('calibration.ft_file="/x/ft.toml"',)) == ()
