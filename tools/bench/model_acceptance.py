#!/usr/bin/env python3
"""Every acceptance figure of the model issue, next to its target:

  .venv/bin/python tools/bench/model_acceptance.py

Offline evaluation (tools/evaluate_models.py, rerun here) of the shipped Full model and the trained variants on the
test split and the unseen spatula; training time and data size; ONNX latencies; the torch-free runtime; a metadata
mismatch refused. Needs the data set (data/dataset) for the evaluation figures.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import numpy as np  # noqa: E402

from bench.report import Report, median_ms  # noqa: E402
from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_runtime.model.base import ModelInput  # noqa: E402
from ecs_runtime.model.metadata import ModelMetadataError  # noqa: E402
from ecs_runtime.model.onnx_model import OnnxContactModel  # noqa: E402


def main() -> int:
    import evaluate_models
    rep = Report()
    cfg = load_config(EcsConfig)
    P = cfg.dataset.cloud.num_points
    print("offline evaluation (labels of the data set; targets on the test split of the three paper tools):")
    report = evaluate_models.run(ROOT / "data/dataset", ROOT / "data/training", horizon=3)
    res = report["results"]
    full, T = res["Full"], report["horizon"]
    # The targets are the paper's, on the paper's data: the test split of its three training tools. The generated
    # tools are extra training data; their test trajectories (harder: random shapes) are printed as figures.
    paper = "test_paper_tools"
    for t in range(T + 1):
        rep.row(f"Full binary accuracy t={t}", f"{full[paper]['binary_accuracy'][t]:.2f} %", ">= 97 %",
                full[paper]["binary_accuracy"][t] >= 97.0)
    for t in range(T + 1):
        rep.row(f"Full contact line error t={t}", f"{full[paper]['line_error_mm'][t]:.2f} mm", "<= 5 mm",
                full[paper]["line_error_mm"][t] <= 5.0)
    for t in range(T + 1):
        rep.row(f"Full force error t={t}", f"{full[paper]['force_error_n'][t]:.3f} N", "<= 0.5 N",
                full[paper]["force_error_n"][t] <= 0.5)
    for t in range(T + 1):
        rep.row(f"Full torque error t={t}", f"{full[paper]['torque_error_nm'][t]:.4f} N m", "(figure)", None)
    full3 = full[paper]["line_error_mm"][T]
    for name in ("No Offset", "Rigid"):
        if name in res:
            v = res[name][paper]["line_error_mm"][T]
            rep.row(f"{name} line error t={T} vs Full {full3:.2f} mm", f"{v:.2f} mm", "> Full (worse)", v > full3)
        else:
            rep.row(f"{name} line error t={T}", "not trained", "> Full (worse)", False)
    for name in ("Vision-Only", "Full + Aug"):
        if name in res:
            rep.row(f"{name} line error t={T}", f"{res[name][paper]['line_error_mm'][T]:.2f} mm", "(figure)", None)
    for group, label in (("test_family", "the generated tools"), ("test", "all tools")):
        g = full[group]
        rep.row(f"Full on the test split of {label}: binary t=0/{T}",
                f"{g['binary_accuracy'][0]:.1f} / {g['binary_accuracy'][T]:.1f} %", "(figure)", None)
        rep.row(f"Full on the test split of {label}: line t=0/{T}",
                f"{g['line_error_mm'][0]:.2f} / {g['line_error_mm'][T]:.2f} mm", "(figure)", None)
    for t in range(T + 1):
        rep.row(f"unseen spatula, Full line error t={t}", f"{full['unseen']['line_error_mm'][t]:.2f} mm", "<= 10 mm",
                full["unseen"]["line_error_mm"][t] <= 10.0)

    print("training:")
    meta = json.loads((ROOT / "ecs_runtime/models/full/metadata.json").read_text())
    training = meta.get("training", {})
    if training:
        rep.row("Full: training wall time (this 2-core CPU)", f"{training['wall_time_s'] / 60:.1f} min", "finishes", True)
        rep.row("Full: epochs (best)", f"{training['epochs']} ({training['best_epoch']})", "(figure)", None)
    manifest = json.loads((ROOT / "data/dataset/manifest.json").read_text())
    size = sum(p.stat().st_size for p in (ROOT / "data/dataset/train").glob("*.npz")) / 1e6
    rep.row("training split", f"{manifest['counts']['train']['examples']} examples",
            "(figure)", None)
    rep.row("training split on disk", f"{size:.0f} MB", "(figure)", None)
    shipped = sum(p.stat().st_size for p in (ROOT / "ecs_runtime/models/full").iterdir()) / 1e6
    rep.row("shipped model (ecs_runtime/models/full)", f"{shipped:.2f} MB", "a few MB", shipped <= 5.0)

    print("ONNX latency (onnxruntime, 1 thread, median of 21):")
    obs = ModelInput(np.random.default_rng(0).normal(0, 0.1, (P, 3)), np.zeros((4, 6)), np.eye(4))
    for T_plan in (3, 5):
        model = OnnxContactModel(ROOT / "ecs_runtime/models/full", T_plan, P, threads=1)
        if T_plan == 3:
            rep.row("encoder, one cloud", f"{median_ms(lambda: model.encode(obs), 21):.2f} ms", "(figure)", None)
        state = model.encode(obs)
        actions = np.random.default_rng(1).normal(0, 0.003, (1024, T_plan, 6))
        rep.row(f"rollout K=1024, T={T_plan}", f"{median_ms(lambda: model.rollout(state, actions), 21):.2f} ms",
                "(figure)", None)

    print("runtime package:")
    check = ("import sys, pkgutil, importlib, ecs_runtime\n"
             "for m in pkgutil.walk_packages(ecs_runtime.__path__, 'ecs_runtime.'):\n"
             "    importlib.import_module(m.name)\n"
             "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True).stdout.strip()
    rep.row("ecs_runtime imports torch", out or "error", "False", out == "False")
    try:
        OnnxContactModel(ROOT / "ecs_runtime/models/full", 3, P // 2)
        rep.row("model for 512 points refused", "loaded", "refused, naming it", False)
    except ModelMetadataError as exc:
        rep.row("model for 512 points refused", "refused", "refused, naming it", "1024 points" in str(exc))
        print(f"    message: {exc}")
    return rep.summary()


if __name__ == "__main__":
    sys.exit(main())
