"""Planner graphs: the rollout graphs less what Eq. 3 never reads (the wrench head), at the precision a measured
check picks, recorded in the model's metadata (ecs_runtime.model.metadata.Planner).

The check, on recorded states (the planner_inputs.npz every run writes): each candidate precision's MPPI decision
against the fp32 rollout graph's, with the same noise and warm start (median first-action change, translation and
rotation), its line endpoints against fp32 on the first iteration's samples, and its speed at the runtime's batch
size, interleaved with the others. The fastest candidate within the limits wins; fp32 (the pruned graph computes
exactly what the rollout graph does) always qualifies. Without recorded states only fp32 is built.
"""
from __future__ import annotations

import dataclasses
import logging
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from ecs_runtime import se3
from ecs_runtime.config import EcsConfig
from ecs_runtime.model import metadata as md
from ecs_runtime.model.anchor import AnchoredModel
from ecs_runtime.model.base import ModelInput
from ecs_runtime.model.onnx_model import OnnxContactModel, open_session
from ecs_runtime.planning import cost as eq3
from ecs_runtime.planning.mppi import Mppi
from ecs_runtime.planning.report import PLANNER_INPUT_FIELDS

OPTIONAL = ("pivot", "line_offset")  # fields files recorded before them lack (read as zeros)

CANDIDATE_FILES = {"fp32": "planner_T{T}.onnx", "int8": "planner_T{T}_int8.onnx",
                   "int8-per-channel": "planner_T{T}_int8pc.onnx"}


class PlannerCheckError(ValueError):
    """Recorded states that cannot be used, or a model without rollout graphs; the message names it."""


@dataclasses.dataclass(frozen=True)
class Limits:
    first_action_mm: float = 0.2  # median change of MPPI's first action against fp32, translation ...
    first_action_mrad: float = 1.0  # ... and rotation


def prune(rollout_path: Path, out_path: Path) -> None:
    import onnx
    from onnx import utils
    model = onnx.load(str(rollout_path))
    pruned = utils.Extractor(model).extract_model(list(md.ROLLOUT_INPUTS), list(md.PLANNER_OUTPUTS))
    onnx.save(pruned, str(out_path))


def quantize(fp32_path: Path, out_path: Path, per_channel: bool) -> None:
    """Dynamic int8: weights quantised once, activations per run (no calibration set needed)."""
    from onnxruntime.quantization import QuantType, quantize_dynamic
    quiet = logging.getLogger().level
    logging.getLogger().setLevel(logging.ERROR)  # its advice to pre-process: shape inference adds nothing here
    try:
        quantize_dynamic(str(fp32_path), str(out_path), weight_type=QuantType.QInt8, per_channel=per_channel)
    finally:
        logging.getLogger().setLevel(quiet)


def load_states(paths: list[Path], limit: int | None = None, num_points: int | None = None) -> dict[str, np.ndarray]:
    """planner_inputs.npz files -> one array per field, stacked over every action of every run. A file that is not
    one, or whose shapes disagree with the others' (or with num_points), is a PlannerCheckError naming it."""
    parts: dict[str, list[np.ndarray]] = {name: [] for name in PLANNER_INPUT_FIELDS}
    first: dict[str, tuple] = {}
    for path in paths:
        try:
            with np.load(path) as data:
                missing = [n for n in PLANNER_INPUT_FIELDS if n not in data.files and n not in OPTIONAL]
                if missing:
                    raise PlannerCheckError(f"{path}: not a planner_inputs file (no {missing[0]!r})")
                arrays = {name: np.asarray(data[name], float) for name in PLANNER_INPUT_FIELDS if name in data.files}
                # Recorded before samples could turn about the contact: they turned about the EE origin.
                arrays.setdefault("pivot", np.zeros((len(arrays["action"]), 3)))
                arrays.setdefault("line_offset", np.zeros((len(arrays["action"]), 3)))  # and moved no line
        except PlannerCheckError:
            raise
        except (OSError, ValueError, EOFError) as exc:
            raise PlannerCheckError(f"{path}: cannot read recorded planner inputs: {exc}") from None
        n = len(arrays["action"])
        expected = {"cloud_ee": (n, num_points or -1, 3), "wrench_history": (n, 4, 6), "T_world_ee": (n, 4, 4),
                    "goal_window": (n, -1, 2, 3), "warm_start": (n, -1, 6), "pivot": (n, 3), "line_offset": (n, 3),
                    "action": (n, 6)}
        for name, shape in expected.items():
            got = arrays[name].shape
            if len(got) != len(shape) or any(e not in (-1, g) for e, g in zip(shape, got)):
                raise PlannerCheckError(f"{path}: {name} has shape {list(got)}, expected {list(shape)} "
                                        f"(-1: any; {num_points} points per cloud for this model)")
            if first.setdefault(name, got[1:]) != got[1:]:
                raise PlannerCheckError(f"{path}: {name} has shape {list(got)}, the files before it "
                                        f"{[n, *first[name]]}")
            if not np.all(np.isfinite(arrays[name])):
                raise PlannerCheckError(f"{path}: {name} holds non-finite values")
        for name in PLANNER_INPUT_FIELDS:
            parts[name].append(arrays[name])
    if not parts["action"]:
        return {}
    states = {name: np.concatenate(v) for name, v in parts.items()}
    if limit is not None and len(states["action"]) > limit:  # spread over the runs, not the first run's start
        pick = np.linspace(0, len(states["action"]) - 1, limit).round().astype(int)
        states = {name: v[pick] for name, v in states.items()}
    return states


