"""Run a scenario: motion, kinematic errors, detections and (optionally) frames, packed as a Recording.

Frame ``i`` is stamped ``t_i = i / fps``. The kinematics streams (reported ``T_ecm_psm``,
``T_base_ecm``) and the truth's ``T_cam_ecm`` and ``T_ecm_psm`` are at ``t_i``; the video frame and
its detections show the scene at ``t_i + detector.time_offset_s``. Every random draw comes from
``numpy.random.SeedSequence(seed)`` split into independent streams per part, so the same seed gives
identical arrays and changing, say, the detector leaves the motion unchanged.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from ..camera import Camera
from ..errors import ValidationError
from ..geometry import inverse, rotation_error, transform_points, translation_error
from ..recording import Keypoint, Recording, Truth
from .calibration import simulate_calibration
from .detector import (
    KEYPOINT_OFFSETS,
    Detections,
    detect,
    occluded_by_instrument,
    project_visible,
    sample_occluders,
    under_discs,
)
from .dh import ecm_tooltip_rotation
from .kinematic_error import KinematicErrors
from .kinematics import jaw_tip_points, psm_fk, psm_link_frames
from .motion import MotionPlan
from .render import InstrumentPoints, render_frames
from .rig import PSM_NAMES, Rig
from .scenario import DEFAULT_PRESET, Scenario, resolve_scenario, scenario_file_preset

logger = logging.getLogger(__name__)

_STREAMS = ("motion", "kinematic_error", "detector", "occluders", "render")


@dataclass(frozen=True, eq=False)
class InstrumentTruth:
    """One instrument's truth at the video instants in the camera frame, m: its RCM (a point on the
    shaft's line), the wrist (shaft end), the jaw pivot, the two jaw tips and the jaw-pivot frame."""

    rcm: NDArray[np.float64]  # (N, 3)
    wrist: NDArray[np.float64]  # (N, 3)
    jaw_pivot: NDArray[np.float64]  # (N, 3)
    jaw_tips: NDArray[np.float64]  # (N, 2, 3)
    T_cam_psm: NDArray[np.float64]  # (N, 4, 4)


@dataclass(frozen=True, eq=False)
class SimulatedScene:
    """Everything one surgery run produced, before packing into a :class:`Recording`.

    ``video_time = time + detector.time_offset_s``; arrays named ``*_video`` are at those instants.
    """

    scenario: Scenario
    seed: int
    camera: Camera
    rig: Rig
    plan: MotionPlan
    errors: KinematicErrors
    time: NDArray[np.float64]
    video_time: NDArray[np.float64]
    T_base_ecm: NDArray[np.float64]
    T_ecm_psm: dict[str, NDArray[np.float64]]
    T_ecm_psm_true: dict[str, NDArray[np.float64]]
    T_cam_ecm: NDArray[np.float64]
    T_cam_ecm_video: NDArray[np.float64]
    T_ecm_psm_true_video: dict[str, NDArray[np.float64]]
    instruments: dict[str, InstrumentTruth]
    clean_px: dict[str, NDArray[np.float64]]
    visible: dict[str, NDArray[np.bool_]]
    occluded: dict[str, NDArray[np.bool_]]
    detections: dict[str, Detections]
    occluders: NDArray[np.float64]

    @property
    def keypoint_psm(self) -> dict[str, str]:
        """Keypoint name to its PSM."""
        return {f"{psm}_{kp}": psm for psm in PSM_NAMES for kp in self.scenario.detector.keypoints}

    def tip_errors_mm(self) -> dict[str, NDArray[np.float64]]:
        """Per PSM, the distance ``(N,)`` mm between the reported and the true tip in the ECM frame."""
        tip = np.array(KEYPOINT_OFFSETS["tip"])
        return {
            psm: 1e3
            * np.linalg.norm(
                transform_points(self.T_ecm_psm[psm], tip) - transform_points(self.T_ecm_psm_true[psm], tip), axis=1
            )
            for psm in PSM_NAMES
        }

    def report(self) -> dict:
        """Realised figures for ``meta["sim"]``: tip errors, hand-eye drift, detection statistics."""
        errors = self.tip_errors_mm()
        all_errors = np.concatenate(list(errors.values()))
        detection = {}
        for name, det in self.detections.items():
            visible = self.visible[name]
            found = np.isfinite(det.pixels).all(axis=1)
            detection[name] = {
                "visible_fraction": float(visible.mean()),
                "occluded_fraction": float((visible & self.occluded[name]).mean()),
                "detected_fraction": float(found.mean()),
                "outlier_fraction_of_detected": float(det.outlier[found].mean()) if found.any() else 0.0,
                "miss_fraction_of_detectable": float(det.miss.sum() / max((det.miss | found).sum(), 1)),
            }
        return {
            "tip_error_rms_mm": float(np.sqrt(np.mean(all_errors**2))),
            "tip_error_mean_mm": float(all_errors.mean()),
            "tip_error_max_mm": float(all_errors.max()),
            "tip_error_rms_mm_per_psm": {psm: float(np.sqrt(np.mean(e**2))) for psm, e in errors.items()},
            "hand_eye_drift_mm": float(translation_error(self.T_cam_ecm[0], self.T_cam_ecm[-1]) * 1e3),
            "hand_eye_drift_deg": float(np.degrees(rotation_error(self.T_cam_ecm[0], self.T_cam_ecm[-1]))),
            "detection_rate": float(np.mean([d["detected_fraction"] for d in detection.values()])),
            "detection": detection,
            "kinematic_error": self.errors.summary(),
        }


