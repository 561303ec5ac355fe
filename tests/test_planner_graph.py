"""The planner graph (ecs_train.planner): the rollout graph less the wrench head, its precision checked against fp32
on recorded states and written into the model's metadata; the runtime sends MPPI's samples through it."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ecs_runtime import se3
from ecs_runtime.config import EcsConfig, load_config
from ecs_runtime.model import metadata as md
from ecs_runtime.model.base import ModelInput
from ecs_runtime.model.onnx_model import OnnxContactModel
from ecs_runtime.planning.report import write_planner_inputs
from ecs_train.planner import Limits, PlannerCheckError, make_planner

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "ecs_runtime" / "models" / "full"


@pytest.fixture
def model_dir(tmp_path):
    out = tmp_path / "model"
    shutil.copytree(SHIPPED, out)
    for old in out.glob("planner_T*.onnx"):  # built from the rollout graphs here, whatever is shipped
        old.unlink()
    meta = json.loads((out / "metadata.json").read_text())
    meta.pop("planner", None)
    (out / "metadata.json").write_text(json.dumps(meta))
    return out


@pytest.fixture
def config():
    return load_config(EcsConfig, None, ["runtime.mppi.num_samples=64"])


def recorded_states(path: Path, config, count: int = 2) -> Path:
    """planner_inputs.npz as a run writes it: a blade-like cloud in the EE frame above the table, goals below it."""
    rng = np.random.default_rng(3)
    T = config.runtime.mppi.horizon
    rows = []
    for i in range(count):
        cloud = np.column_stack([rng.uniform(-0.04, 0.04, 1024), rng.uniform(-0.01, 0.01, 1024),
                                 rng.uniform(0.18, 0.26, 1024)])
        T0 = se3.make_pose(se3.rotvec_to_matrix([np.pi, 0.0, 0.0]), [0.5 + 0.01 * i, 0.0, 0.25])
        goals = np.array([[[0.51 + 0.01 * (i + t), -0.04, 0.0], [0.51 + 0.01 * (i + t), 0.04, 0.0]]
                          for t in range(T)])
        pivot = np.array([0.0, 0.0, 0.27])  # the blade's contact below the flange: where the samples turn
        line_offset = np.array([0.0, 0.0, 0.01 * (i % 2)])  # the runtime's line anchor, on some of the states
        rows.append((cloud.astype(np.float32), rng.normal(0, 0.5, (4, 6)), T0, goals, np.zeros((T, 6)), pivot,
                     line_offset, np.zeros(6)))
    write_planner_inputs(path, rows)
    return path


def test_the_fp32_planner_graph_computes_what_the_rollout_graph_does_without_the_wrench(model_dir, config):
    planner = make_planner(model_dir, config, precision="fp32", repeats=1, log=lambda _: None)
    meta = md.read_metadata(model_dir / "metadata.json")
    assert meta.planner == planner and planner.precision == "fp32"
    assert sorted(planner.graphs) == sorted(meta.rollouts) and planner.check["states"] == 0
    for T in planner.graphs:
        model = OnnxContactModel(model_dir, T, 1024)
        assert model.planner_session is not None and model.planner_precision == "fp32"
        names = [o.name for o in model.planner_session.get_outputs()]
        assert names == list(md.PLANNER_OUTPUTS)  # the wrench head is gone from the graph, not only unread
        state = model.encode(ModelInput(np.random.default_rng(0).normal(0, 0.05, (1024, 3)), np.zeros((4, 6)),
                                        np.eye(4)))
        actions = np.random.default_rng(1).normal(0, 0.01, (32, T, 6))
        full, planned = model.rollout(state, actions), model.plan_rollout(state, actions)
        for field in ("probability", "line_ee", "offset"):
            np.testing.assert_array_equal(getattr(planned, field), getattr(full, field))
        assert np.isnan(planned.wrench).all() and np.isfinite(full.wrench).all()
        assert OnnxContactModel(model_dir, T, 1024, planner_graph=False).planner_session is None


def test_reduced_precisions_are_checked_on_recorded_states_and_the_figures_kept(model_dir, config, tmp_path):
    states = recorded_states(tmp_path / "planner_inputs.npz", config)
    planner = make_planner(model_dir, config, [states], repeats=1, max_states=2, log=lambda _: None)
    assert planner.check["states"] == 2
    for T, by_precision in planner.check["by_horizon"].items():
        assert set(by_precision) == {"rollout graph", *md.PRECISIONS}
        for name in md.PRECISIONS:
            figures = by_precision[name]
            assert figures["ms_per_batch"] > 0 and figures["line_mm_mean"] >= 0
            assert {"first_action_mm_median", "first_action_mrad_median"} <= set(figures)
        assert by_precision["fp32"]["line_mm_max"] == 0.0 and by_precision["fp32"]["first_action_mm_max"] == 0.0
        assert by_precision["int8"]["line_mm_max"] > 0.0  # quantised: close, not equal
        chosen = by_precision[planner.precision]
        assert chosen["first_action_mm_median"] <= Limits.first_action_mm
    kept = sorted(p.name for p in model_dir.glob("planner_T*.onnx"))
    assert kept == sorted(g.file for g in planner.graphs.values())  # the other candidates' graphs are removed


def test_a_precision_outside_the_limits_is_refused_naming_its_figures(model_dir, config, tmp_path):
    states = recorded_states(tmp_path / "planner_inputs.npz", config)
    before = (model_dir / "metadata.json").read_text()
    with pytest.raises(PlannerCheckError, match=r"int8 moves MPPI's first action by .* mm / .* mrad \(median\), "
                                                r"over the limits -1.0 mm"):
        make_planner(model_dir, config, [states], precision="int8", limits=Limits(-1.0, -1.0), repeats=1,
                     max_states=2, log=lambda _: None)
    assert (model_dir / "metadata.json").read_text() == before


def test_recorded_states_that_cannot_be_used_are_named(model_dir, config, tmp_path):
    other = tmp_path / "other.npz"
    np.savez(other, cloud=np.zeros(3))
    with pytest.raises(PlannerCheckError, match="other.npz: not a planner_inputs file"):
        make_planner(model_dir, config, [other], log=lambda _: None)
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"not a zip")
    with pytest.raises(PlannerCheckError, match="broken.npz: cannot read recorded planner inputs"):
        make_planner(model_dir, config, [broken], log=lambda _: None)
    other_model = tmp_path / "512_points.npz"
    states = recorded_states(tmp_path / "planner_inputs.npz", config)
    with np.load(states) as d:
        np.savez(other_model, **{k: (d[k][:, :512] if k == "cloud_ee" else d[k]) for k in d.files})
    with pytest.raises(PlannerCheckError, match=r"512_points.npz: cloud_ee has shape \[2, 512, 3\], expected "
                                                r"\[2, 1024, 3\]"):
        make_planner(model_dir, config, [other_model], log=lambda _: None)
    with pytest.raises(PlannerCheckError, match="int8 needs recorded states"):
        make_planner(model_dir, config, precision="int8", log=lambda _: None)


def test_the_runtime_refuses_a_planner_section_it_cannot_use(model_dir, config):
    make_planner(model_dir, config, precision="fp32", repeats=1, log=lambda _: None)
    meta = json.loads((model_dir / "metadata.json").read_text())
    meta["planner"]["precision"] = "fp8"
    (model_dir / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(md.ModelMetadataError, match="planner.precision: 'fp8'"):
        OnnxContactModel(model_dir, 3, 1024)
    meta["planner"]["precision"] = "fp32"
    meta["planner"]["graphs"]["3"]["outputs"] = {"contact_probability": [-1, 3]}
    (model_dir / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(md.ModelMetadataError, match=r"planner.graphs.3.outputs: expected names"):
        OnnxContactModel(model_dir, 3, 1024)


def test_the_command_says_what_is_wrong_in_one_line(model_dir, tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "make_planner.py"), "--model", str(model_dir),
                           "--inputs", str(tmp_path / "missing.npz")], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "missing.npz: cannot read recorded planner inputs" in proc.stderr