def interleaved_median_ms(fns: dict, repeats: int) -> dict:
    """Median ms of each function over `repeats` rounds, each round running every function once (after a warm-up
    call of each), so a noisy host slows every candidate alike."""
    for fn in fns.values():
        fn()
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: 1e3 * float(np.median(v)) for k, v in times.items()}


def check_candidates(model_dir: Path, files: dict[str, Path], horizon: int, states: dict[str, np.ndarray],
                     config: EcsConfig, repeats: int = 15) -> dict[str, dict]:
    """Per candidate: median ms per batch at the runtime's K, and (with states) the decision and line figures."""
    rc = config.runtime
    threads = rc.model.threads
    points = md.read_metadata(Path(model_dir) / "metadata.json").num_points
    ref = OnnxContactModel(model_dir, horizon, points, threads=threads, planner_graph=False)
    models = {}
    for name, path in files.items():
        m = OnnxContactModel(model_dir, horizon, points, threads=threads, planner_graph=False)
        m.planner_session = open_session(path, threads)
        models[name] = m
    K = rc.mppi.num_samples
    rng = np.random.default_rng(0)
    sigma = np.asarray(rc.mppi.noise_sigma, float)
    probe_actions = np.clip(rng.normal(size=(K, horizon, 6)) * sigma, -np.asarray(rc.mppi.action_max),
                            np.asarray(rc.mppi.action_max))
    encode = lambda i: ref.encode(ModelInput(states["cloud_ee"][i].astype(float), states["wrench_history"][i],
                                             states["T_world_ee"][i]))
    probe_state = encode(0) if states else ref.encode(ModelInput(
        np.random.default_rng(1).normal(0.0, 0.05, (points, 3)), np.zeros((4, 6)), np.eye(4)))
    fns = {"rollout graph": lambda: ref.rollout(probe_state, probe_actions)}
    fns.update({name: (lambda m=m: m.plan_rollout(probe_state, probe_actions)) for name, m in models.items()})
    ms = interleaved_median_ms(fns, repeats)
    out = {name: {"ms_per_batch": round(ms[name], 3)} for name in models}
    out["rollout graph"] = {"ms_per_batch": round(ms["rollout graph"], 3)}
    if not states:
        return out
    workspace = eq3.planner_workspace(config.bridge.guard)
    shifts = {name: ([], []) for name in models}
    line_err = {name: [] for name in models}
    for i in range(len(states["action"])):
        state = encode(i)
        T0, goals = states["T_world_ee"][i], states["goal_window"][i][:horizon]
        if len(goals) < horizon:  # recorded at a shorter horizon: the last goal repeats, as goal_window does
            goals = np.concatenate([goals, np.repeat(goals[-1:], horizon - len(goals), axis=0)])
        warm = np.zeros((horizon, 6))
        recorded = states["warm_start"][i][:horizon]
        warm[:len(recorded)] = recorded

        pivot = states["pivot"][i]
        anchored = {name: AnchoredModel(m, states["line_offset"][i]) for name, m in [("ref", ref), *models.items()]}

        def decide(model, full):  # as the runtime decides: samples turn about the recorded pivot, lines anchored
            mppi = Mppi(dataclasses.replace(rc.mppi, horizon=horizon, seed=1000 + i))
            mppi.mean = se3.action_at_point(warm, pivot)
            plan = mppi.plan(lambda A: eq3.rollout_cost(model, state, T0, se3.action_about_point(A, pivot), goals,
                                                        rc.cost, workspace, full=full)[0])
            return se3.action_about_point(plan.action, pivot)
        reference = decide(anchored["ref"], True)
        samples = np.clip(warm + np.random.default_rng(i).normal(size=(K, horizon, 6)) * sigma,
                          -np.asarray(rc.mppi.action_max), np.asarray(rc.mppi.action_max))
        ref_line = ref.rollout(state, samples).line_ee
        for name, m in models.items():
            delta = decide(anchored[name], False) - reference
            shifts[name][0].append(1e3 * np.linalg.norm(delta[:3]))
            shifts[name][1].append(1e3 * np.linalg.norm(delta[3:]))
            line_err[name].append(np.linalg.norm(m.plan_rollout(state, samples).line_ee - ref_line, axis=-1).ravel())
    for name in models:
        err = 1e3 * np.concatenate(line_err[name])
        out[name].update({"first_action_mm_median": round(float(np.median(shifts[name][0])), 4),
                          "first_action_mrad_median": round(float(np.median(shifts[name][1])), 4),
                          "first_action_mm_max": round(float(np.max(shifts[name][0])), 4),
                          "line_mm_mean": round(float(err.mean()), 4), "line_mm_max": round(float(err.max()), 4)})
    return out