def _rng(seed: int, stream: str, *keys: int) -> np.random.Generator:
    """The generator of one part of the simulation: independent of every other part's draws."""
    return np.random.default_rng(np.random.SeedSequence([seed, _STREAMS.index(stream), *keys]))


def _check_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or int(seed) < 0:
        raise ValidationError(f"seed: {seed!r}, expected an integer >= 0")
    return int(seed)


def simulate_scene(scenario: Scenario, seed: int = 0, progress: bool = False) -> SimulatedScene:
    """Simulate a ``surgery`` scenario's kinematics, truth and detections (no frames).

    ``progress`` shows a tqdm bar over the steps (motion, each PSM, detections) on stderr.
    """
    seed = _check_seed(seed)
    if scenario.kind != "surgery":
        raise ValidationError(f"simulate_scene: scenario kind {scenario.kind!r}; it simulates 'surgery' scenarios")
    with tqdm(total=2 + len(PSM_NAMES), disable=not progress, desc="simulate", unit="step") as bar:
        return _simulate_scene(scenario, seed, bar)


def _simulate_scene(scenario: Scenario, seed: int, bar: tqdm) -> SimulatedScene:
    camera = scenario.camera.build()
    rig = Rig.from_config(scenario.rig, ecm_home=scenario.ecm.home)
    n = scenario.frames
    time = np.arange(n) / scenario.fps
    video_time = time + scenario.detector.time_offset_s
    span = float(time[-1]) if n > 1 else 1.0 / scenario.fps  # first to last frame: the drift's full extent
    plan = MotionPlan.sample(rig, camera, scenario.motion, scenario.ecm, scenario.hand_eye, span, _rng(seed, "motion"))
    errors = KinematicErrors.sample(scenario.kinematic_error, _rng(seed, "kinematic_error"))

    # the kinematics instants, then the video instants (the same ones when there is no offset)
    both = time if scenario.detector.time_offset_s == 0 else np.concatenate([time, video_time])
    kin, vid = slice(0, n), slice(both.size - n, both.size)
    q_ecm = plan.ecm_joints(both)
    T_base_ecm_true = rig.T_base_ecm(q_ecm)
    T_base_ecm = rig.T_base_ecm(errors.measured_ecm(q_ecm[kin]))
    T_cam_ecm_both = plan.T_cam_ecm(both)
    T_cam_base = T_cam_ecm_both @ inverse(T_base_ecm_true)
    bar.update()

    T_ecm_psm, T_ecm_psm_true, T_ecm_psm_true_video, instruments = {}, {}, {}, {}
    for psm in PSM_NAMES:
        q_plan, jaw_plan = plan.psm_joints(psm, both)
        T_base_rcm = rig.T_base_rcm[psm]
        T_ecm_psm[psm] = (
            inverse(T_base_ecm)
            @ errors.reported_T_base_rcm(psm, T_base_rcm)
            @ psm_fk(errors.measured_psm(psm, q_plan[kin]))
        )
        q_true, jaw_true = errors.true_psm(psm, q_plan, jaw_plan, both)
        frames = psm_link_frames(q_true)
        bend = errors.deflection(T_base_rcm, q_true, frames["tip"])
        T_base_tip = T_base_rcm @ bend @ frames["tip"]
        T_ecm_psm_both = inverse(T_base_ecm_true) @ T_base_tip
        T_ecm_psm_true[psm], T_ecm_psm_true_video[psm] = T_ecm_psm_both[kin], T_ecm_psm_both[vid]
        T_cam_base_video = T_cam_base[vid]
        T_cam_tip = T_cam_base_video @ T_base_tip[vid]
        instruments[psm] = InstrumentTruth(
            rcm=transform_points(T_cam_base_video, T_base_rcm[:3, 3]),
            wrist=transform_points(T_cam_base_video @ T_base_rcm @ bend[vid], frames["shaft"][vid, :3, 3]),
            jaw_pivot=T_cam_tip[:, :3, 3].copy(),
            jaw_tips=jaw_tip_points(T_cam_tip, jaw_true[vid]),
            T_cam_psm=T_cam_tip,
        )
        bar.update()

    det_cfg = scenario.detector
    clean_px, visible, points_cam = {}, {}, {}
    for psm in PSM_NAMES:
        for kp in det_cfg.keypoints:
            name = f"{psm}_{kp}"
            points_cam[name] = transform_points(instruments[psm].T_cam_psm, np.array(KEYPOINT_OFFSETS[kp]))
            px, ok = project_visible(camera, points_cam[name], det_cfg.edge_margin_px)
            clean_px[name], visible[name] = np.where(ok[:, None], px, np.nan), ok
    anchors = np.stack([clean_px[f"{psm}_{det_cfg.keypoints[0]}"] for psm in PSM_NAMES], axis=1)
    occluders = sample_occluders(scenario.occluders, camera, video_time, anchors, _rng(seed, "occluders"))
    occluded, detections = {}, {}
    for name in clean_px:
        psm = name.split("_")[0]
        other = instruments[next(p for p in PSM_NAMES if p != psm)]
        axis = other.rcm - other.wrist
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        by_instrument = occluded_by_instrument(
            camera,
            points_cam[name],
            instruments[psm].wrist[:, 2],
            other.wrist,
            other.jaw_pivot,
            other.jaw_tips,
            axis,
            det_cfg.shaft_radius_m,
        )
        occluded[name] = by_instrument | under_discs(clean_px[name], occluders)
        rng = _rng(seed, "detector", PSM_NAMES.index(psm), tuple(KEYPOINT_OFFSETS).index(name.split("_", 1)[1]))
        detections[name] = detect(det_cfg, camera, clean_px[name], visible[name] & ~occluded[name], rng)
    bar.update()

    return SimulatedScene(
        scenario=scenario,
        seed=seed,
        camera=camera,
        rig=rig,
        plan=plan,
        errors=errors,
        time=time,
        video_time=video_time,
        T_base_ecm=T_base_ecm,
        T_ecm_psm=T_ecm_psm,
        T_ecm_psm_true=T_ecm_psm_true,
        T_cam_ecm=T_cam_ecm_both[kin],
        T_cam_ecm_video=T_cam_ecm_both[vid],
        T_ecm_psm_true_video=T_ecm_psm_true_video,
        instruments=instruments,
        clean_px=clean_px,
        visible=visible,
        occluded=occluded,
        detections=detections,
        occluders=occluders,
    )


