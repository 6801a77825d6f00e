"""Text and JSON rendering of summaries and scores for the command line."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np


def jsonable(obj: Any) -> Any:
    """Nested dicts/lists/dataclasses/numpy values to plain JSON types; NaN and inf become None."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return jsonable(dataclasses.asdict(obj))
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def print_summary(summary: dict[str, Any]) -> None:
    """Print a recording summary (``Recording.summary()``) as aligned text."""
    cam = summary["camera"]
    print(f"recording  {summary['name']}")
    print(f"frames     {summary['frames']} over {summary['duration_s']:.2f} s ({summary['rate_hz']:.2f} Hz)")
    print(
        f"camera     {cam['image_size'][0]}x{cam['image_size'][1]}, fx {cam['K'][0][0]:.2f}, fy {cam['K'][1][1]:.2f}, "
        f"{len(cam['dist'])} distortion coefficients"
    )
    print(f"streams    {', '.join(summary['streams']) or 'none'}")
    print(f"psms       {', '.join(summary['psms']) or 'none'}")
    for name, kp in summary["keypoints"].items():
        conf = kp["mean_confidence"]
        conf_text = "n/a" if conf is None else f"{conf:.2f}"
        print(
            f"keypoint   {name} on {kp['psm']}: detected in {100 * kp['detected_fraction']:.1f}% of frames, "
            f"mean confidence {conf_text}"
        )
    if "images" in summary:
        n, h, w = summary["images"]
        print(f"images     {n} frames of {w}x{h}")
    if "target_valid_frames" in summary:
        print(f"target     board pose in {summary['target_valid_frames']} frames")
    sim = summary.get("meta", {}).get("sim")
    if isinstance(sim, dict):
        for key, value in sim.items():
            if isinstance(value, (int, float, str)):
                print(f"sim        {key} = {value}")


def _stats(stats: dict[str, Any] | None, unit: str) -> str:
    if not stats or not stats.get("n"):
        return "n/a"
    return (
        f"{stats['mean']:.2f} +- {stats['std']:.2f} {unit} "
        f"(median {stats['median']:.2f}, p95 {stats['p95']:.2f}, n={stats['n']})"
    )


def print_score(result: dict[str, Any]) -> None:
    """Print a score (``Score.to_dict()``) as text, saying which metric is which."""
    mode = "causal (one-step-ahead)" if result["causal"] else "non-causal"
    detections = f", detections with confidence >= {result['min_confidence']}" if result["keypoints"] else ""
    print(f"score of {result['method']} on {result['recording']}: {mode}, {result['frames_scored']} frames{detections}")
    if result.get("psm_corrected"):
        print("  keypoints placed with the method's arm correction (psm_correction_mm) added to the kinematics")
    for name, kp in result["keypoints"].items():
        print(
            f"  {name}: reprojection vs detections {_stats(kp.get('reproj_px'), 'px')}; "
            f"{kp['low_confidence_excluded']} low-confidence excluded"
        )
        if "reproj_clean_px" in kp:
            print(f"  {name}: reprojection vs clean pixels {_stats(kp['reproj_clean_px'], 'px')}")
        if "tip_error_mm" in kp:
            print(f"  {name}: 3-D tip error in the camera frame {_stats(kp['tip_error_mm'], 'mm')}")
    he = result.get("handeye") or {}
    if he:
        print(f"  hand-eye rotation error {_stats(he['rotation_deg'], 'deg')}")
        print(f"  hand-eye translation error {_stats(he['translation_mm'], 'mm')}")
        print(f"  reference-point reprojection {_stats(he['reference_px'], 'px')}")
    unprojected = result.get("unprojected") or {}
    if unprojected.get("reference_frames"):
        print(
            f"  in {unprojected['reference_frames']} frames the estimate puts reference points behind the camera or "
            "far out of view: grossly wrong there, and those frames are left out of the reference-point metric"
        )
    if unprojected.get("keypoint_points"):
        print(
            f"  {unprojected['keypoint_points']} keypoint points behind the camera or beyond the distortion model's "
            "range, left out of the pixel metrics"
        )
