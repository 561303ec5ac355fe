#!/usr/bin/env python3
"""Offline evaluation of every trained variant and the rigid baseline on the test split (all of it, its three paper
tools, its generated tools) and the unseen spatula.

  .venv/bin/python tools/evaluate_models.py          # -> docs/model_evaluation.{md,png,json}
Writes the Full model's figures into ecs_runtime/models/full/metadata.json ("evaluation"). Torch-free: it runs the ONNX graphs.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_runtime.model.metadata import read_metadata  # noqa: E402
from ecs_runtime.model.onnx_model import OnnxContactModel  # noqa: E402
from ecs_runtime.model.rigid import RigidContactModel  # noqa: E402
from ecs_runtime.spatula import load_spatula  # noqa: E402
from ecs_train.data import load_split  # noqa: E402
from ecs_train.evaluate import METRICS, evaluate  # noqa: E402

VARIANTS = {"full": "Full", "no_offset": "No Offset", "vision_only": "Vision-Only", "full_aug": "Full + Aug"}
LABELS = {"binary_accuracy": "binary accuracy (%)", "line_error_mm": "contact line error (mm)",
          "force_error_n": "force error (N)", "torque_error_nm": "torque error (N m)"}


# Where a variant's exported model is looked for, first found wins: shipped with the runtime, kept for the studies
# (ecs_train/models/), then a training run's export.
MODEL_HOMES = (ROOT / "ecs_runtime" / "models", ROOT / "ecs_train" / "models")


def model_dirs(training_dir: Path) -> dict[str, Path]:
    found = {}
    for variant in VARIANTS:
        for d in (*(home / variant for home in MODEL_HOMES), training_dir / variant / "model"):
            if (d / "metadata.json").exists():
                found[variant] = d
                break
    return found


# What the table reports: the whole test split, its three paper tools and its generated tools apart, the unseen tool.
GROUPS = {"test": ("test", None), "test_paper_tools": ("test", "paper"), "test_family": ("test", "family"),
          "unseen": ("unseen", None)}


def group_tools(split, kind: str | None, paper_tools: tuple[str, ...]) -> list[str] | None:
    if kind is None:
        return None
    names = set(split.spatulas)
    return sorted(n for n in names if (n in paper_tools) == (kind == "paper"))


def run(dataset_dir: Path, training_dir: Path, horizon: int, max_trajectories: int = 0) -> dict:
    cfg = load_config(EcsConfig)
    splits = {s: load_split(dataset_dir, s, horizon, max_trajectories) for s in ("test", "unseen")}
    tools = {g: group_tools(splits[s], kind, cfg.collect.spatulas) for g, (s, kind) in GROUPS.items()}
    groups = {g: s for g, (s, _) in GROUPS.items() if tools[g] is None or tools[g]}

    def evaluate_all(model_for_spatula):
        return {g: evaluate(model_for_spatula, splits[s], horizon, spatulas=tools[g]) for g, s in groups.items()}
    results, training = {}, {}
    for variant, d in model_dirs(training_dir).items():
        model = OnnxContactModel(d, horizon, splits["test"].cloud.shape[1], dataclasses.asdict(cfg.dataset.cloud))
        results[VARIANTS[variant]] = evaluate_all(lambda _name: model)
        training[VARIANTS[variant]] = model.meta.training.get("epochs")
    rigid = {}

    def rigid_for(name):
        if name not in rigid:
            rigid[name] = RigidContactModel(load_spatula(name), cfg.cell.flange_to_tool_m)
        return rigid[name]
    results["Rigid"] = evaluate_all(rigid_for)
    info = {}
    for g, s in groups.items():
        split = splits[s]
        keep = np.ones(len(split.trajectories), bool) if tools[g] is None else np.isin(split.spatulas, tools[g])
        info[g] = {"trajectories": int(keep.sum()), "examples": int(keep[split.example_trajectory].sum()),
                   "tools": len(set(np.asarray(split.spatulas)[keep]))}
    return {"horizon": horizon, "splits": info, "results": results, "epochs": training}


def fmt(v: float) -> str:
    return "—" if not np.isfinite(v) else f"{v:.2f}"


def markdown(report: dict) -> str:
    T = report["horizon"]
    lines = ["# Contact-feature model: offline evaluation", "",
             "Made by `tools/evaluate_models.py` (ONNX graphs through onnxruntime, labels of the data set).",
             "Line error: mean endpoint distance in the world frame on in-contact labels; force / torque error: norm",
             "of the error vector. The rigid baseline predicts no wrench (—).",
             "`test`: every tool's test trajectories; `test_paper_tools`: those of the paper's three training tools",
             "(the acceptance targets); `test_family`: those of the generated tools; `unseen`: the held-out tool.",
             "Epochs trained: " + ", ".join(f"{k} {v}" for k, v in report.get("epochs", {}).items()) + ".", ""]
    for split, info in report["splits"].items():
        lines += [f"## {split} ({info['tools']} tools, {info['trajectories']} trajectories, "
                  f"{info['examples']} examples)", ""]
        for m in METRICS:
            lines += [f"{LABELS[m]}:", "", "| model | " + " | ".join(f"t={t}" for t in range(T + 1)) + " |",
                      "|---|" + "---:|" * (T + 1)]
            for name, res in report["results"].items():
                lines.append(f"| {name} | " + " | ".join(fmt(v) for v in res[split][m]) + " |")
            lines.append("")
    return "\n".join(lines)


def figure(report: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    T = report["horizon"]
    shown = [g for g in ("test_paper_tools", "test_family", "unseen") if g in report["splits"]]
    fig, axes = plt.subplots(len(shown), len(METRICS), figsize=(16, 3.5 * len(shown)), constrained_layout=True,
                             squeeze=False)
    for row, split in enumerate(shown):
        for col, m in enumerate(METRICS):
            ax = axes[row, col]
            for name, res in report["results"].items():
                v = np.asarray(res[split][m], float)
                if np.all(np.isfinite(v)):
                    ax.plot(range(T + 1), v, marker="o", label=name)
            ax.set_xticks(range(T + 1))
            ax.set_xlabel("horizon step t")
            ax.set_title(f"{LABELS[m]} ({split})")
            ax.grid(alpha=0.3)
    axes[0, 0].legend()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, default=ROOT / "data/dataset")
    parser.add_argument("--training", type=Path, default=ROOT / "data/training")
    parser.add_argument("--out", type=Path, default=ROOT / "docs/model_evaluation")
    args = parser.parse_args(argv)
    report = run(args.dataset, args.training, horizon=3)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(report, indent=1) + "\n")
    args.out.with_suffix(".md").write_text(markdown(report))
    figure(report, args.out.with_suffix(".png"))
    shipped = ROOT / "ecs_runtime/models/full/metadata.json"
    if shipped.exists() and "Full" in report["results"]:
        data = json.loads(shipped.read_text())
        data["evaluation"] = {"source": "tools/evaluate_models.py", **{s: report["results"]["Full"][s]
                                                                      for s in report["splits"]}}
        shipped.write_text(json.dumps(data, indent=1) + "\n")
        read_metadata(shipped)
    print(markdown(report))
    print(f"wrote {args.out.with_suffix('.md')}, .png, .json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
