"""Surgical-looking motion: smooth PSM and ECM joint trajectories and the hand-eye's truth over time.

Everything here is a deterministic function of time drawn once from a seed (a :class:`MotionPlan`),
so the same plan is evaluated at the kinematics time stamps and, shifted by the video-to-kinematics
offset, at the instants the video sees. Instrument motion is planned where the surgeon sees it: each
shaft end (the wrist-pitch axis; the jaw pivot is 9.1 mm further along the wrist) wanders (band-limited
sums of sines) around a home point in the image of the *working view*,
with events where an instrument leaves the view and comes back, where the two instruments cross, and
where the wrist rolls and the jaws open and close in a suturing rhythm; the plan is mapped to joints by
the RCM's closed-form inverse kinematics and clipped to the configured joint ranges. The ECM is static
or moves in minimum-jerk bursts; after each burst the working view follows it (the instruments hold
still in the base frame while the camera moves, then drift into the new view).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..camera import Camera
from ..geometry import T_CAM_ISI, inverse, make_transform, so3_exp, transform_points
from . import checks
from .kinematics import ECM_LIMITS, PSM_JAW_LIMITS, PSM_LIMITS
from .rig import PSM_NAMES, Rig

"""The OpenCV optical frame from the ISI camera frame (x left, y up, z forward): 180 deg about z."""

_SHAFT_END_PAST_RCM = 0.0156  # m: the shaft end (wrist-pitch axis) is q3 - 0.0156 past the RCM
_TIP_PAST_RCM = 0.0065  # m: the jaw pivot is q3 - 0.0065 past the RCM with a straight wrist


@dataclass(frozen=True)
class InstrumentMotionConfig:
    """How the instruments move (section ``motion``). Image positions are fractions of the image's
    half-width and half-height from its centre (+-1 are the edges; x right, y down); psm1 works on the
    right (positive x), psm2 on the left.

    Parameters
    ----------
    tip_distance_m : (float, float)
        Range of the jaw pivot's distance past its RCM, m (``q3 - 0.0065``).
    yaw_limit_deg, pitch_limit_deg, roll_limit_deg, wrist_limit_deg : float
        ``|q1|``, ``|q2|``, ``|q4|``, ``|q5|`` and ``|q6|`` are clipped to these, deg (within the joint ranges).
    jaw_deg : (float, float)
        Range of the jaw opening, deg.
    home_x, home_y : float
        Home of psm1's shaft end (wrist-pitch axis) in the image (psm2 mirrors x).
    wander_x, wander_y : float
        Peak wander about home in the image.
    wander_depth_m : float
        Peak wander of the depth along the line of sight, m.
    band_hz : (float, float)
        Frequency band of the positional wander, Hz.
    wrist_band_hz : (float, float)
        Frequency band of the wrist and jaw motion, Hz.
    suturing_per_min, suturing_duration_s : float
        Rate and length of suturing periods: the pivot holds nearly still while the wrist rolls
        and the jaws open and close rhythmically.
    suturing_period_s : float
        Period of the suturing cycle (one needle bite: roll, jaw open and close), s.
    suturing_roll_deg : float
        Amplitude of the wrist roll while suturing, deg.
    exits_per_min, exit_duration_s : float
        Rate and length of excursions where an instrument is pulled back out of the view and returns.
    exit_tip_distance_m : float
        Shaft-end (wrist-pitch axis) distance past the RCM at the height of an excursion, m (>= 45 mm, the
        safe distance); the jaw pivot is 9.1 mm further.
    crossings_per_min, crossing_duration_s : float
        Rate and length of crossings, where the instruments swap sides, psm1 passing in front.
    """

    tip_distance_m: tuple[float, float] = (0.08, 0.20)
    yaw_limit_deg: float = 40.0
    pitch_limit_deg: float = 35.0
    roll_limit_deg: float = 170.0
    wrist_limit_deg: float = 60.0
    jaw_deg: tuple[float, float] = (0.0, 45.0)
    home_x: float = 0.35
    home_y: float = 0.1
    wander_x: float = 0.35
    wander_y: float = 0.4
    wander_depth_m: float = 0.02
    band_hz: tuple[float, float] = (0.02, 0.25)
    wrist_band_hz: tuple[float, float] = (0.05, 0.5)
    suturing_per_min: float = 2.0
    suturing_duration_s: float = 10.0
    suturing_period_s: float = 2.5
    suturing_roll_deg: float = 70.0
    exits_per_min: float = 0.6
    exit_duration_s: float = 3.0
    exit_tip_distance_m: float = 0.05
    crossings_per_min: float = 0.4
    crossing_duration_s: float = 5.0

    def __post_init__(self) -> None:
        s = "motion."
        # from the 45 mm safe distance to full insertion
        hi = float(PSM_LIMITS[2, 1]) - _TIP_PAST_RCM
        object.__setattr__(
            self, "tip_distance_m", checks.interval(s + "tip_distance_m", self.tip_distance_m, 0.045, hi)
        )
        for name, joint in (
            ("yaw_limit_deg", 0),
            ("pitch_limit_deg", 1),
            ("roll_limit_deg", 3),
            ("wrist_limit_deg", 4),
        ):
            bound = math.degrees(min(-PSM_LIMITS[joint, 0], PSM_LIMITS[joint, 1]))
            value = checks.number(s + name, getattr(self, name), 0.0, strict=True)
            if value > bound:
                checks.fail(s + name, f"{value!r} deg is outside the PSM joint range +-{bound:.1f} deg")
        jaw = np.degrees(PSM_JAW_LIMITS)
        object.__setattr__(self, "jaw_deg", checks.interval(s + "jaw_deg", self.jaw_deg, jaw[0], jaw[1]))
        for name in ("home_x", "home_y", "wander_x", "wander_y"):
            checks.number(s + name, getattr(self, name), -2.0, 2.0)
        checks.number(s + "wander_depth_m", self.wander_depth_m, 0.0, 0.1)
        checks.number(s + "exit_tip_distance_m", self.exit_tip_distance_m, 0.045, self.tip_distance_m[1])
        for name in ("band_hz", "wrist_band_hz"):
            band = checks.interval(s + name, getattr(self, name), 0.0, 15.0)
            if band[0] <= 0.0:
                checks.fail(s + name, f"{list(band)!r}: frequencies must be > 0 Hz")
            object.__setattr__(self, name, band)
        for name in ("suturing_per_min", "exits_per_min", "crossings_per_min", "suturing_roll_deg"):
            checks.number(s + name, getattr(self, name), 0.0)
        for name in ("suturing_duration_s", "suturing_period_s", "exit_duration_s", "crossing_duration_s"):
            checks.number(s + name, getattr(self, name), 0.0, strict=True)


@dataclass(frozen=True)
class EcmMotionConfig:
    """How the endoscope moves (section ``ecm``).

    Parameters
    ----------
    mode : {"static", "bursts"}
        ``static``: the ECM holds its home joints; ``bursts``: it moves, stops, moves again.
    home_yaw_deg, home_pitch_deg, home_roll_deg : float
        Home ECM joints, deg.
    home_insertion_m : float
        Home ECM insertion, m.
    bursts_per_min, burst_duration_s : float
        Rate and length of camera moves (minimum-jerk transitions between rests).
    yaw_range_deg, pitch_range_deg, roll_range_deg, insertion_range_m : float
        Half-ranges about home from which each move's goal is drawn; home +- range must stay within
        the ECM joint ranges.
    follow_delay_s : float
        Rest after a camera move before the instruments drift into the new view.
    """

    mode: str = "static"
    home_yaw_deg: float = 0.0
    home_pitch_deg: float = 0.0
    home_insertion_m: float = 0.05
    home_roll_deg: float = 0.0
    bursts_per_min: float = 2.0
    burst_duration_s: float = 1.5
    yaw_range_deg: float = 10.0
    pitch_range_deg: float = 8.0
    insertion_range_m: float = 0.015
    roll_range_deg: float = 8.0
    follow_delay_s: float = 1.0

    def __post_init__(self) -> None:
        s = "ecm."
        checks.choice(s + "mode", self.mode, ("static", "bursts"))
        checks.number(s + "bursts_per_min", self.bursts_per_min, 0.0)
        checks.number(s + "burst_duration_s", self.burst_duration_s, 0.0, strict=True)
        checks.number(s + "follow_delay_s", self.follow_delay_s, 0.0)
        joints = (
            ("yaw", 0, "home_yaw_deg", "yaw_range_deg", math.radians),
            ("pitch", 1, "home_pitch_deg", "pitch_range_deg", math.radians),
            ("insertion", 2, "home_insertion_m", "insertion_range_m", float),
            ("roll", 3, "home_roll_deg", "roll_range_deg", math.radians),
        )
        for joint, index, home_name, range_name, to_si in joints:
            home = checks.number(s + home_name, getattr(self, home_name))
            half = checks.number(s + range_name, getattr(self, range_name), 0.0)
            lo, hi = to_si(home - half), to_si(home + half)
            if lo < ECM_LIMITS[index, 0] - 1e-12 or hi > ECM_LIMITS[index, 1] + 1e-12:
                unit, scale = ("m", 1.0) if joint == "insertion" else ("deg", 180.0 / math.pi)
                checks.fail(
                    s + home_name,
                    f"{home!r} +- {half!r} {unit} leaves the ECM {joint} joint range "
                    f"[{ECM_LIMITS[index, 0] * scale:.4g}, {ECM_LIMITS[index, 1] * scale:.4g}] {unit}",
                )

    @property
    def home(self) -> NDArray[np.float64]:
        """Home ECM joints ``(4,)`` (rad, m)."""
        return np.array(
            [
                math.radians(self.home_yaw_deg),
                math.radians(self.home_pitch_deg),
                self.home_insertion_m,
                math.radians(self.home_roll_deg),
            ]
        )

    @property
    def half_range(self) -> NDArray[np.float64]:
        """Half-ranges ``(4,)`` of the move goals about home (rad, m)."""
        return np.array(
            [
                math.radians(self.yaw_range_deg),
                math.radians(self.pitch_range_deg),
                self.insertion_range_m,
                math.radians(self.roll_range_deg),
            ]
        )


@dataclass(frozen=True)
class HandEyeConfig:
    """The true hand-eye ``T_cam_ecm`` (section ``hand_eye``).

    Nominally the OpenCV optical frame is the ECM frame turned 180 deg about z (``T_CAM_ISI``); the
    real optics sit off it by a mounting tilt, a roll about the optical axis and an offset, with
    random directions per seed. The drift is a smooth (raised-cosine) change over the whole sequence.

    Parameters
    ----------
    tilt_deg : float
        Angle between the optical axis and the ECM z axis, deg.
    roll_deg : float
        Rotation about the optical axis, deg.
    offset_mm : float
        Distance of the optical centre from the ECM frame's origin, mm.
    drift_mm, drift_deg : float
        Total drift of the translation and rotation from the first frame to the last, mm and deg.
    """

    tilt_deg: float = 1.5
    roll_deg: float = 1.0
    offset_mm: float = 3.0
    drift_mm: float = 0.0
    drift_deg: float = 0.0

    def __post_init__(self) -> None:
        checks.number("hand_eye.tilt_deg", self.tilt_deg, 0.0, 45.0)
        checks.number("hand_eye.roll_deg", self.roll_deg, -180.0, 180.0)
        checks.number("hand_eye.offset_mm", self.offset_mm, 0.0, 50.0)
        checks.number("hand_eye.drift_mm", self.drift_mm, 0.0, 100.0)
        checks.number("hand_eye.drift_deg", self.drift_deg, 0.0, 45.0)


@dataclass(frozen=True)
class BandLimited:
    """``S`` smooth signals bounded by +-1: normalised sums of sines with frequencies in a band.

    ``x_s(t) = sum_k a_sk sin(2 pi f_sk t + phi_sk)`` with ``sum_k |a_sk| = 1`` and ``a ~ 1/f``.
    """

    frequency_hz: NDArray[np.float64]
    amplitude: NDArray[np.float64]
    phase: NDArray[np.float64]

    @classmethod
    def sample(cls, rng: np.random.Generator, n_signals: int, band_hz: tuple[float, float], n_terms: int = 5):
        """Draw ``n_signals`` signals of ``n_terms`` sines each, log-uniform in ``band_hz``."""
        lo, hi = np.log(band_hz[0]), np.log(band_hz[1])
        f = np.exp(rng.uniform(lo, hi, size=(n_signals, n_terms)))
        a = rng.uniform(0.5, 1.0, size=(n_signals, n_terms)) / f
        a /= a.sum(axis=1, keepdims=True)
        return cls(f, a, rng.uniform(0.0, 2 * np.pi, size=(n_signals, n_terms)))

    def __call__(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """Values ``(N, S)`` at times ``t (N,)`` s."""
        arg = 2 * np.pi * t[:, None, None] * self.frequency_hz[None] + self.phase[None]
        return np.einsum("nsk,sk->ns", np.sin(arg), self.amplitude)


def event_starts(rng: np.random.Generator, rate_per_min: float, duration_s: float, total_s: float) -> NDArray:
    """Start times ``(E,)`` s of non-overlapping events of ``duration_s`` at ``rate_per_min`` in ``[0, total_s]``.

    Rests between events are exponential with mean ``60 / rate - duration`` (at least a quarter of
    the event), so that the long-run rate is ``rate_per_min``.
    """
    if rate_per_min <= 0:
        return np.zeros(0)
    mean_rest = max(60.0 / rate_per_min - duration_s, 0.25 * duration_s)
    starts, t = [], rng.exponential(mean_rest)
    while t + duration_s <= total_s:
        starts.append(t)
        t += duration_s + 0.25 * duration_s + rng.exponential(mean_rest)
    return np.asarray(starts)


def window(t: NDArray[np.float64], starts: NDArray[np.float64], duration_s: float, ramp: float = 0.3) -> NDArray:
    """Sum over events of a raised-cosine plateau window (0 outside, 1 on the plateau), ``(N,)``.

    Each window rises over ``ramp * duration`` and falls over the same; events do not overlap.
    """
    if starts.size == 0:
        return np.zeros_like(t)
    x = np.clip((t[:, None] - starts[None]) / duration_s, 0.0, 1.0)
    rise = np.clip(x / ramp, 0.0, 1.0)
    fall = np.clip((1.0 - x) / ramp, 0.0, 1.0)
    w = 0.5 - 0.5 * np.cos(np.pi * np.minimum(rise, fall))
    return w.sum(axis=1)


def minimum_jerk(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """The minimum-jerk profile ``10 x^3 - 15 x^4 + 6 x^5`` on ``x`` clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x**2)


