"""The learned model's pipeline on a tiny synthetic data set (seconds): training, checkpoint resume, ONNX export,
torch/onnxruntime parity, metadata checks; plus the rigid baseline and the evaluation metrics with known numbers."""
import json
import shutil

import numpy as np
import pytest
import torch

from conftest import REPO
from ecs_runtime import se3
from ecs_runtime.config import load_config
from ecs_runtime.model.base import ModelInput
from ecs_runtime.model.metadata import ModelMetadataError
from ecs_runtime.model.onnx_model import OnnxContactModel
from ecs_runtime.model.rigid import RigidContactModel
from ecs_runtime.spatula import load_spatula
from ecs_train.config import TrainConfig, variant_path
from ecs_train.data import fit_normalization, load_split
from ecs_train.evaluate import score
from ecs_train.export import export_model
from ecs_train.network import ContactDynamics
from ecs_train.train import Trainer

P = 64
CLOUD = {"box_min_m": [-0.4, -0.4, -0.2], "box_max_m": [0.4, 0.4, 0.6], "num_points": P, "voxel_m": 0.005}


def write_dataset(root, num_traj=3, steps=8, seed=0):
    rng = np.random.default_rng(seed)
    for split in ("train", "val", "test"):
        (root / split).mkdir(parents=True)
        for i in range(num_traj):
            contact = rng.random(steps) < 0.5
            line = rng.normal(0, 0.02, (steps, 2, 3)) + [0.03, 0, 0.27]
            np.savez(root / split / f"train_a_traj_{i:06d}.npz",
                     cloud=rng.normal(0, 0.1, (steps, P, 3)).astype(np.float32),
                     wrench=rng.normal(0, 1, (steps, 4, 6)), action=rng.normal(0, 0.005, (steps, 6)),
                     offset=rng.normal(0, 0.001, (steps, 6)), contact=contact,
                     line=np.where(contact[:, None, None], line, 0.0), label_wrench=rng.normal(0, 1, (steps, 6)),
                     T_world_ee=np.tile(np.eye(4), (steps, 1, 1)), truth_contact=contact,
                     truth_line_world=line, num_steps=np.int64(steps))
    (root / "manifest.json").write_text(json.dumps({"cloud": CLOUD, "horizon": 3}))


def tiny_config(tmp_path, variant="full", epochs=2):
    return load_config(TrainConfig, variant_path(variant), [
        f'out_dir="{tmp_path / "out"}"', "optim.batch_size=4", f"optim.max_epochs={epochs}",
        "optim.train_points=32", "optim.threads=1"])


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("model")
    write_dataset(tmp / "data")
    cfg = tiny_config(tmp)
    train = load_split(tmp / "data", "train", 3)
    val = load_split(tmp / "data", "val", 3)
    norm = fit_normalization(train)
    logs = []
    net = Trainer(cfg, train, val, norm, tmp / "out" / "full", log=logs.append).run()
    export_model(net, tmp / "model", variant="full", num_points=P, trained_horizon=3, horizons=(3, 5),
                 normalization=norm, cloud=CLOUD, manifest_sha256="0" * 64)
    return {"tmp": tmp, "cfg": cfg, "net": net, "norm": norm, "train": train, "val": val, "logs": logs}


def test_smoke_training_runs_every_epoch_and_checkpoints(trained):
    history = json.loads((trained["tmp"] / "out/full/history.json").read_text())
    assert len(history) == 2 and all(np.isfinite(h["val_loss"]) for h in history)
    assert (trained["tmp"] / "out/full/checkpoint.pt").exists()


def test_training_resumes_from_its_checkpoint(trained, tmp_path):
    shutil.copytree(trained["tmp"] / "out", tmp_path / "out")
    cfg = tiny_config(tmp_path, epochs=3)  # one more epoch than the finished run: resume, not restart
    first = torch.load(tmp_path / "out/full/checkpoint.pt", weights_only=False)
    first["config"] = __import__("dataclasses").asdict(cfg)
    first["state"]["done"] = False
    torch.save(first, tmp_path / "out/full/checkpoint.pt")
    logs = []
    Trainer(cfg, trained["train"], trained["val"], trained["norm"], tmp_path / "out/full", log=logs.append).run()
    assert logs[0].startswith("resuming full at epoch 2")
    assert [h["epoch"] for h in json.loads((tmp_path / "out/full/history.json").read_text())] == [0, 1, 2]


