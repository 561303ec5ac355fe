"""Building ecs messages from numpy data and reading them back, one way everywhere."""
from __future__ import annotations

import numpy as np

from ecs_runtime import ecs_lcm


def cloud_message(points: np.ndarray, seq: int, source: int, frame: str, utime: int) -> ecs_lcm.point_cloud_t:
    msg = ecs_lcm.point_cloud_t()
    data = np.ascontiguousarray(points, dtype="<f4").tobytes()
    msg.utime, msg.seq, msg.source, msg.frame = utime, seq, source, frame
    msg.num_points, msg.num_bytes, msg.data = len(points), len(data), data
    return msg


def cloud_points(msg: ecs_lcm.point_cloud_t) -> np.ndarray:
    """(N, 3) float64 points of a cloud decoded by channels.decode_as (which checks that its bytes hold them)."""
    return np.frombuffer(msg.data, "<f4").reshape(-1, 3).astype(float)
