"""Offline evaluation on held-out splits, per horizon step t = 0..T, for any ContactModel (torch-free: the learned
variants are evaluated through their exported ONNX graphs, exactly as the runtime runs them).

Lines are compared in the world frame: the prediction is mapped out of its predicted EE_t frame (propagated with the
commanded actions and, where the model predicts them, the action offsets), the label out of the measured EE_t frame.
So a model that ignores the offsets drifts with t, as in the paper's Fig. 3.
"""
from __future__ import annotations

import numpy as np

from ecs_runtime import se3
from ecs_runtime.geometry import line_distance
from ecs_runtime.model.onnx_model import OnnxContactModel
from ecs_runtime.model.rigid import RigidContactModel
from ecs_runtime.planning.cost import lines_to_world
from ecs_train.data import Split, windows

METRICS = ("binary_accuracy", "line_error_mm", "force_error_n", "torque_error_nm")


def predict(model, split: Split, ids: np.ndarray, horizon: int) -> dict[str, np.ndarray]:
    """-> probability (E, T+1), line_world (E, T+1, 2, 3), wrench (E, T+1, 6)."""
    w = windows(split, ids, horizon)
    T0 = w["T_world_ee"][:, 0]
    if isinstance(model, OnnxContactModel):
        z, f0 = model.encode_batch(w["cloud"][:, 0], w["wrench"][:, 0])
        roll = model.rollout_batch(z, w["action"])
    elif isinstance(model, RigidContactModel):
        f0, roll = model.features_at(T0), model.rollout(T0, w["action"])
    else:
        raise TypeError(f"no batched evaluation for {type(model).__name__}")
    frames = se3.propagate_frames(T0, w["action"], roll.offset)  # (E, T, 4, 4)
    all_frames = np.concatenate([T0[:, None], frames], axis=1)
    line_ee = np.concatenate([f0.line_ee[:, None], roll.line_ee], axis=1)
    line_world = lines_to_world(all_frames, line_ee)
    return {"probability": np.concatenate([np.reshape(f0.probability, (-1, 1)), roll.probability], axis=1),
            "line_world": line_world,
            "wrench": np.concatenate([f0.wrench[:, None], roll.wrench], axis=1)}


def score(pred: dict, split: Split, ids: np.ndarray, horizon: int) -> dict[str, list[float]]:
    """Per t: binary accuracy (%), mean endpoint distance on in-contact labels (mm), |force error| (N),
    |torque error| (N m) against the labels."""
    w = windows(split, ids, horizon)
    label_world = lines_to_world(w["T_world_ee"], w["line"])
    contact = w["contact"]
    out = {m: [] for m in METRICS}
    for t in range(horizon + 1):
        c = contact[:, t]
        out["binary_accuracy"].append(100.0 * float(np.mean((pred["probability"][:, t] > 0.5) == c)))
        err = line_distance(pred["line_world"][c, t], label_world[c, t])
        out["line_error_mm"].append(1000.0 * float(err.mean()) if len(err) else float("nan"))
        dw = pred["wrench"][:, t] - w["label_wrench"][:, t]
        out["force_error_n"].append(float(np.linalg.norm(dw[:, :3], axis=1).mean()))
        out["torque_error_nm"].append(float(np.linalg.norm(dw[:, 3:], axis=1).mean()))
    return out


def evaluate(model_for_spatula, split: Split, horizon: int, batch: int = 512,
             spatulas=None) -> dict[str, list[float]]:
    """model_for_spatula(name) -> ContactModel (the rigid baseline needs each trajectory's tool); `spatulas`, if
    given, keeps only the examples of those tools."""
    preds, id_sets = [], []
    example_spatula = np.asarray(split.spatulas)[split.example_trajectory]
    names = sorted(set(split.spatulas) if spatulas is None else set(split.spatulas) & set(spatulas))
    if not names:
        raise ValueError(f"split {split.name}: none of the tools {sorted(spatulas)}")
    for name in names:
        model = model_for_spatula(name)
        ids = np.nonzero(example_spatula == name)[0]
        for start in range(0, len(ids), batch):
            chunk = ids[start:start + batch]
            preds.append(predict(model, split, chunk, horizon))
            id_sets.append(chunk)
    pred = {k: np.concatenate([p[k] for p in preds]) for k in preds[0]}
    return score(pred, split, np.concatenate(id_sets), horizon)