def test_export_only_takes_the_best_weights_of_the_checkpoint(trained):
    again = Trainer(trained["cfg"], trained["train"], trained["val"], trained["norm"], trained["tmp"] / "out/full",
                    log=lambda s: None).best()
    x = torch.zeros(1, 128)
    with torch.no_grad():
        assert torch.equal(again.decode(x).line, trained["net"].decode(x).line)


def test_a_checkpoint_from_another_config_is_refused(trained, tmp_path):
    shutil.copytree(trained["tmp"] / "out", tmp_path / "out")
    cfg = load_config(TrainConfig, variant_path("full"), [f'out_dir="{tmp_path / "out"}"', "optim.batch_size=8"])
    with pytest.raises(SystemExit, match="different config"):
        Trainer(cfg, trained["train"], trained["val"], trained["norm"], tmp_path / "out/full")


def test_torch_and_onnxruntime_agree(trained):
    net, norm = trained["net"], trained["norm"]
    model = OnnxContactModel(trained["tmp"] / "model", horizon=5, num_points=P)
    rng = np.random.default_rng(1)
    cloud = rng.normal(0, 0.1, (7, P, 3))
    wrench = rng.normal(0, 1, (7, 4, 6))
    actions = rng.normal(0, 0.005, (7, 5, 6))
    z, f0 = model.encode_batch(cloud, wrench)
    roll = model.rollout_batch(z, actions)
    with torch.no_grad():
        tz = net.encode(torch.from_numpy(norm.cloud(cloud)), torch.from_numpy(norm.wrench_history(wrench)))
        latents, offsets = net.rollout(tz, torch.from_numpy(norm.action(actions)))
        f = net.decode(torch.stack(latents, 1))
    assert np.abs(z - tz.numpy()).max() < 1e-4
    assert np.abs(roll.probability - torch.sigmoid(f.logit).numpy()).max() < 1e-4
    assert np.abs(roll.line_ee - norm.line_out(f.line.numpy()).reshape(7, 5, 2, 3)).max() < 1e-4
    assert np.abs(roll.wrench - norm.wrench_out(f.wrench.numpy())).max() < 1e-4
    assert np.abs(roll.offset - norm.offset_out(torch.stack(offsets, 1).numpy())).max() < 1e-4


def test_the_no_offset_variant_has_no_offset_head(tmp_path):
    write_dataset(tmp_path / "data")
    cfg = tiny_config(tmp_path, "no_offset", epochs=1)
    train = load_split(tmp_path / "data", "train", 3)
    net = Trainer(cfg, train, load_split(tmp_path / "data", "val", 3), fit_normalization(train),
                  tmp_path / "out/no_offset", log=lambda s: None).run()
    assert net.offset_head is None
    export_model(net, tmp_path / "m", variant="no_offset", num_points=P, trained_horizon=3, horizons=(3,),
                 normalization=fit_normalization(train), cloud=CLOUD, manifest_sha256="0")
    roll = OnnxContactModel(tmp_path / "m", 3, P).rollout_batch(np.zeros(128), np.zeros((2, 3, 6)))
    assert np.all(roll.offset == 0)


@pytest.mark.parametrize("residual", [True, False])
def test_residual_dynamics_adds_the_step_to_the_latent(residual):
    cfg = load_config(TrainConfig, variant_path("full"), [f"network.residual_dynamics={str(residual).lower()}"])
    net = ContactDynamics(cfg.network)
    z, action = torch.randn(5, cfg.network.latent_size), torch.randn(5, 6)
    q = torch.cat([z, net.action_mlp(action)], dim=-1)
    z_next, _ = net.step(z, action)
    torch.testing.assert_close(z_next, net.next_latent(q) + (z if residual else 0))


