"""Non-geometric kinematic errors: what the robot reports versus where its instruments really are.

The reported kinematics are the nominal forward kinematics of the *measured* joints; the truth is
the forward kinematics of the *true* joints plus the shaft's deflection. Following the reference's
recipe (``dvrk.md``, "Error magnitudes"):

- per-session joint offsets: ``dq1``, ``dq2`` (arm), ``dq3`` (insertion), and offsets of the wrist
  actuators, which reach the roll, wrist-pitch and wrist-yaw joints through the cable-coupling matrix
  ``C`` (actuators 4..7 -> roll, wrist pitch, wrist yaw, jaw);
- backlash: the cables have play, so the true wrist (the load) lags the motors by up to a half-width
  ``b`` when the motion reverses (a play operator per actuator, passed through ``C`` as well);
- deflection: the shaft sags under gravity like a cantilever, ``delta = delta_full (L / L_full)^3``,
  perpendicular to the shaft, with the matching slope ``1.5 delta / L``;
- optional setup-joint (SUJ) registration error of each PSM's RCM, and ECM joint offsets.

The motion plan's joints are the commands the motors follow (what the encoders read before offsets).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..geometry import make_transform, so3_exp, so3_log
from . import checks
from .kinematics import PSM_LIMITS
from .rig import PSM_NAMES

CABLE_COUPLING = np.array(
    [
        [-1.5632, 0.0, 0.0, 0.0],
        [0.0, 1.0186, 0.0, 0.0],
        [0.0, -0.8306, 0.6089, 0.6089],
        [0.0, 0.0, -1.2177, 1.2177],
    ]
)
"""PSM Classic + LND: actuators 4..7 to joints [roll, wrist_pitch, wrist_yaw, jaw]."""

_FULL_INSERTION_M = float(PSM_LIMITS[2, 1])


@dataclass(frozen=True)
class KinematicErrorConfig:
    """Sizes of the kinematic errors (section ``kinematic_error``). Ranges ``[min, max]`` give the
    magnitude drawn uniformly per session and joint, with a random sign.

    Parameters
    ----------
    arm_offset_deg : (float, float)
        Offsets of the yaw and pitch joints (q1, q2), deg.
    insertion_offset_mm : (float, float)
        Offset of the insertion joint (q3), mm.
    roll_offset_deg, wrist_offset_deg : (float, float)
        Offsets of the roll actuator and the wrist actuators, as the angle each gives its own joint, deg.
    backlash_deg : (float, float)
        Half-width of the play of the roll and wrist actuators, as an angle of their own joint, deg.
    coupling : bool
        Pass the wrist errors through the cable-coupling matrix (else each acts on its joint alone).
    deflection_mm : float
        Sag of the jaw pivot at full insertion (0.24 m), mm; cubic in the insertion.
    suj_translation_mm, suj_rotation_deg : float
        Size of each PSM RCM's registration error through the setup joints (random direction), mm, deg.
    ecm_offset_deg : float
        Magnitude of the ECM yaw, pitch and roll offsets (random sign), deg.
    ecm_insertion_offset_mm : float
        Magnitude of the ECM insertion offset, mm.
    """

    arm_offset_deg: tuple[float, float] = (0.3, 1.0)
    insertion_offset_mm: tuple[float, float] = (1.0, 2.5)
    roll_offset_deg: tuple[float, float] = (1.0, 3.0)
    wrist_offset_deg: tuple[float, float] = (2.0, 5.0)
    backlash_deg: tuple[float, float] = (1.0, 3.0)
    coupling: bool = True
    deflection_mm: float = 1.0
    suj_translation_mm: float = 0.0
    suj_rotation_deg: float = 0.0
    ecm_offset_deg: float = 0.0
    ecm_insertion_offset_mm: float = 0.0

    def __post_init__(self) -> None:
        s = "kinematic_error."
        for name, high in (
            ("arm_offset_deg", 10.0),
            ("insertion_offset_mm", 20.0),
            ("roll_offset_deg", 20.0),
            ("wrist_offset_deg", 20.0),
            ("backlash_deg", 20.0),
        ):
            object.__setattr__(self, name, checks.interval(s + name, getattr(self, name), 0.0, high))
        checks.boolean(s + "coupling", self.coupling)
        checks.number(s + "deflection_mm", self.deflection_mm, 0.0, 20.0)
        checks.number(s + "suj_translation_mm", self.suj_translation_mm, 0.0, 100.0)
        checks.number(s + "suj_rotation_deg", self.suj_rotation_deg, 0.0, 20.0)
        checks.number(s + "ecm_offset_deg", self.ecm_offset_deg, 0.0, 10.0)
        checks.number(s + "ecm_insertion_offset_mm", self.ecm_insertion_offset_mm, 0.0, 20.0)


def play(inputs: NDArray[np.float64], half_width: NDArray[np.float64]) -> NDArray[np.float64]:
    """The play (backlash) operator along time: ``y_k = clip(y_{k-1}, x_k - b, x_k + b)``, ``y_0 = x_0``.

    ``inputs (N, C)`` are the driving positions, ``half_width (C,)`` the play; returns the load ``(N, C)``.
    """
    out = np.empty_like(inputs)
    y = inputs[0].copy()
    low, high = inputs - half_width, inputs + half_width
    for k in range(inputs.shape[0]):
        y = np.minimum(np.maximum(y, low[k]), high[k])
        out[k] = y
    return out


@dataclass(frozen=True)
class _PsmErrors:
    arm_offset: NDArray[np.float64]  # (3,) dq1, dq2 (rad), dq3 (m)
    actuator_offset: NDArray[np.float64]  # (4,) actuators 4..7, rad
    actuator_play: NDArray[np.float64]  # (4,) half-widths, rad
    T_rcm_true_rcm_reported: NDArray[np.float64]  # (4, 4) SUJ registration error


@dataclass(frozen=True)
class KinematicErrors:
    """One session's sampled errors; maps planned joints to measured and true ones."""

    config: KinematicErrorConfig
    coupling: NDArray[np.float64]
    psm: dict[str, _PsmErrors]
    ecm_offset: NDArray[np.float64]  # (4,)

    @classmethod
    def sample(cls, config: KinematicErrorConfig, rng: np.random.Generator) -> KinematicErrors:
        """Draw the per-session offsets, play and registration errors."""

        def signed(interval: tuple[float, float], n: int) -> NDArray[np.float64]:
            return rng.uniform(*interval, size=n) * rng.choice([-1.0, 1.0], size=n)

        C = CABLE_COUPLING if config.coupling else np.eye(4)
        gain = np.abs(np.diag(CABLE_COUPLING)) if config.coupling else np.ones(4)
        psm = {}
        for name in PSM_NAMES:
            arm = np.concatenate(
                [np.radians(signed(config.arm_offset_deg, 2)), 1e-3 * signed(config.insertion_offset_mm, 1)]
            )
            joint_sizes = np.radians(
                np.concatenate([signed(config.roll_offset_deg, 1), signed(config.wrist_offset_deg, 3)])
            )
            play_sizes = np.radians(np.abs(signed(config.backlash_deg, 4)))
            rotation = math.radians(config.suj_rotation_deg) * _unit(rng)
            translation = 1e-3 * config.suj_translation_mm * _unit(rng)
            psm[name] = _PsmErrors(
                arm_offset=arm,
                actuator_offset=joint_sizes / gain,
                actuator_play=play_sizes / gain,
                T_rcm_true_rcm_reported=make_transform(so3_exp(rotation), translation),
            )
        ecm = np.concatenate(
            [
                np.radians(config.ecm_offset_deg) * rng.choice([-1.0, 1.0], size=2),
                [1e-3 * config.ecm_insertion_offset_mm * rng.choice([-1.0, 1.0])],
                [np.radians(config.ecm_offset_deg) * rng.choice([-1.0, 1.0])],
            ]
        )
        return cls(config, C, psm, ecm)

    def joint_offsets(self, psm: str) -> NDArray[np.float64]:
        """Measured minus commanded joints ``(6,)`` of ``psm``, constant over the session (rad, m)."""
        e = self.psm[psm]
        return np.concatenate([e.arm_offset, (self.coupling @ e.actuator_offset)[:3]])

    def measured_psm(self, psm: str, q_plan: NDArray[np.float64]) -> NDArray[np.float64]:
        """The joints the robot reports ``(N, 6)`` for the planned (commanded) joints ``(N, 6)``."""
        return q_plan + self.joint_offsets(psm)[None]

    def true_psm(
        self, psm: str, q_plan: NDArray[np.float64], jaw_plan: NDArray[np.float64], time: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The joints ``(N, 6)`` and jaw ``(N,)`` the instrument really has: the wrist lags by the play.

        ``time (N,)`` s orders the samples (any order, e.g. kinematics and video stamps together); the
        play operator runs along increasing time.
        """
        order = np.argsort(time, kind="stable")
        wrist = np.column_stack([q_plan[:, 3:6], jaw_plan])[order]
        C = self.coupling
        actuators = np.linalg.solve(C, wrist.T).T
        load = C @ play(actuators, self.psm[psm].actuator_play).T
        q_true = q_plan.copy()
        jaw_true = np.empty_like(jaw_plan)
        q_true[order, 3:6] = load[:3].T
        jaw_true[order] = load[3]
        return q_true, jaw_true

    def deflection(self, T_base_rcm: NDArray[np.float64], q: NDArray[np.float64], T_rcm_tip: NDArray[np.float64]):
        """The shaft's sag as a transform ``D (N, 4, 4)`` in the RCM frame: the true distal frames are
        ``D @ T_rcm_x`` for the nominal ``T_rcm_x`` (wrist, jaw pivot, jaws).

        The jaw pivot moves ``delta (q3 / 0.24)^3`` along gravity's component across the shaft and the
        wrist tilts about the pivot by the cantilever slope ``1.5 delta / L`` (``L`` its distance past the RCM).
        """
        n = T_rcm_tip.shape[0]
        delta_full = 1e-3 * self.config.deflection_mm
        if delta_full == 0.0:
            return np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        gravity = T_base_rcm[:3, :3].T @ np.array([0.0, 0.0, -1.0])
        pivot = T_rcm_tip[:, :3, 3]
        length = np.linalg.norm(pivot, axis=1)
        shaft = pivot / length[:, None]
        across = gravity[None] - (shaft @ gravity)[:, None] * shaft
        across /= np.linalg.norm(across, axis=1, keepdims=True)
        delta = delta_full * (np.clip(q[:, 2], 0.0, None) / _FULL_INSERTION_M) ** 3
        slope = 1.5 * delta / np.maximum(length, 1e-3)
        R = so3_exp(slope[:, None] * np.cross(shaft, across))
        # rotate about the pivot, then move it: p -> R (p - pivot) + pivot + delta * across
        t = pivot + delta[:, None] * across - np.einsum("nij,nj->ni", R, pivot)
        return make_transform(R, t)

    def reported_T_base_rcm(self, psm: str, T_base_rcm: NDArray[np.float64]) -> NDArray[np.float64]:
        """The RCM frame as the setup joints report it ``(4, 4)``, given the true one."""
        return T_base_rcm @ self.psm[psm].T_rcm_true_rcm_reported

    def measured_ecm(self, q_ecm: NDArray[np.float64]) -> NDArray[np.float64]:
        """ECM joints as reported ``(N, 4)`` for the true ones."""
        return q_ecm + self.ecm_offset[None]

    def summary(self) -> dict:
        """The sampled errors in report units (deg, mm), JSON-serialisable."""
        out: dict = {"ecm_joint_offsets": _report_units(self.ecm_offset, prismatic=2)}
        for name, e in self.psm.items():
            T = e.T_rcm_true_rcm_reported
            out[name] = {
                "joint_offsets": _report_units(self.joint_offsets(name), prismatic=2),
                # a joint driven by several actuators gets the play of each: |C| b bounds its half-width
                "backlash_joint_deg": np.degrees(np.abs(self.coupling) @ e.actuator_play)[:3].tolist(),
                "suj_error_mm": float(np.linalg.norm(T[:3, 3]) * 1e3),
                "suj_error_deg": float(np.degrees(np.linalg.norm(so3_log(T[:3, :3])))),
            }
        return out


def _report_units(offsets: NDArray[np.float64], prismatic: int) -> list[float]:
    scaled = np.degrees(offsets)
    scaled[prismatic] = offsets[prismatic] * 1e3
    return scaled.tolist()


def _unit(rng: np.random.Generator) -> NDArray[np.float64]:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)
