"""Finding a calibration sphere of known radius in a depth cloud: plane removal, clustering, sphere fit (open3d
for the first two, least squares for the fit)."""
from __future__ import annotations

import dataclasses

import numpy as np
import open3d as o3d
from scipy.optimize import least_squares

from ecs_runtime.calibration.ft import CalibrationError


@dataclasses.dataclass(frozen=True)
class SphereFit:
    center: np.ndarray  # (3,) in the cloud's frame
    radius_m: float
    rms_m: float
    points: int


def fit_sphere(points: np.ndarray, radius_m: float | None = None) -> SphereFit:
    """Algebraic fit (linear in centre and c = r^2 - |centre|^2), then geometric refinement; radius fixed if given."""
    p = np.asarray(points, float)
    if len(p) < 10:
        raise CalibrationError(f"{len(p)} points are too few for a sphere fit")
    A = np.column_stack([2 * p, np.ones(len(p))])
    sol, *_ = np.linalg.lstsq(A, np.sum(p * p, axis=1), rcond=None)
    center0 = sol[:3]
    if radius_m is None:
        r0 = float(np.sqrt(max(sol[3] + center0 @ center0, 1e-12)))
        res = least_squares(lambda v: np.linalg.norm(p - v[:3], axis=1) - v[3], np.append(center0, r0))
        center, radius = res.x[:3], float(res.x[3])
    else:
        res = least_squares(lambda c: np.linalg.norm(p - c, axis=1) - radius_m, center0)
        center, radius = res.x, radius_m
    rms = float(np.sqrt(np.mean((np.linalg.norm(p - center, axis=1) - radius) ** 2)))
    return SphereFit(center, radius, rms, len(p))


def fit_known_sphere(points: np.ndarray, radius_m: float, inlier_band_m: float, iterations: int = 4):
    """Fixed-radius fit that trims what is not on the sphere (the rod holding it, edge pixels).

    Returns (fit on the inliers, inlier mask). The first guess sits r/2 behind the centroid, away from the camera
    at the origin: a visible cap's centroid is about that far in front of the centre."""
    p = np.asarray(points, float)
    centroid = p.mean(axis=0)
    center = centroid + 0.5 * radius_m * centroid / np.linalg.norm(centroid)
    inliers = np.ones(len(p), bool)
    for _ in range(iterations):
        center = least_squares(lambda c: np.linalg.norm(p[inliers] - c, axis=1) - radius_m, center,
                               loss="soft_l1", f_scale=inlier_band_m).x
        inliers = np.abs(np.linalg.norm(p - center, axis=1) - radius_m) < inlier_band_m
        if inliers.sum() < 10:
            break
    rms = float(np.sqrt(np.mean((np.linalg.norm(p[inliers] - center, axis=1) - radius_m) ** 2))) if inliers.any() \
        else float("inf")
    return SphereFit(center, radius_m, rms, int(inliers.sum())), inliers


def find_sphere(cloud: np.ndarray, radius_m: float, *, plane_distance_m: float = 0.005, cluster_eps_m: float = 0.02,
                min_points: int = 40, min_inlier_fraction: float = 0.6, inlier_band_m: float = 0.008,
                radius_tolerance: float = 0.15, max_rms_m: float = 0.005, max_skew_deg: float = 25.0,
                min_cap_deg: float = 45.0) -> SphereFit:
    """The sphere's centre in the camera frame (the cloud must be in it: the camera is at the origin).

    CalibrationError if it is missing, the wrong size, or only partly seen: a sphere cut off by the image edge or
    hidden in part shows a cap whose mean surface normal leans away from the camera; its centre would be biased.
    """
    cloud = np.asarray(cloud, float)
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    if len(cloud) < min_points:
        raise CalibrationError(f"cloud has {len(cloud)} valid points")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
    # The table is the dominant plane; what is left holds the sphere (and whatever holds it).
    _, inliers = pcd.segment_plane(distance_threshold=plane_distance_m, ransac_n=3, num_iterations=200)
    rest = pcd.select_by_index(inliers, invert=True)
    if len(rest.points) < min_points:
        raise CalibrationError("nothing but the table in view: the sphere is missing")
    labels = np.asarray(rest.cluster_dbscan(eps=cluster_eps_m, min_points=8))
    pts = np.asarray(rest.points)
    best, why = None, "no cluster off the table"
    for label in sorted(set(labels.tolist()) - {-1}):
        cluster = pts[labels == label]
        if len(cluster) < min_points:
            why = f"largest candidate has {len(cluster)} points (need {min_points})"
            continue
        fit, mask = fit_known_sphere(cluster, radius_m, inlier_band_m)
        if fit.points < min_points or mask.mean() < min_inlier_fraction or fit.rms_m > max_rms_m:
            why = (f"candidate fits a {radius_m * 1e3:.0f} mm sphere poorly ({fit.points} of {len(cluster)} points "
                   f"within {inlier_band_m * 1e3:.0f} mm, rms {fit.rms_m * 1e3:.1f} mm)")
            continue
        free = fit_sphere(cluster[mask])
        if abs(free.radius_m - radius_m) > radius_tolerance * radius_m:
            why = f"candidate radius {free.radius_m * 1e3:.1f} mm, expected {radius_m * 1e3:.0f} mm"
            continue
        normals = (cluster[mask] - fit.center) / radius_m
        to_camera = -fit.center / np.linalg.norm(fit.center)
        mean_normal = normals.mean(axis=0)
        skew = np.degrees(np.arccos(np.clip(mean_normal @ to_camera / np.linalg.norm(mean_normal), -1, 1)))
        if skew > max_skew_deg:
            why = f"sphere only partly visible (seen cap leans {skew:.0f} deg from the camera)"
            continue
        # A real sphere shows a wide cap; a flat or gently curved patch of something else can fit a sphere's
        # radius within the band, but its surface normals stay close together.
        cap = np.degrees(np.percentile(np.arccos(np.clip(normals @ (mean_normal / np.linalg.norm(mean_normal)),
                                                         -1, 1)), 90))
        if cap < min_cap_deg:
            why = f"candidate is too flat for a sphere (90 % of its normals within {cap:.0f} deg)"
            continue
        if best is None or fit.points > best.points:
            best = fit
    if best is None:
        raise CalibrationError(f"sphere of radius {radius_m * 1e3:.0f} mm not found: {why}")
    return best
