#!/usr/bin/env python3
"""Every acceptance figure of the planning loop's speed, each next to its target, measured side by side.

    .venv/bin/python tools/bench/speed_acceptance.py [--rounds 15] [--runs 5] [--skip PARTS] [--out DIR]

  limit      this host's fp32 GEMM rate (onnxruntime, 1 and 2 threads) and the rollout's multiply-adds: the FLOP limit
             of one MPPI iteration at K=1024, T=5
  iteration  one MPPI iteration at K=1024, T=5 (the runtime's code: planner graph, SE(3) + Eq. 3 + box, update) on 1
             and 2 threads, against pytorch_mppi and a torch eager rollout on the same weights, interleaved rounds
  action     encode + 3 iterations at K=1024, T=3 + the chosen sequence's full rollout: quiet and beside 2 busy
  decisions  the planner graph's check recorded in the model's metadata (tools/make_planner.py)
  collect    data collection with 2 workers on the twin (tools/collect.py into a temporary folder): transitions/s
  twin       the four paper goals x --runs seeds on the twin with the planner graph and with the fp32 rollout graph
             (the servoing study's runner, ecs_twin.study): IoU of each, and the action time outside the arm's move,
             settle and dwell (summary.json's phases)
Not a test: figures depend on the host; the machine is shared, so every comparison is in one run.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tools" / "bench"))
sys.path.insert(0, str(REPO))

from report import Report  # noqa: E402
from twin_time_acceptance import busy  # noqa: E402

from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_runtime.model.base import ModelInput  # noqa: E402
from ecs_runtime.model.onnx_model import OnnxContactModel  # noqa: E402
from ecs_runtime.planning import cost as eq3  # noqa: E402
from ecs_runtime.planning.mppi import Mppi  # noqa: E402
from ecs_train.planner import interleaved_median_ms as interleaved_ms  # noqa: E402
from ecs_twin import study  # noqa: E402

MODEL = REPO / "ecs_runtime" / "models" / "full"
GOALS = ("straight", "v_shape", "tilt", "tilt_back")


# ---------------------------------------------------------------------------------------------------------------
# The FLOP limit

def gemm_gflops(threads: int, n: int = 1024, rounds: int = 10) -> float:
    import onnxruntime as ort
    from onnx import TensorProto, helper, numpy_helper
    b = numpy_helper.from_array(np.random.default_rng(0).normal(size=(n, n)).astype(np.float32), "B")
    graph = helper.make_graph([helper.make_node("MatMul", ["A", "B"], ["C"])], "gemm",
                              [helper.make_tensor_value_info("A", TensorProto.FLOAT, [n, n])],
                              [helper.make_tensor_value_info("C", TensorProto.FLOAT, [n, n])], [b])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    opts = ort.SessionOptions()
    opts.intra_op_num_threads, opts.inter_op_num_threads = threads, 1
    sess = ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])
    a = np.random.default_rng(1).normal(size=(n, n)).astype(np.float32)
    ms = interleaved_ms({"g": lambda: sess.run(None, {"A": a})}, rounds)["g"]
    return 2.0 * n ** 3 / (ms * 1e-3) / 1e9


def rollout_macs_per_sample_step(graph_path: Path, horizon: int) -> int:
    """Multiply-adds of one sample's step. The dynamics are unrolled (a Gemm per step on (K, n)); the decoder heads
    run once on the stacked latents (a MatMul on (K, T, n)), so their weights count T times."""
    import onnx
    from onnx import numpy_helper
    g = onnx.load(str(graph_path)).graph
    weights = {i.name: numpy_helper.to_array(i) for i in g.initializer}
    total = 0
    for node in g.node:
        if node.op_type in ("Gemm", "MatMul"):
            w = next((weights[n] for n in node.input[1:2] if n in weights), None)
            if w is not None:
                total += int(np.prod(w.shape)) * (horizon if node.op_type == "MatMul" else 1)
    return total // horizon


# ---------------------------------------------------------------------------------------------------------------
# The same weights in torch (for pytorch_mppi and the eager rollout)

def torch_network(graph_path: Path):
    """ContactDynamics of the full config with the rollout graph's initialisers: named ones by name, the decoder
    heads' (exported as anonymous MatMul weights, transposed) in their graph order. Checked against onnxruntime."""
    import onnx
    import torch
    from onnx import numpy_helper

    from ecs_runtime.config import load_config as load
    from ecs_train.config import TrainConfig, variant_path
    from ecs_train.network import ContactDynamics
    net = ContactDynamics(load(TrainConfig, variant_path("full")).network).eval()
    g = onnx.load(str(graph_path)).graph
    init = {i.name: numpy_helper.to_array(i) for i in g.initializer}
    params = dict(net.named_parameters())
    anonymous = []
    for node in g.node:  # first use order
        for name in node.input:
            if name.startswith("onnx::MatMul") and name not in anonymous:
                anonymous.append(name)
    heads = [f"{h}.{i}.weight" for h, n in (("binary_head", 2), ("line_head", 3), ("wrench_head", 3))
             for i in range(0, 2 * n, 2)]
    with torch.no_grad():
        for name, value in init.items():
            key = name.removeprefix("net.")
            if key in params:
                params[key].copy_(torch.from_numpy(value.copy()))
        for key, name in zip(heads, anonymous):
            params[key].copy_(torch.from_numpy(init[name].T.copy()))
    return net


