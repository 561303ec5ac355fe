"""The model's metadata file (ecs_runtime/models/<name>/metadata.json): what the exported graphs expect and produce.

The graphs work in normalised units; the runtime applies the normalisation recorded here, so a metadata file that
disagrees with its graphs or with the runtime's config must stop the runtime at start, naming the disagreement.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from ecs_runtime.files import InputFileError, read_text

FORMAT = "ecs-contact-model/1"
WRENCH_HISTORY = 4  # the encoder's wrench input is the 4 most recent filtered wrenches (paper appendix A)

ENCODER_INPUTS = ("cloud", "wrench_history")
VISION_ONLY_ENCODER_INPUTS = ("cloud",)  # the Vision-Only variant's encoder takes no wrench
ENCODER_OUTPUTS = ("z", "contact_probability", "contact_line", "ee_wrench")
ROLLOUT_INPUTS = ("z0", "actions")
ROLLOUT_OUTPUTS = ("contact_probability", "contact_line", "ee_wrench", "action_offset")
# The planner graph: the rollout less what Eq. 3 never reads (the wrench head), at the precision its check chose.
PLANNER_OUTPUTS = ("contact_probability", "contact_line", "action_offset")
PRECISIONS = ("fp32", "int8", "int8-per-channel")


class ModelMetadataError(ValueError):
    """The model on disk does not match what the runtime expects; the message names the mismatch."""


# name -> length of the vector
_NORMALIZATION_SIZES = {
    "cloud_center_m": 3, "wrench_mean": 6 * WRENCH_HISTORY, "wrench_std": 6 * WRENCH_HISTORY,
    "action_mean": 6, "action_std": 6, "offset_mean": 6, "offset_std": 6, "line_mean": 6, "line_std": 6,
    "label_wrench_mean": 6, "label_wrench_std": 6,
}


@dataclasses.dataclass(frozen=True)
class Normalization:
    cloud_center_m: np.ndarray
    cloud_scale_m: float
    wrench_mean: np.ndarray  # (24,) flattened 4 x 6 history
    wrench_std: np.ndarray
    action_mean: np.ndarray
    action_std: np.ndarray
    offset_mean: np.ndarray
    offset_std: np.ndarray
    line_mean: np.ndarray  # (6,) both endpoints, EE frame
    line_std: np.ndarray
    label_wrench_mean: np.ndarray
    label_wrench_std: np.ndarray

    def to_dict(self) -> dict:
        out = {k: np.asarray(getattr(self, k), float).tolist() for k in _NORMALIZATION_SIZES}
        out["cloud_scale_m"] = float(self.cloud_scale_m)
        return out

    @classmethod
    def from_dict(cls, data: dict, where: str = "normalization") -> "Normalization":
        if not isinstance(data, dict):
            raise ModelMetadataError(f"{where}: expected a table of statistics")
        expected = set(_NORMALIZATION_SIZES) | {"cloud_scale_m"}
        missing, unknown = sorted(expected - set(data)), sorted(set(data) - expected)
        if missing:
            raise ModelMetadataError(f"{where}: missing {missing[0]!r}")
        if unknown:
            raise ModelMetadataError(f"{where}: unknown entry {unknown[0]!r}")
        values = {}
        for key, size in _NORMALIZATION_SIZES.items():
            try:
                v = np.asarray(data[key], float)
            except (TypeError, ValueError):
                raise ModelMetadataError(f"{where}.{key}: not a list of numbers") from None
            if v.shape != (size,):
                raise ModelMetadataError(f"{where}.{key}: expected {size} numbers, got shape {v.shape}")
            if not np.all(np.isfinite(v)):
                raise ModelMetadataError(f"{where}.{key}: not finite")
            if key.endswith("_std") and np.any(v <= 0):
                raise ModelMetadataError(f"{where}.{key}: standard deviations must be > 0")
            values[key] = v
        scale = data["cloud_scale_m"]
        if not isinstance(scale, (int, float)) or not math.isfinite(scale) or scale <= 0:
            raise ModelMetadataError(f"{where}.cloud_scale_m: must be a positive number, got {scale!r}")
        return cls(cloud_scale_m=float(scale), **values)

    # The runtime's side of the normalisation, over arrays of any leading shape.
    def cloud(self, points: np.ndarray) -> np.ndarray:
        return ((points - self.cloud_center_m) / self.cloud_scale_m).astype(np.float32)

    def wrench_history(self, history: np.ndarray) -> np.ndarray:
        flat = np.asarray(history).reshape(*np.shape(history)[:-2], 6 * WRENCH_HISTORY)
        return ((flat - self.wrench_mean) / self.wrench_std).astype(np.float32)

    def action(self, actions: np.ndarray) -> np.ndarray:
        return ((actions - self.action_mean) / self.action_std).astype(np.float32)

    def line_out(self, line: np.ndarray) -> np.ndarray:
        return line * self.line_std + self.line_mean

    def wrench_out(self, wrench: np.ndarray) -> np.ndarray:
        return wrench * self.label_wrench_std + self.label_wrench_mean

    def offset_out(self, offset: np.ndarray) -> np.ndarray:
        return offset * self.offset_std + self.offset_mean


@dataclasses.dataclass(frozen=True)
class GraphSpec:
    file: str
    inputs: dict[str, list[int]]  # name -> shape, -1 = dynamic (the batch)
    outputs: dict[str, list[int]]


@dataclasses.dataclass(frozen=True)
class Planner:
    """The graphs MPPI's samples go through (ecs_train.planner builds them from the rollout graphs): one per
    horizon, the precision chosen, and the check that chose it (speed and decisions against fp32, measured)."""
    precision: str
    graphs: dict[int, GraphSpec]
    check: dict

    def to_dict(self) -> dict:
        return {"precision": self.precision,
                "graphs": {str(t): dataclasses.asdict(g) for t, g in sorted(self.graphs.items())},
                "check": self.check}


@dataclasses.dataclass(frozen=True)
class ModelMetadata:
    variant: str
    latent_size: int
    num_points: int
    trained_horizon: int
    predicts_offset: bool
    encoder: GraphSpec
    rollouts: dict[int, GraphSpec]  # horizon -> graph
    normalization: Normalization
    cloud: dict  # the cloud settings the model was trained on (dataset.cloud)
    dataset_manifest_sha256: str
    git_commit: str
    evaluation: dict
    training: dict = dataclasses.field(default_factory=dict)  # how it was trained: time, epochs, data size
    planner: Planner | None = None  # without one, MPPI's samples go through the rollout graphs

    def to_dict(self) -> dict:
        return {
            "format": FORMAT, "variant": self.variant, "latent_size": self.latent_size, "num_points": self.num_points,
            "wrench_history": WRENCH_HISTORY, "trained_horizon": self.trained_horizon,
            "predicts_offset": self.predicts_offset, "encoder": dataclasses.asdict(self.encoder),
            "rollouts": {str(t): dataclasses.asdict(g) for t, g in sorted(self.rollouts.items())},
            "normalization": self.normalization.to_dict(), "cloud": self.cloud,
            "dataset_manifest_sha256": self.dataset_manifest_sha256, "git_commit": self.git_commit,
            "evaluation": self.evaluation, "training": self.training,
            **({"planner": self.planner.to_dict()} if self.planner is not None else {}),
        }

    def write(self, path: Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")


def _graph(data, where: str, inputs: tuple[str, ...], outputs: tuple[str, ...],
           other_inputs: tuple[str, ...] | None = None) -> GraphSpec:
    if not isinstance(data, dict) or not isinstance(data.get("file"), str):
        raise ModelMetadataError(f"{where}: expected a table with a 'file'")
    if other_inputs is not None and isinstance(data.get("inputs"), dict) and tuple(data["inputs"]) == other_inputs:
        inputs = other_inputs
    for kind, names in (("inputs", inputs), ("outputs", outputs)):
        got = data.get(kind)
        if not isinstance(got, dict) or tuple(got) != names:
            raise ModelMetadataError(f"{where}.{kind}: expected names {list(names)}, got "
                                     f"{list(got) if isinstance(got, dict) else got!r}")
    return GraphSpec(data["file"], {k: list(v) for k, v in data["inputs"].items()},
                     {k: list(v) for k, v in data["outputs"].items()})


def _planner(data, where: str) -> Planner:
    if not isinstance(data, dict) or not isinstance(data.get("graphs"), dict) or not data["graphs"]:
        raise ModelMetadataError(f"{where}: expected a table with 'precision', 'graphs' and 'check'")
    if data.get("precision") not in PRECISIONS:
        raise ModelMetadataError(f"{where}.precision: {data.get('precision')!r}, expected one of {list(PRECISIONS)}")
    if not all(isinstance(t, str) and t.isdigit() for t in data["graphs"]):
        raise ModelMetadataError(f"{where}.graphs: keys must be horizons (integers)")
    graphs = {int(t): _graph(g, f"{where}.graphs.{t}", ROLLOUT_INPUTS, PLANNER_OUTPUTS)
              for t, g in data["graphs"].items()}
    return Planner(data["precision"], graphs, data.get("check") or {})


def read_metadata(path: Path) -> ModelMetadata:
    path = Path(path)
    try:
        data = json.loads(read_text(path, "model metadata"))
    except InputFileError as exc:
        raise ModelMetadataError(f"model metadata not found: {path}" if exc.not_found else str(exc)) from None
    except json.JSONDecodeError as exc:
        raise ModelMetadataError(f"{path}: not valid JSON: {exc}") from None
    except RecursionError:
        raise ModelMetadataError(f"{path}: not valid JSON: nested too deeply") from None
    if not isinstance(data, dict):
        raise ModelMetadataError(f"{path}: expected a JSON object")
    if data.get("format") != FORMAT:
        raise ModelMetadataError(f"{path}: format {data.get('format')!r}, this runtime reads {FORMAT!r}")
    if data.get("wrench_history") != WRENCH_HISTORY:
        raise ModelMetadataError(f"{path}: wrench_history {data.get('wrench_history')!r}, the runtime feeds "
                                 f"{WRENCH_HISTORY} wrenches")
    for key in ("latent_size", "num_points", "trained_horizon"):
        if not isinstance(data.get(key), int) or data[key] <= 0:
            raise ModelMetadataError(f"{path}: {key} must be a positive integer, got {data.get(key)!r}")
    rollouts = data.get("rollouts")
    if not isinstance(rollouts, dict) or not rollouts:
        raise ModelMetadataError(f"{path}: no rollout graphs listed")
    try:
        horizons = {int(t): g for t, g in rollouts.items()}
    except ValueError:
        raise ModelMetadataError(f"{path}: rollout keys must be horizons (integers)") from None
    return ModelMetadata(
        planner=_planner(data.get("planner"), f"{path}: planner") if "planner" in data else None,
        variant=str(data.get("variant")), latent_size=data["latent_size"], num_points=data["num_points"],
        trained_horizon=data["trained_horizon"], predicts_offset=bool(data.get("predicts_offset")),
        encoder=_graph(data.get("encoder"), f"{path}: encoder", ENCODER_INPUTS, ENCODER_OUTPUTS,
                       VISION_ONLY_ENCODER_INPUTS),
        rollouts={t: _graph(g, f"{path}: rollouts.{t}", ROLLOUT_INPUTS, ROLLOUT_OUTPUTS) for t, g in horizons.items()},
        normalization=Normalization.from_dict(data.get("normalization"), f"{path}: normalization"),
        cloud=data.get("cloud") or {}, dataset_manifest_sha256=str(data.get("dataset_manifest_sha256")),
        git_commit=str(data.get("git_commit")), evaluation=data.get("evaluation") or {},
        training=data.get("training") or {})