def make_planner(model_dir: Path, config: EcsConfig, inputs: list[Path] = (), *, precision: str = "auto",
                 limits: Limits = Limits(), max_states: int = 24, repeats: int = 15, log=print) -> md.Planner:
    """Builds the planner graphs of a model folder, checks them, writes the choice into its metadata.json."""
    model_dir = Path(model_dir)
    meta = md.read_metadata(model_dir / "metadata.json")
    if precision != "auto" and precision not in md.PRECISIONS:
        raise PlannerCheckError(f"precision {precision!r}: expected auto or one of {list(md.PRECISIONS)}")
    states = load_states([Path(p) for p in inputs], max_states, meta.num_points)
    wanted = md.PRECISIONS if precision == "auto" else ("fp32", precision)
    if not states:
        if precision not in ("auto", "fp32"):
            raise PlannerCheckError(f"precision {precision} needs recorded states to check it against fp32 "
                                    "(--inputs runs/*/planner_inputs.npz)")
        wanted = ("fp32",)
    with tempfile.TemporaryDirectory(dir=model_dir, prefix=".planner-") as work:
        work = Path(work)  # candidates are built and checked here; the model folder changes only at the end
        checks, eligible = {}, set(wanted)
        for T in sorted(meta.rollouts):
            files = {name: work / CANDIDATE_FILES[name].format(T=T) for name in wanted}
            prune(model_dir / meta.rollouts[T].file, files["fp32"])
            for name in wanted:
                if name != "fp32":
                    quantize(files["fp32"], files[name], per_channel=name == "int8-per-channel")
            result = check_candidates(model_dir, files, T, states, config, repeats)
            checks[str(T)] = result
            within = {n for n in wanted if n == "fp32" or (
                result[n]["first_action_mm_median"] <= limits.first_action_mm
                and result[n]["first_action_mrad_median"] <= limits.first_action_mrad)}
            if precision != "auto" and precision not in within:
                raise PlannerCheckError(f"T = {T}: {precision} moves MPPI's first action by "
                                        f"{result[precision]['first_action_mm_median']} mm / "
                                        f"{result[precision]['first_action_mrad_median']} mrad (median), over the "
                                        f"limits {limits.first_action_mm} mm / {limits.first_action_mrad} mrad")
            eligible &= within
            log(f"T = {T}: " + "; ".join(f"{n} {r['ms_per_batch']:.2f} ms" + (
                f", first action {r['first_action_mm_median']:.3f} mm / {r['first_action_mrad_median']:.3f} mrad"
                if "first_action_mm_median" in r else "") for n, r in result.items()))
        # One precision for every horizon, within the limits at each: the fastest over all of them (fp32, exact,
        # always qualifies); planner graphs of other precisions leave the folder.
        final = precision if precision != "auto" else min(
            eligible, key=lambda n: sum(checks[str(T)][n]["ms_per_batch"] for T in meta.rollouts))
        log(f"planner precision: {final}")
        graphs = {}
        for T in sorted(meta.rollouts):
            name = CANDIDATE_FILES[final].format(T=T)
            os.replace(work / name, model_dir / name)
            graphs[T] = md.GraphSpec(name, dict(meta.rollouts[T].inputs),
                                     {k: v for k, v in meta.rollouts[T].outputs.items() if k in md.PLANNER_OUTPUTS})
    keep = {g.file for g in graphs.values()}
    for stale in model_dir.glob("planner_T*.onnx"):
        if stale.name not in keep:
            stale.unlink()
    rc = config.runtime
    check = {"states": len(states.get("action", [])), "sources": sorted({str(Path(p).parent.name) for p in inputs}),
             "num_samples": rc.mppi.num_samples, "threads": rc.model.threads, "iterations": rc.mppi.iterations,
             "limits": dataclasses.asdict(limits), "by_horizon": checks,
             "note": "ms per batch: median of interleaved runs on the host that built it"}
    planner = md.Planner(final, graphs, check)
    dataclasses.replace(meta, planner=planner).write(model_dir / "metadata.json")
    return planner
