"""The learned model through onnxruntime: the encoder graph and one batched rollout graph per planning horizon.

Opening a model checks its metadata against the graphs and against what the runtime will feed it; any mismatch is a
ModelMetadataError naming it, raised before anything moves.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import onnxruntime as ort

from ecs_runtime.model import metadata as md
from ecs_runtime.model.base import Features, ModelInput, Rollout


@dataclasses.dataclass(frozen=True)
class LatentState:
    z: np.ndarray  # (latent,)
    features: Features


def open_session(path: Path, threads: int) -> ort.InferenceSession:
    opts = ort.SessionOptions()
    if threads:
        opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    try:
        return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types for missing and malformed files
        raise md.ModelMetadataError(f"{path}: cannot load the ONNX graph: {str(exc).splitlines()[0]}") from None


def _check_graph(session: ort.InferenceSession, spec: md.GraphSpec, where: str) -> None:
    for kind, got, expected in (("inputs", session.get_inputs(), spec.inputs),
                                ("outputs", session.get_outputs(), spec.outputs)):
        names = [a.name for a in got]
        if names != list(expected):
            raise md.ModelMetadataError(f"{where}: graph {kind} are {names}, metadata says {list(expected)}")
        for arg in got:
            graph_shape = [d if isinstance(d, int) else -1 for d in arg.shape]
            if graph_shape != list(expected[arg.name]):
                raise md.ModelMetadataError(f"{where}: {arg.name} has shape {graph_shape} in the graph, "
                                            f"{expected[arg.name]} in the metadata")


class OnnxContactModel:
    def __init__(self, model_dir: Path, horizon: int, num_points: int, cloud_settings: dict | None = None,
                 threads: int = 0, planner_graph: bool = True):
        model_dir = Path(model_dir)
        self.meta = md.read_metadata(model_dir / "metadata.json")
        self.name = f"onnx:{self.meta.variant}"
        where = f"model {model_dir}"
        if self.meta.num_points != num_points:
            raise md.ModelMetadataError(f"{where}: trained on {self.meta.num_points} points per cloud, the runtime "
                                        f"prepares {num_points} (dataset.cloud.num_points)")
        if cloud_settings is not None:
            for key, value in cloud_settings.items():
                if key in self.meta.cloud and not np.allclose(np.asarray(self.meta.cloud[key], float),
                                                              np.asarray(value, float)):
                    raise md.ModelMetadataError(f"{where}: trained with cloud {key} = {self.meta.cloud[key]}, the "
                                                f"runtime uses {value}")
        if horizon not in self.meta.rollouts:
            raise md.ModelMetadataError(f"{where}: no rollout graph for horizon T = {horizon} "
                                        f"(has {sorted(self.meta.rollouts)})")
        self.horizon = horizon
        self.encoder = open_session(model_dir / self.meta.encoder.file, threads)
        _check_graph(self.encoder, self.meta.encoder, f"{where}: {self.meta.encoder.file}")
        spec = self.meta.rollouts[horizon]
        self.rollout_session = open_session(model_dir / spec.file, threads)
        _check_graph(self.rollout_session, spec, f"{where}: {spec.file}")
        z = self.meta.latent_size
        if spec.inputs["z0"][-1] != z or self.meta.encoder.outputs["z"][-1] != z:
            raise md.ModelMetadataError(f"{where}: latent size {z} does not match the graphs")
        if spec.inputs["actions"][1] != horizon:
            raise md.ModelMetadataError(f"{where}: {spec.file} takes T = {spec.inputs['actions'][1]}, not {horizon}")
        self.norm = self.meta.normalization
        # MPPI's samples go through the planner graph where the model has one for this horizon; the chosen sequence
        # through the full rollout (its wrench feeds the compensation and the published prediction).
        self.planner_session = None
        self.planner_precision = "fp32 (rollout graph)"
        planner = self.meta.planner
        if planner_graph and planner is not None and horizon in planner.graphs:
            pspec = planner.graphs[horizon]
            self.planner_session = open_session(model_dir / pspec.file, threads)
            _check_graph(self.planner_session, pspec, f"{where}: {pspec.file}")
            if pspec.inputs != spec.inputs:
                raise md.ModelMetadataError(f"{where}: {pspec.file} takes {pspec.inputs}, the rollout graph "
                                            f"{spec.inputs}")
            self.planner_precision = planner.precision

    def encode_batch(self, cloud_ee: np.ndarray, wrench_history: np.ndarray) -> tuple[np.ndarray, Features]:
        """(B, P, 3), (B, 4, 6) -> z (B, latent) and the features at t = 0."""
        feed = {"cloud": self.norm.cloud(cloud_ee)}
        if "wrench_history" in self.meta.encoder.inputs:
            feed["wrench_history"] = self.norm.wrench_history(wrench_history)
        z, prob, line, wrench = self.encoder.run(None, feed)
        line = self.norm.line_out(line.astype(float)).reshape(-1, 2, 3)
        return z, Features(prob.astype(float), line, self.norm.wrench_out(wrench.astype(float)))

    def encode(self, obs: ModelInput) -> LatentState:
        z, f = self.encode_batch(np.asarray(obs.cloud_ee)[None], np.asarray(obs.wrench_history)[None])
        return LatentState(z[0], Features(f.probability[0], f.line_ee[0], f.wrench[0]))

    def current(self, state: LatentState) -> Features:
        return state.features

    def rollout_batch(self, z0: np.ndarray, actions: np.ndarray, session=None) -> Rollout:
        """z0 (K, latent) or (latent,), actions (K, T, 6) -> Rollout with (K, T) leading dims, through the rollout
        graph or the given session (the planner graph: no wrench output, so the wrench is NaN)."""
        session = session or self.rollout_session
        actions = np.asarray(actions)
        if actions.shape[1] != self.horizon:
            raise ValueError(f"rollout: model opened for T = {self.horizon}, got actions of T = {actions.shape[1]}")
        z0 = np.ascontiguousarray(np.broadcast_to(z0, (len(actions), np.shape(z0)[-1])), dtype=np.float32)
        names = [o.name for o in session.get_outputs()]
        out = dict(zip(names, session.run(None, {"z0": z0, "actions": self.norm.action(actions)})))
        K, T = actions.shape[:2]
        wrench = out.get("ee_wrench")
        return Rollout(out["contact_probability"].astype(float),
                       self.norm.line_out(out["contact_line"].astype(float)).reshape(K, T, 2, 3),
                       self.norm.wrench_out(wrench.astype(float)) if wrench is not None else np.full((K, T, 6), np.nan),
                       self.norm.offset_out(out["action_offset"].astype(float)) if self.meta.predicts_offset
                       else np.zeros((K, T, 6)))

    def rollout(self, state: LatentState, actions: np.ndarray) -> Rollout:
        return self.rollout_batch(state.z, actions)

    def plan_rollout(self, state: LatentState, actions: np.ndarray) -> Rollout:
        """What Eq. 3 reads, for MPPI's samples: probability, line and offset (wrench NaN), through the planner
        graph when there is one."""
        return self.rollout_batch(state.z, actions, self.planner_session)
