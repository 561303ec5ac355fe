#!/usr/bin/env python3
"""Prints every acceptance figure of the digital twin next to its target, and its timings (medians of repeats).

    .venv/bin/python tools/bench/twin_acceptance.py [--random-actions 2000] [--rtf-seconds 5]

Not a test: timings depend on the machine. Run it on a quiet machine for figures you quote.
"""
from __future__ import annotations

import argparse
import socket
import statistics
import struct
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from report import Report  # noqa: E402
from ecs_runtime.bus import open_bus  # noqa: E402
from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_twin import experiments as ex  # noqa: E402
from ecs_twin import netft  # noqa: E402
from ecs_twin.process import SimProcess  # noqa: E402
from ecs_twin.twin import Twin  # noqa: E402


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--random-actions", type=int, default=2000)
    parser.add_argument("--rtf-seconds", type=float, default=5.0)
    args = parser.parse_args(argv)
    cfg = load_config(EcsConfig)
    twin = Twin(cfg)
    report = Report()
    check = report.row

    print("Press a spatula into the table (tip deflection, F/T vs summed contact force, controller error)")
    for spatula in ("train_a", "train_b", "train_c", "unseen"):
        results = ex.press_series(twin, spatula)
        defl = [r.tip_deflection_m for r in results]
        check(f"{spatula}: tip deflection at 3/6/10/13 N (mm)", "/".join(f"{d * 1e3:.1f}" for d in defl),
              "strictly increasing", all(b > a for a, b in zip(defl, defl[1:])))
        worst = max(abs(r.ft_normal_force_n - r.contact_force_n) / r.contact_force_n for r in results)
        check(f"{spatula}: |F/T - contact force| / contact force, worst", f"{worst * 100:.2f} %", "<= 10 %",
              worst <= 0.10)
        ratio = [r.controller_error_m / (r.contact_force_n / cfg.cell.arm.translational_stiffness_n_per_m)
                 for r in results]
        check(f"{spatula}: controller error / (F / k), range", f"{min(ratio):.2f}-{max(ratio):.2f}",
              "order 1 (0.5-2)", all(0.5 < x < 2.0 for x in ratio))
        check(f"{spatula}: controller error at ~10 N (mm)", f"{results[2].controller_error_m * 1e3:.1f}", "mm scale",
              None)

    print("Roll the tool about its long axis at ~10 N")
    sweep = ex.roll_sweep(twin, "train_a")
    lengths = [length for _, _, length in sweep]
    check("contact line at roll 0/3/6/9/12 deg (mm)", "/".join(f"{x * 1e3:.0f}" for x in lengths),
          "shorter at 12 than 0", lengths[-1] < lengths[0] and all(b <= a + 1e-3 for a, b in zip(lengths, lengths[1:])))
    check("normal force during the sweep (N)", f"{min(f for _, f, _ in sweep):.1f}-{max(f for _, f, _ in sweep):.1f}",
          "~10", None)

    print("Sensors")
    twin.reset(0, "train_a", "empty")
    fit = ex.camera_table_fit(twin)
    check("camera: table plane fit residual std (mm)", f"{fit['residual_std_m'] * 1e3:.2f}",
          f"<= model {fit['model_std_m'] * 1e3:.2f} x1.2", fit["residual_std_m"] <= 1.2 * fit["model_std_m"])
    spacing = ex.scanner_blade_spacing(twin)
    check("scanner: median point spacing on the blade (mm)", f"{spacing['median_spacing_m'] * 1e3:.2f}", "< 1",
          spacing["median_spacing_m"] < 1e-3)

    print(f"{args.random_actions} random in-contact actions (<= 1 cm, <= 4 deg per axis)")
    t = time.perf_counter()
    stats = ex.random_contact_actions(twin, "train_a", args.random_actions, seed=11)
    elapsed = time.perf_counter() - t
    check("states with NaN", str(stats["nan_states"]), "0", stats["nan_states"] == 0)
    check("MuJoCo warnings", str(stats["warnings"]), "0", stats["warnings"] == 0)
    check("actions ending in contact", f"{stats['in_contact']}/{stats['actions']}", "most", None)
    check("max static penetration (mm)", f"{stats['max_static_penetration_m'] * 1e3:.3f}", "< 1",
          stats["max_static_penetration_m"] < 1e-3)
    check("median normal force (N)", f"{stats['median_force_n']:.1f}", "-", None)
    check("wall time per random in-contact action incl. ground truth (ms)", f"{elapsed / args.random_actions * 1e3:.1f}",
          "-", None)

    print("NetFT emulation, decoded by an independent decoder")
    sim_cfg = load_config(EcsConfig, None, ["lcm.url=memq://"])
    process = SimProcess(sim_cfg, open_bus("memq://"), netft_port=0)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.sendto(netft.encode_request(netft.CMD_START_REALTIME, 200), ("127.0.0.1", process.netft.port))
    sent = []
    publish = process.netft.publish
    process.netft.publish = lambda w: (sent.append(np.array(w)) if process.netft.streaming else None, publish(w))
    process.run(0.5, paced=False)
    client.setblocking(False)
    packets = []
    while True:
        try:
            packets.append(client.recvfrom(64)[0])
        except BlockingIOError:
            break
    errors = []
    for packet, w in zip(packets, sent):
        _, _, _, *counts = struct.unpack("!3I6i", packet)
        decoded = np.array(counts, float) / np.array([sim_cfg.sim.ft.counts_per_force] * 3 +
                                                     [sim_cfg.sim.ft.counts_per_torque] * 3)
        errors.append(np.max(np.abs(decoded - w)))
    check("records received / requested", f"{len(packets)}/200", "200/200", len(packets) == 200)
    check("max |decoded - sensor| (N or N*m)", f"{max(errors):.2e}", "<= 1 count", max(errors) <= 1e-6)

    print("Timings (median of repeats)")
    twin.reset(0, "train_a", "empty")
    ex.press_to_force(twin, twin.T_target.copy(), 6.0, iterations=6)
    step = median_time(lambda: twin.physics_step(100), 20) / 100
    check("physics step incl. impedance control (us)", f"{step * 1e6:.1f}", "-", None)
    rng = np.random.default_rng(0)

    def transition():
        a = np.concatenate([rng.uniform(-0.003, 0.003, 3), rng.uniform(-0.02, 0.02, 3)])
        twin.step(a)
        twin.camera_cloud()

    action = median_time(lambda: twin.step(np.zeros(6)), 40)
    full = median_time(transition, 40)
    check("action (move + settle + F/T stream) (ms)", f"{action * 1e3:.1f}", "-", None)
    check("transition (action + settle + F/T + cloud) (ms)", f"{full * 1e3:.1f}", "<= 40", full <= 0.040)
    check("camera cloud (ms)", f"{median_time(twin.camera_cloud, 20) * 1e3:.1f}", "-", None)
    check("scanner cloud (ms)", f"{median_time(twin.scan, 5) * 1e3:.1f}", "-", None)
    process = SimProcess(sim_cfg, open_bus("memq://"), netft_port=0)
    capacity = process.run(args.rtf_seconds, paced=False)
    paced = process.run(args.rtf_seconds, paced=True)
    check("ecs-sim unpaced capacity, camera 10 Hz (x real time)", f"{capacity['realtime_factor']:.2f}", ">= 1",
          capacity["realtime_factor"] >= 1.0)
    # Paced, ecs-sim runs at exactly wall time by design; capacity above is what says it keeps up.
    check("ecs-sim paced real-time factor, camera 10 Hz", f"{paced['realtime_factor']:.3f}", "1 (paced)", None)
    print(f"random-action run took {elapsed:.0f} s")
    return report.summary()


if __name__ == "__main__":
    sys.exit(main())