def render_scene(scene: SimulatedScene, progress: bool = False) -> NDArray[np.uint8]:
    """The scene's video frames ``(N, H, W)`` uint8 (see :func:`handeye_opt.sim.render.render_frames`).

    The tissue texture is seeded from the run's seed and ``render.texture_seed`` together, so every
    seed shows different tissue.
    """
    style = scene.scenario.render
    texture_seed = int(np.random.SeedSequence([scene.seed, int(style.texture_seed)]).generate_state(1)[0])
    style = dataclasses.replace(style, texture_seed=texture_seed)
    instruments = {
        psm: InstrumentPoints(
            shaft=truth.rcm,
            wrist=truth.wrist,
            jaw_pivot=truth.jaw_pivot,
            jaw_tips=truth.jaw_tips,
            shaft_radius_m=scene.scenario.detector.shaft_radius_m,
        )
        for psm, truth in scene.instruments.items()
    }
    render_seed = int(_rng(scene.seed, "render").integers(2**63))
    occluders = scene.occluders if scene.occluders.shape[1] else None
    return render_frames(scene.camera, instruments, occluders, style, render_seed, progress=progress)


def to_recording(scene: SimulatedScene, images: NDArray[np.uint8] | None = None) -> Recording:
    """Pack a simulated scene (and its frames) as a validated :class:`Recording`."""
    keypoints = {
        name: Keypoint(
            det.pixels, det.confidence, scene.keypoint_psm[name], np.array(KEYPOINT_OFFSETS[name.split("_", 1)[1]])
        )
        for name, det in scene.detections.items()
    }
    scenario = scene.scenario
    shaft_axis = ecm_tooltip_rotation(scenario.rig.scope).T @ np.array([0.0, 0.0, 1.0])
    meta = {
        "sim": {
            "scenario": scenario.to_dict(),
            "seed": scene.seed,
            "ecm_shaft_axis_ecm": shaft_axis.tolist(),
            **scene.report(),
        }
    }
    return Recording(
        time=scene.time,
        camera=scene.camera,
        T_ecm_psm=scene.T_ecm_psm,
        keypoints=keypoints,
        T_base_ecm=scene.T_base_ecm,
        images=images,
        truth=Truth(T_cam_ecm=scene.T_cam_ecm, T_ecm_psm=scene.T_ecm_psm_true, keypoints=scene.clean_px),
        scope_axis_ecm=np.array([0.0, 0.0, 1.0]),
        name=scenario.name,
        meta=meta,
    ).validate()