def test_the_vision_only_encoder_takes_no_wrench(tmp_path):
    write_dataset(tmp_path / "data")
    cfg = tiny_config(tmp_path, "vision_only", epochs=1)
    train = load_split(tmp_path / "data", "train", 3)
    norm = fit_normalization(train)
    net = Trainer(cfg, train, load_split(tmp_path / "data", "val", 3), norm, tmp_path / "out/vision_only",
                  log=lambda s: None).run()
    export_model(net, tmp_path / "m", variant="vision_only", num_points=P, trained_horizon=3, horizons=(3,),
                 normalization=norm, cloud=CLOUD, manifest_sha256="0")
    model = OnnxContactModel(tmp_path / "m", 3, P)
    cloud = np.random.default_rng(0).normal(0, 0.1, (2, P, 3))
    z1, _ = model.encode_batch(cloud, np.zeros((2, 4, 6)))
    z2, _ = model.encode_batch(cloud, np.ones((2, 4, 6)))
    assert list(model.meta.encoder.inputs) == ["cloud"] and np.array_equal(z1, z2)


def _broken_copy(trained, tmp_path, edit):
    d = tmp_path / "model"
    shutil.copytree(trained["tmp"] / "model", d)
    meta = json.loads((d / "metadata.json").read_text())
    edit(meta)
    (d / "metadata.json").write_text(json.dumps(meta))
    return d


@pytest.mark.parametrize("edit, kwargs, message", [
    (lambda m: m["encoder"]["inputs"].update(cloud=[-1, 128, 3]), {}, "cloud has shape"),
    (lambda m: None, {"num_points": 1024}, "trained on 64 points"),
    (lambda m: None, {"horizon": 4}, "no rollout graph for horizon T = 4"),
    (lambda m: m["encoder"]["outputs"].pop("ee_wrench"), {}, "encoder.outputs: expected names"),
    (lambda m: m["normalization"]["wrench_std"].__setitem__(3, 0.0), {}, "wrench_std: standard deviations"),
    (lambda m: m["normalization"].pop("line_mean"), {}, "missing 'line_mean'"),
    (lambda m: m.update(format="other/2"), {}, "format 'other/2'"),
    (lambda m: m.update(wrench_history=3), {}, "wrench_history 3"),
    (lambda m: m["rollouts"]["3"].update(file="missing.onnx"), {}, "missing.onnx: cannot load"),
    (lambda m: m["cloud"].update(voxel_m=0.01), {"cloud_settings": {"voxel_m": 0.005}}, "cloud voxel_m"),
])
def test_a_mismatched_model_is_refused_with_the_mismatch_named(trained, tmp_path, edit, kwargs, message):
    d = _broken_copy(trained, tmp_path, edit)
    args = {"horizon": 3, "num_points": P} | kwargs
    with pytest.raises(ModelMetadataError, match=message.replace("(", r"\(")):
        OnnxContactModel(d, **args)


def test_missing_metadata_is_named(tmp_path):
    with pytest.raises(ModelMetadataError, match="metadata not found"):
        OnnxContactModel(tmp_path, 3, P)


def test_the_shipped_model_loads_with_the_runtime_defaults():
    from ecs_runtime.config import EcsConfig
    cfg = load_config(EcsConfig)
    model = OnnxContactModel(REPO / "ecs_runtime/models/full", 3, cfg.dataset.cloud.num_points)
    assert model.meta.dataset_manifest_sha256 and model.meta.evaluation
    state = model.encode(ModelInput(np.zeros((cfg.dataset.cloud.num_points, 3)), np.zeros((4, 6)), np.eye(4)))
    roll = model.rollout(state, np.zeros((4, 3, 6)))
    assert np.all(np.isfinite(roll.line_ee)) and roll.probability.shape == (4, 3)


# --- rigid baseline ------------------------------------------------------------------------------------------------

def flat_blade_pose(model, height_m):
    """EE pose with the blade's face parallel to the table and its lowest points at height_m."""
    # The blade's normal is the tool z turned by the bend; rotate it onto world -z.
    pts = model.points_ee
    u, s, vt = np.linalg.svd(pts - pts.mean(0))
    normal = vt[2]
    R = se3.rotvec_to_matrix(np.cross(normal, [0, 0, -1.0]) / np.linalg.norm(np.cross(normal, [0, 0, -1.0]))
                             * np.arccos(np.clip(normal @ [0, 0, -1.0], -1, 1)))
    lowest = (pts @ R.T)[:, 2].min()
    return se3.make_pose(R, [0.5, 0.0, height_m - lowest])


