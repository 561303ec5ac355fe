"""ecs-camera: a RealSense D435 (pyrealsense2, the [camera] extra) publishing point_cloud_t on ECS_CAMERA_CLOUD,
the same messages as the twin's camera: depth -> points with the device intrinsics, decimated, cropped to a box
in the camera frame, stamped with the frame's capture time; at camera_node.rate_hz, and at once for each
camera_request_t (the device's next frame). Exits 1 with a clear message when no device is there.
Never run against a real camera here (README)."""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ecs_runtime import channels, ecs_lcm
from ecs_runtime.bus import BusError, now_utime, open_bus
from ecs_runtime.clock import handle_pending
from ecs_runtime.config import CameraNodeConfig, EcsConfig, add_config_args, config_from_args
from ecs_runtime.messages import cloud_message


def depth_to_points(depth_m: np.ndarray, fx: float, fy: float, cx: float, cy: float, decimation: int,
                    roi_min_m, roi_max_m) -> np.ndarray:
    """(H, W) depth in m (0 or NaN = invalid) -> (N, 3) float32 points, optical frame, decimated and cropped."""
    d = np.asarray(depth_m, float)[::decimation, ::decimation]
    v, u = np.mgrid[0:d.shape[0], 0:d.shape[1]]
    u = u * decimation + (decimation - 1) / 2.0  # pixel centre of the kept sample, full-resolution coordinates
    v = v * decimation + (decimation - 1) / 2.0
    valid = np.isfinite(d) & (d > 0)
    z = d[valid]
    pts = np.column_stack([(u[valid] - cx) * z / fx, (v[valid] - cy) * z / fy, z])
    keep = np.all((pts >= roi_min_m) & (pts <= roi_max_m), axis=1)
    return pts[keep].astype(np.float32)



def open_device(cfg: CameraNodeConfig):
    """-> (pipeline, depth scale, intrinsics). Raises RuntimeError naming the problem."""
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise RuntimeError("pyrealsense2 is not installed (pip install 'ecs[camera]')") from None
    if len(rs.context().query_devices()) == 0:
        raise RuntimeError("no RealSense device present")
    pipeline = rs.pipeline()
    rs_cfg = rs.config()
    rs_cfg.enable_stream(rs.stream.depth, cfg.width_px, cfg.height_px, rs.format.z16, cfg.fps)
    profile = pipeline.start(rs_cfg)
    scale = profile.get_device().first_depth_sensor().get_depth_scale()
    intr = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
    return pipeline, scale, intr


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="ecs-camera", description=__doc__)
    add_config_args(parser)
    args = parser.parse_args(argv)
    config = config_from_args(args, EcsConfig, "ecs-camera")
    cfg = config.camera_node
    try:
        bus = open_bus(config.lcm.url)
        pipeline, scale, intr = open_device(cfg)
    except (RuntimeError, BusError) as exc:
        print(f"ecs-camera: {exc}", file=sys.stderr)
        return 1
    try:
        stream(pipeline, scale, intr, cfg, bus)
    except KeyboardInterrupt:
        return 0
    finally:
        pipeline.stop()
    return 0


def stream(pipeline, scale: float, intr, cfg: CameraNodeConfig, bus, max_frames: int | None = None) -> int:
    """Publishes a frame every 1 / rate_hz, and the next frame the device captures after each camera_request_t
    (the runtime asks when the arm has settled). Returns the frames published (max_frames: stop after as many)."""
    requested = []

    def on_request(channel, data):
        try:
            channels.decode_as(ecs_lcm.camera_request_t, data, channel)
        except ValueError as exc:
            print(f"ecs-camera: dropped a request: {exc}", file=sys.stderr)
            return
        requested.append(True)
    bus.subscribe(channels.CAMERA_REQUEST, on_request)
    seq, period = 0, 1.0 / cfg.rate_hz
    while max_frames is None or seq < max_frames:
        deadline = time.monotonic() + period
        frames = pipeline.wait_for_frames()
        depth = frames.get_depth_frame()
        # The frame's own timestamp (ms, host-synchronised) is the capture time.
        utime = int(depth.get_timestamp() * 1000) or now_utime()
        points = depth_to_points(np.asanyarray(depth.get_data()) * scale, intr.fx, intr.fy, intr.ppx, intr.ppy,
                                 cfg.decimation, cfg.roi_min_m, cfg.roi_max_m)
        seq += 1
        bus.publish(channels.CAMERA_CLOUD,
                    cloud_message(points, seq, ecs_lcm.point_cloud_t.SOURCE_CAMERA, "camera", utime).encode())
        requested.clear()
        while not requested and (left := deadline - time.monotonic()) > 0:
            handle_pending(bus, min(left, 0.01))
    return seq


if __name__ == "__main__":
    sys.exit(main())