def simulate(
    scenario_or_preset: Scenario | str | None = None,
    frames: int | None = None,
    seed: int = 0,
    images: bool = False,
    overrides: Iterable[str] | Mapping[str, Any] | None = (),
    progress: bool = False,
    *,
    scenario_file: str | None = None,
) -> Recording:
    """Simulate a recording.

    Parameters
    ----------
    scenario_or_preset : Scenario or str, optional
        A scenario, or a preset name (``glove-suturing``, ``prostatectomy``, ``calibration-rcm``,
        ``calibration-free``). Default: the preset ``scenario_file`` names, else ``glove-suturing``.
    frames : int, optional
        Number of frames: overrides the scenario's ``frames`` (a calibration session's
        ``calibration.n_views``).
    seed : int
        Seed; the same seed gives identical arrays.
    images : bool
        Render the video frames (``render`` section) into the recording's ``images``.
    overrides : sequence of str, or mapping, optional
        ``key.sub=value`` assignments (or ``{"key.sub": value}``) applied after the preset and
        ``scenario_file``.
    progress : bool
        Progress bars on stderr.
    scenario_file : str, optional
        A scenario TOML file whose values replace the preset's.

    Returns
    -------
    Recording
        Validated; ``meta["sim"]`` holds the full scenario, the seed and the realised figures
        (``tip_error_rms_mm``, hand-eye drift, detection statistics, sampled kinematic errors).
    """
    if scenario_or_preset is None:
        scenario_or_preset = (scenario_file and scenario_file_preset(scenario_file)) or DEFAULT_PRESET
    scenario = resolve_scenario(scenario_or_preset, file=scenario_file, overrides=overrides)
    if frames is not None:  # a calibration session's frames are its views
        key = "calibration.n_views" if scenario.kind == "calibration" else "frames"
        scenario = scenario.with_overrides([(key, frames)], source="the frames argument")
    seed = _check_seed(seed)
    ignored = scenario.ignored_settings()
    if ignored:
        logger.warning(
            "%s: a %s scenario does not use %s; what the preset, the scenario file or the overrides set there is "
            "ignored", scenario.name, scenario.kind, ", ".join(ignored),
        )  # fmt: skip
    if scenario.kind == "calibration":
        return simulate_calibration(scenario, seed, progress, images=images)
    scene = simulate_scene(scenario, seed, progress=progress)
    frames_out = render_scene(scene, progress=progress) if images else None
    recording = to_recording(scene, frames_out)
    logger.info(
        "simulated %s: %d frames, tip error %.2f mm RMS",
        scenario.name,
        scenario.frames,
        recording.meta["sim"]["tip_error_rms_mm"],
    )
    return recording


def calibration_of_scene(
    scene: Scenario | str,
    seed: int = 0,
    calibration: Scenario | str = "calibration-rcm",
    frames: int | None = None,
    images: bool = False,
    overrides: Iterable[str] | Mapping[str, Any] = (),
    progress: bool = False,
) -> Recording:
    """The conventional calibration session of a scene's rig: the board procedure before the surgery.

    The session (``calibration``'s ``calibration`` section, with ``overrides`` and ``frames`` views)
    uses the scene's camera, rig, ECM joint errors and, above all, its true hand-eye at the start
    (``simulate(scene, seed=seed).truth.T_cam_ecm[0]``), so a static ``T_cam_ecm`` calibrated here
    can be scored on ``simulate(scene, seed=seed)``. The board views draw from their own streams.
    """
    seed = _check_seed(seed)
    scene_scenario = resolve_scenario(scene)
    if scene_scenario.kind == "calibration":
        raise ValidationError(f"calibration_of_scene: {scene_scenario.name!r} is a calibration preset, not a scene")
    session = resolve_scenario(calibration, overrides=overrides)
    if session.kind != "calibration":
        raise ValidationError(f"calibration_of_scene: {session.name!r} is not a calibration preset")
    if frames is not None:
        session = session.with_overrides([("calibration.n_views", frames)], source="the frames argument")
    # the mounting is drawn before anything that depends on the scene's length: two frames suffice
    T_cam_ecm = simulate_scene(dataclasses.replace(scene_scenario, frames=2), seed).T_cam_ecm[0]
    recording = simulate_calibration(
        session.calibration, seed, progress, camera=scene_scenario.camera.build(),
        rig=Rig.from_config(scene_scenario.rig), hand_eye=scene_scenario.hand_eye,
        kinematic_error=scene_scenario.kinematic_error, images=images, T_cam_ecm=T_cam_ecm,
    )  # fmt: skip
    return dataclasses.replace(recording, name=f"{session.name}-of-{scene_scenario.name}")