@dataclass(frozen=True)
class Steps:
    """A piecewise-rest trajectory ``(N, D)``: minimum-jerk moves from one goal to the next."""

    start: NDArray[np.float64]
    goals: NDArray[np.float64]
    times: NDArray[np.float64]
    duration_s: float

    def __call__(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.repeat(self.start[None], t.shape[0], axis=0)
        previous = self.start
        for goal, t0 in zip(self.goals, self.times, strict=True):
            out += minimum_jerk((t - t0) / self.duration_s)[:, None] * (goal - previous)[None]
            previous = goal
        return out


@dataclass(frozen=True)
class _InstrumentPlan:
    side: float
    position: BandLimited  # x, y, depth
    wrist: BandLimited  # roll, wrist pitch, wrist yaw, jaw
    roll_home: float
    suturing: NDArray[np.float64]
    suturing_phase: float
    exits: NDArray[np.float64]


@dataclass(frozen=True)
class MotionPlan:
    """A sampled motion; evaluate it at any times (s) with the methods below."""

    rig: Rig
    motion: InstrumentMotionConfig
    duration_s: float
    instruments: dict[str, _InstrumentPlan]
    crossings: NDArray[np.float64]
    ecm: Steps
    view: Steps
    view_centre: NDArray[np.float64]  # normalised image coordinates of the image centre
    view_half: NDArray[np.float64]  # normalised half-width, half-height
    view_depth_m: float
    T_cam_ecm_start: NDArray[np.float64]
    drift_axis: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    drift_direction: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    drift_rad: float = 0.0
    drift_m: float = 0.0

    # ------------------------------------------------------------------ sampling
    @classmethod
    def sample(
        cls,
        rig: Rig,
        camera: Camera,
        motion: InstrumentMotionConfig,
        ecm: EcmMotionConfig,
        hand_eye: HandEyeConfig,
        duration_s: float,
        rng: np.random.Generator,
    ) -> MotionPlan:
        """Draw a plan of ``duration_s`` seconds for ``rig`` seen through ``camera``.

        Every part draws from its own child of ``rng``, so that changing one setting (say the exit
        rate) leaves the other parts (the wander, the ECM moves, the hand-eye) as they were.
        """
        instruments = {}
        for side, psm in zip((1.0, -1.0), PSM_NAMES, strict=True):
            position, wrist, roll, suturing, exits = rng.spawn(5)
            instruments[psm] = _InstrumentPlan(
                side=side,
                position=BandLimited.sample(position, 3, motion.band_hz),
                wrist=BandLimited.sample(wrist, 4, motion.wrist_band_hz),
                roll_home=float(roll.uniform(-0.5, 0.5)),
                suturing=event_starts(suturing, motion.suturing_per_min, motion.suturing_duration_s, duration_s),
                suturing_phase=float(roll.uniform(0, 2 * np.pi)),
                exits=event_starts(exits, motion.exits_per_min, motion.exit_duration_s, duration_s),
            )
        rng_crossings, rng_ecm, rng_hand_eye = rng.spawn(3)
        crossings = event_starts(rng_crossings, motion.crossings_per_min, motion.crossing_duration_s, duration_s)
        home = ecm.home
        if ecm.mode == "bursts":
            move_times = event_starts(rng_ecm, ecm.bursts_per_min, ecm.burst_duration_s, duration_s)
            goals = home + rng_ecm.uniform(-1.0, 1.0, size=(move_times.size, 4)) * ecm.half_range
        else:
            move_times, goals = np.zeros(0), np.zeros((0, 4))
        ecm_steps = Steps(home, goals, move_times, ecm.burst_duration_s)
        view_steps = Steps(
            home, goals, move_times + ecm.burst_duration_s + ecm.follow_delay_s, 2 * ecm.burst_duration_s
        )
        K = camera.K
        w, h = camera.image_size
        centre = np.array([((w - 1) / 2 - K[0, 2]) / K[0, 0], ((h - 1) / 2 - K[1, 2]) / K[1, 1]])
        half = np.array([w / 2 / K[0, 0], h / 2 / K[1, 1]])
        T_cam_home = T_CAM_ISI @ inverse(rig.T_base_ecm(home[None])[0])
        depth = float(transform_points(T_cam_home, rig.workspace_centre_base)[2])
        T_cam_ecm, axis, direction = hand_eye_mounting(hand_eye, rng_hand_eye)
        return cls(
            rig=rig,
            motion=motion,
            duration_s=duration_s,
            instruments=instruments,
            crossings=crossings,
            ecm=ecm_steps,
            view=view_steps,
            view_centre=centre,
            view_half=half,
            view_depth_m=depth,
            T_cam_ecm_start=T_cam_ecm,
            drift_axis=axis,
            drift_direction=direction,
            drift_rad=math.radians(hand_eye.drift_deg),
            drift_m=hand_eye.drift_mm * 1e-3,
        )

    # ------------------------------------------------------------------ evaluation
    def ecm_joints(self, t: ArrayLike) -> NDArray[np.float64]:
        """True ECM joints ``(N, 4)`` at times ``t (N,)`` s (the ECM has offsets but no backlash model)."""
        return np.clip(self.ecm(np.asarray(t, dtype=np.float64)), ECM_LIMITS[:, 0], ECM_LIMITS[:, 1])

    def image_targets(self, psm: str, t: ArrayLike) -> NDArray[np.float64]:
        """Planned shaft-end (wrist-pitch axis) positions ``(N, 3)``: image x, y (fractions of the half-size) and
        depth (m)."""
        t = np.asarray(t, dtype=np.float64)
        cfg, plan = self.motion, self.instruments[psm]
        wander = plan.position(t)
        still = 1.0 - 0.7 * np.minimum(window(t, plan.suturing, cfg.suturing_duration_s), 1.0)
        crossing = window(t, self.crossings, cfg.crossing_duration_s)
        x = plan.side * cfg.home_x * (1.0 - 2.4 * crossing) + cfg.wander_x * still * wander[:, 0]
        y = cfg.home_y + cfg.wander_y * still * wander[:, 1]
        depth = self.view_depth_m + cfg.wander_depth_m * still * wander[:, 2] - plan.side * 0.012 * crossing
        return np.stack([x, y, depth], axis=1)

    def psm_joints(self, psm: str, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Planned (commanded) PSM joints ``(N, 6)`` and jaw opening ``(N,)`` rad at times ``t (N,)`` s.

        :class:`~handeye_opt.sim.kinematic_error.KinematicErrors` turns them into measured and true joints.
        """
        t = np.asarray(t, dtype=np.float64)
        cfg, plan = self.motion, self.instruments[psm]
        target = self.image_targets(psm, t)
        xn = self.view_centre[0] + target[:, 0] * self.view_half[0]
        yn = self.view_centre[1] + target[:, 1] * self.view_half[1]
        p_view = np.stack([xn * target[:, 2], yn * target[:, 2], target[:, 2]], axis=1)
        T_base_view = self.rig.T_base_ecm(self.view(t)) @ T_CAM_ISI
        p_rcm = transform_points(inverse(self.rig.T_base_rcm[psm])[None] @ T_base_view, p_view)
        distance = np.linalg.norm(p_rcm, axis=1)
        u = p_rcm / distance[:, None]
        # excursions out of the view: the instrument is pulled back towards its RCM and returns
        exit_ = np.minimum(window(t, plan.exits, cfg.exit_duration_s), 1.0)
        distance = (1.0 - exit_) * distance + exit_ * cfg.exit_tip_distance_m
        q = np.empty((t.shape[0], 6))
        q[:, 0] = np.arctan2(u[:, 0], -u[:, 2])
        q[:, 1] = -np.arcsin(np.clip(u[:, 1], -1.0, 1.0))
        # aim the shaft end (wrist-pitch axis) at the target; the jaw pivot is 9.1 mm further
        q[:, 2] = distance + _SHAFT_END_PAST_RCM
        wrist = plan.wrist(t)
        sut = np.minimum(window(t, plan.suturing, cfg.suturing_duration_s), 1.0)
        cycle = 2 * np.pi * t / cfg.suturing_period_s + plan.suturing_phase
        wrist_limit = math.radians(cfg.wrist_limit_deg)
        q[:, 3] = plan.roll_home + 0.6 * wrist[:, 0] + sut * math.radians(cfg.suturing_roll_deg) * np.sin(cycle)
        q[:, 4] = 0.6 * wrist_limit * wrist[:, 1] + sut * 0.3 * wrist_limit * np.cos(cycle)
        q[:, 5] = 0.6 * wrist_limit * wrist[:, 2]
        jaw_lo, jaw_hi = np.radians(cfg.jaw_deg)
        jaw_free = 0.5 * (1.0 + wrist[:, 3])
        jaw_suture = 0.5 * (1.0 + np.sin(cycle - 0.5 * np.pi))
        jaw = jaw_lo + (jaw_hi - jaw_lo) * ((1.0 - sut) * jaw_free + sut * jaw_suture)
        angles = (
            cfg.yaw_limit_deg,
            cfg.pitch_limit_deg,
            0.0,
            cfg.roll_limit_deg,
            cfg.wrist_limit_deg,
            cfg.wrist_limit_deg,
        )
        high = np.repeat(np.radians(angles)[None], t.shape[0], axis=0)
        low = -high
        # insertion: the tip-distance range, reaching down to the excursion's distance during exits
        low[:, 2] = (1.0 - exit_) * cfg.tip_distance_m[0] + exit_ * cfg.exit_tip_distance_m + _TIP_PAST_RCM
        high[:, 2] = cfg.tip_distance_m[1] + _TIP_PAST_RCM
        return np.clip(q, low, high), jaw

    def T_cam_ecm(self, t: ArrayLike) -> NDArray[np.float64]:
        """True hand-eye ``(N, 4, 4)`` at times ``t (N,)`` s (constant, or drifting smoothly)."""
        t = np.asarray(t, dtype=np.float64)
        progress = 0.5 - 0.5 * np.cos(np.pi * np.clip(t / max(self.duration_s, 1e-9), 0.0, 1.0))
        R = so3_exp(progress[:, None] * self.drift_rad * self.drift_axis[None]) @ self.T_cam_ecm_start[:3, :3]
        p = self.T_cam_ecm_start[:3, 3] + progress[:, None] * self.drift_m * self.drift_direction[None]
        return make_transform(R, p)


def _unit(rng: np.random.Generator) -> NDArray[np.float64]:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def hand_eye_mounting(config: HandEyeConfig, rng: np.random.Generator) -> tuple[NDArray, NDArray, NDArray]:
    """The first frame's ``T_cam_ecm`` and the drift's rotation axis and translation direction."""
    azimuth = rng.uniform(0.0, 2 * np.pi)
    tilt_axis = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    R_isi_ecm = so3_exp(math.radians(config.roll_deg) * np.array([0.0, 0.0, 1.0])) @ so3_exp(
        math.radians(config.tilt_deg) * tilt_axis
    )
    T_isi_ecm = make_transform(R_isi_ecm, 1e-3 * config.offset_mm * _unit(rng))
    return T_CAM_ISI @ T_isi_ecm, _unit(rng), _unit(rng)