def test_rigid_baseline_flat_blade_touches_along_its_width():
    spatula = load_spatula("train_a")
    model = RigidContactModel(spatula, flange_to_tool_m=0.035, point_spacing_m=0.004)
    touching = model.current(flat_blade_pose(model, -0.0005))
    assert touching.probability == 1.0
    assert np.linalg.norm(touching.line_ee[0] - touching.line_ee[1]) == pytest.approx(spatula.width_m, abs=1e-6)
    assert model.current(flat_blade_pose(model, 0.002)).probability == 0.0


def test_rigid_baseline_executes_commanded_actions_exactly():
    model = RigidContactModel(load_spatula("train_a"), flange_to_tool_m=0.035)
    T0 = flat_blade_pose(model, 0.003)
    down = np.zeros((2, 3, 6))
    down[0, :, :3] = (se3.inverse(T0)[:3, :3] @ [0, 0, -0.002])  # 2 mm down per step, in the EE frame
    roll = model.rollout(T0, down)
    assert roll.probability[0].tolist() == [0.0, 1.0, 1.0] and roll.probability[1].tolist() == [0.0] * 3
    assert np.all(roll.offset == 0)


def test_scores_of_a_perfect_and_a_wrong_predictor(trained):
    split, ids = trained["val"], np.arange(trained["val"].num_examples)
    from ecs_train.data import windows
    w = windows(split, ids, 3)
    world = np.einsum("etij,etkj->etki", w["T_world_ee"][..., :3, :3], w["line"]) + w["T_world_ee"][:, :, None, :3, 3]
    perfect = {"probability": w["contact"].astype(float), "line_world": world, "wrench": w["label_wrench"]}
    s = score(perfect, split, ids, 3)
    assert s["binary_accuracy"] == [100.0] * 4 and max(s["line_error_mm"]) < 1e-9 and max(s["force_error_n"]) == 0
    shifted = dict(perfect, line_world=world + [0.003, 0.004, 0.0], probability=1.0 - perfect["probability"],
                   wrench=w["label_wrench"] + [0.3, 0.0, 0.4, 0.0, 0.0, 0.0])
    s = score(shifted, split, ids, 3)
    assert s["binary_accuracy"] == [0.0] * 4
    assert s["line_error_mm"] == pytest.approx([5.0] * 4) and s["force_error_n"] == pytest.approx([0.5] * 4)


def test_occlusion_augmentation_keeps_shapes_and_hides_points():
    from ecs_train.augment import OcclusionAugment
    rng = np.random.default_rng(0)
    # A flat patch seen from 0.5 m above (camera at +z in the EE frame = identity EE pose here).
    xy = rng.uniform(-0.1, 0.1, (2, 2, 256, 2))
    cloud = np.concatenate([xy, np.zeros((2, 2, 256, 1))], axis=-1).astype(np.float32)
    T_base_camera = se3.make_pose(np.eye(3), [0.0, 0.0, 0.5])
    augment = OcclusionAugment(T_base_camera, probability=1.0, num_ellipsoids=2, radius_range_m=(0.02, 0.04))
    out = augment(cloud, np.tile(np.eye(4), (2, 2, 1, 1)), rng)
    assert out.shape == cloud.shape
    assert not np.array_equal(out, cloud)
    untouched = OcclusionAugment(T_base_camera, 0.0, 2, (0.02, 0.04))(cloud, np.tile(np.eye(4), (2, 2, 1, 1)), rng)
    assert np.array_equal(untouched, cloud)


def test_the_evaluation_finds_the_shipped_model_then_the_kept_variants_then_training_runs(repo, tmp_path):
    """tools/evaluate_models.py evaluates (and writes its figures into) the model the runtime ships, not a training
    run's export of the same name (it looked for the shipped one in a models/ folder the layout had removed)."""
    from conftest import load_tool
    evaluate_models = load_tool("evaluate_models")
    for variant in ("full", "no_offset"):
        (tmp_path / variant / "model").mkdir(parents=True)
        (tmp_path / variant / "model" / "metadata.json").write_text("{}")
    found = evaluate_models.model_dirs(tmp_path)
    assert found["full"] == repo / "ecs_runtime" / "models" / "full"
    assert found["no_offset"] == tmp_path / "no_offset" / "model"
