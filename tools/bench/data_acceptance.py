#!/usr/bin/env python3
"""Prints every acceptance figure of the data pipeline next to its target.

    .venv/bin/python tools/bench/data_acceptance.py [--frames 1500]

Needs a finished collection (tools/collect.py) and, for the data set counts, tools/build_dataset.py. The labeler is
compared with the twin's ground truth on the collected logs themselves.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path

import lcm
import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools" / "bench"))

from report import Report  # noqa: E402
from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_train import builder  # noqa: E402
from ecs_runtime.perception.labeler import endpoint_error, label_scan  # noqa: E402
from ecs_runtime.ft_filter import MODEL_WRENCH_HISTORY, WrenchHistory  # noqa: E402
from ecs_train.tool_family import family_spatulas  # noqa: E402

_report = Report()
row = _report.row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=1500, help="frames to label (>= 500 in contact are needed)")
    args = parser.parse_args(argv)
    config = load_config(EcsConfig)
    raw = REPO / config.collect.out_dir
    logs = sorted(raw.glob("*/traj_*.lcmlog"))
    print("Collection")
    sidecars = [json.loads(p.with_suffix(".json").read_text()) for p in logs if p.with_suffix(".json").exists()]
    train = [s for s in sidecars if s["spatula"] in config.collect.spatulas]
    held = [s for s in sidecars if s["spatula"] == config.collect.heldout_spatula]
    n_train, n_held = sum(s["actions"] for s in train), sum(s["actions"] for s in held)
    row("training transitions (3 spatulas)", f"{n_train} in {len(train)} logs", ">= 30000", n_train >= 30000)
    row("held-out transitions (unseen spatula)", f"{n_held} in {len(held)} logs", ">= 2000", n_held >= 2000)
    family_names = {p.stem for p in family_spatulas()}
    family = [s for s in sidecars if s["spatula"] in family_names]
    row(f"generated-tool transitions ({len({s['spatula'] for s in family})} tools)",
        f"{sum(s['actions'] for s in family)} in {len(family)} logs", "(figure)", None)
    log_file = REPO / "data" / "collect.log"
    done = re.findall(r"finished (\d+) trajectories \((\d+) transitions\) in ([\d.]+) min, ([\d.]+) transitions/s",
                      log_file.read_text()) if log_file.exists() else []
    if done:
        _, transitions, minutes, rate = done[-1]
        row("collection wall time (2 workers)", f"{minutes} min for {transitions}", "<= 30 min (30k)", None)
        row("collection rate", f"{rate} transitions/s", "-", None)
    print("Labeler vs the twin's ground truth")
    errors, agree, frames, in_contact = [], 0, 0, 0
    rng = np.random.default_rng(0)
    for log in rng.permutation(logs):
        try:
            steps = builder.read_trajectory(log)
        except builder.TrajectoryError:
            continue
        for s in steps:
            history = WrenchHistory(len(s.filtered) + 1)
            for u, w in s.filtered:
                history.append(u, w)
            wrench = history.after(s.states[0].utime, MODEL_WRENCH_HISTORY)
            ee = np.asarray(s.states[1].ee_position_m)
            label = label_scan(s.scan, ee, float(np.linalg.norm(wrench[-1, :3])), config.dataset.labeler,
                               config.cell.table_height_m)
            truth = s.truth.contact_probability[0] > 0.5
            frames += 1
            agree += label.in_contact == truth
            if truth:
                in_contact += 1
                if label.line_world_m is not None:
                    errors.append(endpoint_error(label.line_world_m, np.asarray(s.truth.line_world_m[0]).reshape(2, 3)))
        if frames >= args.frames:
            break
    row("frames labeled / in contact (truth)", f"{frames} / {in_contact}", ">= 500 in contact", in_contact >= 500)
    med = float(np.median(errors)) * 1e3 if errors else float("inf")
    row("median endpoint error (in-contact frames)", f"{med:.2f} mm", "<= 2 mm", med <= 2.0)
    row("endpoint error p90", f"{np.percentile(errors, 90) * 1e3:.2f} mm" if errors else "-", "-", None)
    row("binary agreement", f"{agree / max(frames, 1) * 100:.1f} %", ">= 98 %", agree / max(frames, 1) >= 0.98)

    print("Data set")
    manifest = REPO / config.dataset.out_dir / "manifest.json"
    if manifest.exists():
        m = json.loads(manifest.read_text())
        for split, c in sorted(m["counts"].items()):
            row(f"split {split}", f"{c['trajectories']} traj, {c['examples']} ex", "-", None)
        row("logs skipped (with reasons in the manifest)", str(len(m["skipped"])), "-", None)
    else:
        row("manifest", "missing: run tools/build_dataset.py", "present", False)

    print("Bad input is skipped with a reason")
    with tempfile.TemporaryDirectory() as tmp:
        data = logs[0].read_bytes()
        truncated = Path(tmp) / "t.lcmlog"
        truncated.write_bytes(data[: len(data) // 3])
        foreign = Path(tmp) / "f.lcmlog"
        w = lcm.EventLog(str(foreign), "w", overwrite=True)
        w.write_event(0, "NOT_OURS", b"\x00" * 8)
        w.close()
        for name, path in (("truncated log", truncated), ("foreign channel", foreign)):
            try:
                builder.read_trajectory(path)
                row(name, "accepted", "skipped", False)
            except builder.TrajectoryError as exc:
                row(name, str(exc)[:22], "skipped", True)
    return _report.summary()


if __name__ == "__main__":
    sys.exit(main())