def check_equal(net, model: OnnxContactModel, K: int, T: int) -> float:
    import torch
    rng = np.random.default_rng(2)
    z0 = rng.normal(size=(K, model.meta.latent_size)).astype(np.float32)
    actions = rng.normal(size=(K, T, 6)).astype(np.float32)
    onnx_out = model.rollout_session.run(None, {"z0": z0, "actions": actions})
    from ecs_train.network import RolloutGraph
    with torch.no_grad():
        torch_out = RolloutGraph(net)(torch.from_numpy(z0), torch.from_numpy(actions))
    return max(float(np.abs(a - b.numpy()).max()) for a, b in zip(onnx_out, torch_out))


def pytorch_mppi_controller(net, model: OnnxContactModel, z0: np.ndarray, T0: np.ndarray, goals: np.ndarray,
                            config: EcsConfig, K: int, T: int):
    """pytorch_mppi's MPPI on the same problem: state = (z, R, p), dynamics = the latent step + the SE(3) step with
    the predicted offset, running cost = Eq. 3's distance to that step's goal line + the contact penalty."""
    import torch
    from pytorch_mppi import MPPI
    rc = config.runtime
    norm = model.norm
    t = lambda a: torch.as_tensor(np.asarray(a, float), dtype=torch.float32)
    a_mean, a_std = t(norm.action_mean), t(norm.action_std)
    o_mean, o_std = t(norm.offset_mean), t(norm.offset_std)
    l_mean, l_std = t(norm.line_mean), t(norm.line_std)
    goals_t = t(goals)
    latent = model.meta.latent_size

    def rodrigues(v):
        theta = v.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        k = v / theta
        K_ = torch.zeros(v.shape[:-1] + (3, 3))
        K_[..., 0, 1], K_[..., 0, 2], K_[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
        K_ = K_ - K_.transpose(-1, -2)
        s, c = torch.sin(theta)[..., None], torch.cos(theta)[..., None]
        return torch.eye(3) + s * K_ + (1 - c) * (K_ @ K_)

    def dynamics(state, u, step):
        z, R, p = state[:, :latent], state[:, latent:latent + 9].reshape(-1, 3, 3), state[:, latent + 9:]
        z, offset = net.step(z, (u - a_mean) / a_std)
        offset = offset * o_std + o_mean
        p = p + (R @ u[:, :3, None])[..., 0]
        R = R @ rodrigues(u[:, 3:])
        p = p + (R @ offset[:, :3, None])[..., 0]
        R = R @ rodrigues(offset[:, 3:])
        return torch.cat([z, R.reshape(-1, 9), p], dim=1)

    def running_cost(state, u, step):
        z, R, p = state[:, :latent], state[:, latent:latent + 9].reshape(-1, 3, 3), state[:, latent + 9:]
        f = net.decode(z)
        line = (f.line * l_std + l_mean).reshape(-1, 2, 3)
        world = line @ R.transpose(-1, -2) + p[:, None]
        g = goals_t[min(step, len(goals_t) - 1)]
        d = torch.minimum((world - g).norm(dim=-1).mean(-1), (world - g.flip(0)).norm(dim=-1).mean(-1))
        return d + rc.cost.phi * (rc.cost.psi - torch.sigmoid(f.logit)).clamp_min(0)

    sigma = np.asarray(rc.mppi.noise_sigma, float)
    ctrl = MPPI(dynamics, running_cost, latent + 12, torch.diag(t(sigma ** 2)), num_samples=K, horizon=T,
                lambda_=rc.mppi.temperature, u_min=-t(rc.mppi.action_max), u_max=t(rc.mppi.action_max),
                step_dependent_dynamics=True)
    state = torch.cat([t(z0), t(T0[:3, :3]).reshape(9), t(T0[:3, 3])])
    return lambda: ctrl.command(state, shift_nominal_trajectory=False)


# ---------------------------------------------------------------------------------------------------------------

def problem(config: EcsConfig, T: int):
    """A made-up state: a blade-like cloud in the EE frame above the table, goal lines just ahead of it."""
    rng = np.random.default_rng(0)
    P = config.dataset.cloud.num_points
    cloud = np.column_stack([rng.uniform(-0.04, 0.04, P), rng.uniform(-0.01, 0.01, P), rng.uniform(0.18, 0.26, P)])
    T0 = np.eye(4)
    T0[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T0[:3, 3] = [0.5, 0.0, 0.25]
    goals = np.array([[[0.51 + 0.01 * t, -0.04, 0.0], [0.51 + 0.01 * t, 0.04, 0.0]] for t in range(T)])
    return ModelInput(cloud, rng.normal(0, 0.5, (4, 6)), T0), goals


def planner_fns(config: EcsConfig, K: int, T: int, threads: int, iterations: int, planner_graph: bool = True):
    """(one MPPI iteration, one action) as Runtime.plan computes them."""
    rc = config.runtime
    model = OnnxContactModel(MODEL, T, config.dataset.cloud.num_points, threads=threads, planner_graph=planner_graph)
    obs, goals = problem(config, T)
    state = model.encode(obs)
    workspace = eq3.planner_workspace(config.bridge.guard)
    cost = lambda A: eq3.rollout_cost(model, state, obs.T_world_ee, A, goals, rc.cost, workspace, full=False)[0]
    one = Mppi(dataclasses.replace(rc.mppi, num_samples=K, horizon=T, iterations=1))
    per_action = Mppi(dataclasses.replace(rc.mppi, num_samples=K, horizon=T, iterations=iterations))

    def action():
        s = model.encode(obs)
        plan = per_action.plan(lambda A: eq3.rollout_cost(model, s, obs.T_world_ee, A, goals, rc.cost, workspace,
                                                          full=False)[0])
        eq3.rollout_cost(model, s, obs.T_world_ee, plan.sequence[None], goals, rc.cost)
    return (lambda: one.plan(cost)), action, model, state, obs, goals


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=15, help="interleaved timing rounds")
    parser.add_argument("--runs", type=int, default=5, help="seeds per goal and planner in the twin part")
    parser.add_argument("--collect-trajectories", type=int, default=8, help="per training spatula, collect part")
    parser.add_argument("--parallel", type=int, default=2, help="ecs-runtime runs at once in the twin part")
    parser.add_argument("--skip", default="", help="comma-separated parts to skip")
    parser.add_argument("--out", type=Path, default=None, help="run folders of the twin part (resumes)")
    study.add_source_arguments(parser)
    args = parser.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    config = load_config(EcsConfig)
    rc = config.runtime
    report = Report(name_width=60)
    K = 1024

    if "limit" not in skip:
        from ecs_train.planner import prune
        macs_full = rollout_macs_per_sample_step(MODEL / "rollout_T5.onnx", 5)
        with tempfile.TemporaryDirectory() as tmp:  # the planner graph in fp32: what it computes, whatever its precision
            prune(MODEL / "rollout_T5.onnx", Path(tmp) / "planner.onnx")
            macs_plan = rollout_macs_per_sample_step(Path(tmp) / "planner.onnx", 5)
        rates = {th: gemm_gflops(th) for th in (1, 2)}
        for th, rate in rates.items():
            report.row(f"fp32 GEMM 1024^3 (onnxruntime), {th} thread(s)", f"{rate:.0f} GFLOP/s", "-", None)
        report.row("multiply-adds per sample and step: rollout / planner graph", f"{macs_full} / {macs_plan}", "-",
                   None)
        for th, rate in rates.items():
            limit = 2.0 * macs_plan * K * 5 / (rate * 1e9) * 1e3
            report.row(f"FLOP limit of one iteration K={K}, T=5, {th} thread(s)", f"{limit:.2f} ms", "-", None)

    if "iteration" not in skip:
        import torch
        fns, net = {}, None
        for th in (1, 2):
            fns[f"project, {th} thread(s)"] = planner_fns(config, K, 5, th, rc.mppi.iterations)[0]
        _, _, model, state, obs, goals = planner_fns(config, K, 5, 1, rc.mppi.iterations)
        net = torch_network(MODEL / "rollout_T5.onnx")
        diff = check_equal(net, model, 64, 5)
        report.row("torch module vs the ONNX rollout graph (max |difference|)", f"{diff:.1e}", "<= 1e-4", diff <= 1e-4)
        actions = torch.from_numpy(np.random.default_rng(3).normal(size=(K, 5, 6)).astype(np.float32))
        z0 = torch.from_numpy(np.broadcast_to(state.z, (K, state.z.shape[-1])).astype(np.float32))
        from ecs_train.network import RolloutGraph
        graph = RolloutGraph(net)
        for th in (1, 2):
            def with_threads(fn, th=th):
                def run():
                    torch.set_num_threads(th)
                    with torch.no_grad():
                        fn()
                return run
            fns[f"pytorch_mppi, {th} thread(s)"] = with_threads(
                pytorch_mppi_controller(net, model, state.z, obs.T_world_ee, goals, config, K, 5))
            fns[f"torch eager rollout, {th} thread(s)"] = with_threads(lambda: graph(z0, actions))
        ms = interleaved_ms(fns, args.rounds)
        for name, value in ms.items():
            target, ok = "-", None
            if name == "project, 1 thread(s)":
                target, ok = "<= 9 ms", value <= 9.0
            report.row(f"one MPPI iteration K={K}, T=5: {name}", f"{value:.2f} ms", target, ok)
        best = min(ms["project, 1 thread(s)"], ms["project, 2 thread(s)"])
        report.row("one MPPI iteration, best thread count", f"{best:.2f} ms", "<= 7 ms", best <= 7.0)
        ratio = min(ms["pytorch_mppi, 1 thread(s)"], ms["pytorch_mppi, 2 thread(s)"]) / best
        report.row("pytorch_mppi (its best) / the project (its best)", f"{ratio:.2f}x", ">= 3x", ratio >= 3.0)

    if "action" not in skip:
        for load in (0, 2):
            hogs = busy(load)
            try:
                ms = interleaved_ms({th: planner_fns(config, K, 3, th, rc.mppi.iterations)[1] for th in (1, 2)},
                                    args.rounds)
            finally:
                for h in hogs:
                    h.kill()
            for th, value in ms.items():
                limit = 15.0 if load == 0 else 30.0
                report.row(f"per action (encode + {rc.mppi.iterations} it. K={K}, T=3 + final), {load} busy, "
                           f"{th} thr.", f"{value:.2f} ms", f"<= {limit:.0f} ms" if th == rc.model.threads else "-",
                           value <= limit if th == rc.model.threads else None)

    if "decisions" not in skip:
        planner = OnnxContactModel(MODEL, rc.mppi.horizon, config.dataset.cloud.num_points).meta.planner
        if planner is None:
            report.row("the shipped model's planner graph", "none", "checked planner graph", False)
        else:
            check = planner.check["by_horizon"][str(rc.mppi.horizon)][planner.precision]
            report.row(f"planner precision (checked on {planner.check['states']} recorded states)",
                       planner.precision, "-", None)
            if "first_action_mm_median" in check:
                mm, mrad = check["first_action_mm_median"], check["first_action_mrad_median"]
                report.row("first-action change vs fp32 (median)", f"{mm:.3f} mm / {mrad:.3f} mrad",
                           "<= 0.2 mm / 1 mrad", mm <= 0.2 and mrad <= 1.0)
                report.row("line endpoints vs fp32 (mean / max)",
                           f"{check['line_mm_mean']:.2f} / {check['line_mm_max']:.2f} mm", "-", None)

    if "collect" not in skip:
        with tempfile.TemporaryDirectory(prefix="ecs-collect-") as tmp:
            proc = subprocess.run([sys.executable, str(REPO / "tools" / "collect.py"),
                                   "--set", f'collect.out_dir="{tmp}"', "--set", "collect.workers=2",
                                   "--set", f"collect.trajectories_per_spatula={args.collect_trajectories}",
                                   "--set", "collect.family_trajectories_per_spatula=0",
                                   "--set", "collect.heldout_trajectories=0"], capture_output=True, text=True)
        done = re.findall(r"finished (\d+) trajectories \((\d+) transitions\) in [\d.]+ min, ([\d.]+) "
                          r"transitions/s; (\d+) failed", proc.stdout)
        if not done:
            report.row("collection, 2 workers", "no result: " + (proc.stderr or proc.stdout)[-200:], ">= 60 /s", False)
        else:
            n, transitions, rate, failed = done[-1]
            report.row(f"collection, 2 workers ({n} trajectories, {transitions} transitions, {failed} failed)",
                       f"{float(rate):.1f} transitions/s", ">= 60 /s", float(rate) >= 60.0 and failed == "0")

    if "twin" not in skip:
        out = args.out or Path(tempfile.mkdtemp(prefix="ecs-speed-"))
        variants = {"planner graph": study.VARIANTS["full"], "fp32 rollout graph": study.VARIANTS["fp32-rollout"]}
        specs = study.goal_specs(["paper"])
        tool = config.cell.tool
        paths = study.write_goals(specs, [tool], out, config.cell.table_height_m)
        try:
            records, source = study.open_study(out, args)
        except study.StudyError as exc:
            print(f"speed_acceptance: {exc}", file=sys.stderr)
            return 2
        seeds = study.seeds_list(args.runs)
        jobs = study.plan_jobs(specs, [tool], variants, seeds, study.done_keys(records))
        print(f"twin: {len(records)} runs on record in {out}, {len(jobs)} to go", flush=True)
        records += study.run_study(jobs, paths, out, variants, args.parallel, log=lambda m: print("   ", m, flush=True),
                                   source=source)
        for row in graph_iou_rows(study.summarise(records), GOALS):
            report.row(*row)
        failed = [r for r in records if r["exit_reason"] != study.SUCCESS]
        report.row("twin runs that did not reach the goal", f"{len(failed)} of {len(records)}", "0", not failed)
        summaries = [json.loads((Path(r["run_dir"]) / "summary.json").read_text()) for r in records
                     if r["variant"] == "planner graph" and r["run_dir"]]
        ours = [s["action_overhead_ms_median"] for s in summaries if "action_overhead_ms_median" in s]
        rate = [s["actions_per_s"] for s in summaries if "actions_per_s" in s]
        if ours:
            report.row("action time outside move, settle, dwell (median of runs)", f"{np.median(ours):.0f} ms",
                       "<= 40 ms", float(np.median(ours)) <= 40.0)
            report.row("actions per second while servoing (median of runs)", f"{np.median(rate):.2f}", "-", None)
        phases = [s["action_phases_ms_median"] for s in summaries if "action_phases_ms_median" in s]
        if phases:
            print("    phases (ms, median over runs): " + ", ".join(
                f"{k} {np.median([p.get(k, 0.0) for p in phases]):.0f}" for k in phases[0]))
    return report.summary()


def graph_iou_rows(summary: list[dict], goals) -> list[tuple]:
    """(name, value, target, ok) per goal: the planner graph's mean IoU beside the fp32 rollout graph's. A goal
    without runs of both (a study stopped early: disk, a killed run) is a failed row that says so."""
    cells = {(r["goal"], r["variant"]): r for r in summary}
    out = []
    for g in goals:
        a, b = cells.get((g, "planner graph")), cells.get((g, "fp32 rollout graph"))
        if a is None or b is None:
            missing = " and ".join(name for name, r in (("planner graph", a), ("fp32 rollout graph", b)) if r is None)
            out.append((f"{g}: mean IoU planner graph / fp32", f"no runs of the {missing} (run again to resume)",
                        "within 0.01", False))
            continue
        out.append((f"{g}: mean IoU planner graph / fp32 ({a['runs']} / {b['runs']} seeds)",
                    f"{a['iou_mean']:.3f} / {b['iou_mean']:.3f}", "within 0.01",
                    abs(a["iou_mean"] - b["iou_mean"]) <= 0.01))
    return out


if __name__ == "__main__":
    sys.exit(main())
