"""Kinematic errors: offsets through the cable coupling, backlash, deflection, SUJ error, realised sizes."""

import numpy as np
import pytest

from handeye_opt.errors import ValidationError
from handeye_opt.sim import simulate_scene
from handeye_opt.sim.kinematic_error import CABLE_COUPLING, KinematicErrorConfig, KinematicErrors, play
from handeye_opt.sim.kinematics import psm_fk
from handeye_opt.sim.scenario import resolve_scenario

ZERO = dict(
    arm_offset_deg=[0.0, 0.0],
    insertion_offset_mm=[0.0, 0.0],
    roll_offset_deg=[0.0, 0.0],
    wrist_offset_deg=[0.0, 0.0],
    backlash_deg=[0.0, 0.0],
    deflection_mm=0.0,
)


def _overrides(**values):
    return [f"kinematic_error.{k}={v}".replace("'", '"') for k, v in values.items()]


def test_without_errors_the_reports_are_the_truth():
    scenario = resolve_scenario("glove-suturing", frames=300, overrides=_overrides(**ZERO))
    scene = simulate_scene(scenario, seed=3)
    for psm in scene.T_ecm_psm:
        np.testing.assert_allclose(scene.T_ecm_psm[psm], scene.T_ecm_psm_true[psm], atol=1e-12)
    assert max(e.max() for e in scene.tip_errors_mm().values()) < 1e-9


def test_an_insertion_offset_moves_the_tip_along_the_shaft_by_exactly_its_size():
    scenario = resolve_scenario(
        "glove-suturing", frames=300, overrides=_overrides(**{**ZERO, "insertion_offset_mm": [2.0, 2.0]})
    )
    scene = simulate_scene(scenario, seed=4)
    for errors in scene.tip_errors_mm().values():
        np.testing.assert_allclose(errors, 2.0, atol=1e-9)


def test_offsets_are_drawn_within_their_ranges_and_pass_through_the_coupling():
    config = KinematicErrorConfig()
    sessions = [KinematicErrors.sample(config, np.random.default_rng(s)) for s in range(400)]
    arm = np.degrees(np.abs([e.joint_offsets("psm1")[:2] for e in sessions])).ravel()
    lo, hi = config.arm_offset_deg
    assert arm.min() >= lo and arm.max() <= hi
    # uniform magnitudes: mean (lo+hi)/2, standard error (hi-lo)/sqrt(12 n); 4-sigma tolerance
    assert arm.mean() == pytest.approx((lo + hi) / 2, abs=4 * (hi - lo) / np.sqrt(12 * arm.size))
    insertion = np.abs([e.joint_offsets("psm2")[2] for e in sessions]) * 1e3
    assert insertion.min() >= config.insertion_offset_mm[0] and insertion.max() <= config.insertion_offset_mm[1]
    # the wrist-yaw offset mixes the wrist-pitch actuator (-0.8306) with the two jaw actuators
    e = sessions[0]
    a = e.psm["psm1"].actuator_offset
    assert e.joint_offsets("psm1")[5] == pytest.approx(-0.8306 * a[1] + 0.6089 * (a[2] + a[3]), abs=1e-15)
    roll = np.degrees(np.abs([s.joint_offsets("psm1")[3] for s in sessions]))
    assert roll.min() >= config.roll_offset_deg[0] - 1e-12 and roll.max() <= config.roll_offset_deg[1] + 1e-12


def test_play_operator_lags_by_the_half_width_and_holds_at_reversals():
    t = np.linspace(0, 4 * np.pi, 4001)
    x = np.sin(t)[:, None]
    y = play(x, np.array([0.1]))
    assert np.abs(y - x).max() == pytest.approx(0.1, abs=1e-12)
    rising = np.gradient(x[:, 0]) > 0.01
    np.testing.assert_allclose((x - y)[rising & (t > np.pi), 0], 0.1, atol=1e-12)  # load trails the motor
    # at the top reversal the load stands still while the motor turns through the dead band
    top = np.argmax(x[:1500, 0])
    assert np.ptp(y[top : top + 20, 0]) == 0.0


def test_backlash_gives_the_wrist_joints_hysteresis_of_the_configured_half_width():
    config = KinematicErrorConfig(backlash_deg=(2.0, 2.0), coupling=False)
    errors = KinematicErrors.sample(config, np.random.default_rng(0))
    t = np.linspace(0.0, 20.0, 2001)
    q = np.zeros((t.size, 6))
    q[:, 3:] = 0.5 * np.sin(t)[:, None]
    q_true, _ = errors.true_psm("psm1", q, 0.3 * np.sin(t), t)
    lag = np.degrees(np.abs(q_true[:, 3:] - q[:, 3:]))
    assert lag.max() == pytest.approx(2.0, abs=1e-9)
    np.testing.assert_array_equal(q_true[:, :3], q[:, :3])


def test_backlash_through_the_coupling_matrix():
    """Moving only the wrist pitch turns actuators 5, 6 and 7 (C's yaw and jaw rows must stay zero),
    so the wrist yaw picks up a lag of ``C[2,1] b5 + C[2,2] b6 + C[2,3] b7`` at steady motion."""
    config = KinematicErrorConfig(backlash_deg=(2.0, 2.0))
    errors = KinematicErrors.sample(config, np.random.default_rng(0))
    t = np.linspace(0.0, 20.0, 2001)
    q = np.zeros((t.size, 6))
    q[:, 4] = 0.5 * np.sin(t)
    q_true, jaw_true = errors.true_psm("psm1", q, np.zeros(t.size), t)
    b = errors.psm["psm1"].actuator_play
    pitch_lag = np.degrees(q_true[:, 4] - q[:, 4])
    yaw_lag = np.degrees(q_true[:, 5] - q[:, 5])
    assert np.abs(pitch_lag).max() == pytest.approx(2.0, abs=1e-9)  # b5 = 2 deg / |C[1,1]|
    expected = np.degrees(abs(CABLE_COUPLING[2, 1] * b[1] + CABLE_COUPLING[2, 2] * b[2] + CABLE_COUPLING[2, 3] * b[3]))
    assert np.abs(yaw_lag).max() == pytest.approx(expected, abs=1e-9)
    assert expected > 0.5
    # and the jaw, commanded shut, opens by the difference of its two actuators' play
    expected_jaw = np.degrees(abs(CABLE_COUPLING[3, 2] * b[2] + CABLE_COUPLING[3, 3] * b[3]))
    assert np.abs(np.degrees(jaw_true)).max() == pytest.approx(expected_jaw, abs=1e-9)


def test_deflection_sags_the_tip_by_the_configured_amount_at_full_insertion():
    config = KinematicErrorConfig(deflection_mm=1.5)
    errors = KinematicErrors.sample(config, np.random.default_rng(0))
    T_base_rcm = np.eye(4)
    T_base_rcm[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]  # shaft (-z_rcm) points up: gravity across it
    q = np.array([[0.3, 0.2, 0.24, 0, 0, 0], [0.3, 0.2, 0.12, 0, 0, 0]])
    T = psm_fk(q)
    bend = errors.deflection(T_base_rcm, q, T)
    moved = np.linalg.norm(bend[:, :3, 3] + np.einsum("nij,nj->ni", bend[:, :3, :3], T[:, :3, 3]) - T[:, :3, 3], axis=1)
    np.testing.assert_allclose(moved * 1e3, [1.5, 1.5 / 8], rtol=1e-9)  # cubic in the insertion


def test_default_presets_realise_2_to_5_mm_rms_and_report_it():
    for preset, (low, high) in (("glove-suturing", (2.0, 5.0)), ("prostatectomy", (2.0, 6.5))):
        scene = simulate_scene(resolve_scenario(preset, frames=600), seed=0)
        report = scene.report()
        assert low < report["tip_error_rms_mm"] < high
        assert set(report["tip_error_rms_mm_per_psm"]) == {"psm1", "psm2"}


def test_suj_error_shifts_the_reported_tip_by_a_constant_rigid_offset():
    overrides = _overrides(**{**ZERO, "suj_translation_mm": 10.0})
    scene = simulate_scene(resolve_scenario("glove-suturing", frames=200, overrides=overrides), seed=1)
    for errors in scene.tip_errors_mm().values():
        np.testing.assert_allclose(errors, 10.0, atol=1e-9)


def test_bad_error_configuration_is_rejected():
    with pytest.raises(
        ValidationError, match=r"kinematic_error\.arm_offset_deg: \[2, 1\]: min 2 is greater than max 1"
    ):
        KinematicErrorConfig(arm_offset_deg=[2, 1])
    with pytest.raises(ValidationError, match=r"kinematic_error\.deflection_mm: -1 must be >= 0"):
        KinematicErrorConfig(deflection_mm=-1)


def test_reported_joint_backlash_is_the_half_width_the_wrist_reaches():
    """The wrist yaw is driven by three actuators, so its lag bound is ``|C| b``, not the diagonal's;
    wrist motions at incommensurate frequencies line the plays up and reach it."""
    errors = KinematicErrors.sample(KinematicErrorConfig(), np.random.default_rng(0))
    t = np.linspace(0.0, 600.0, 60001)
    q = np.zeros((t.size, 6))
    for joint, frequency in zip(range(3, 6), (1.0, 1.37, 0.71), strict=True):
        q[:, joint] = 0.5 * np.sin(frequency * t)
    q_true, _ = errors.true_psm("psm1", q, 0.4 + 0.3 * np.sin(0.53 * t), t)
    lag = np.degrees(np.abs(q_true[:, 3:] - q[:, 3:])).max(axis=0)
    reported = np.array(errors.summary()["psm1"]["backlash_joint_deg"])
    assert (lag <= reported + 1e-9).all()
    np.testing.assert_allclose(lag, reported, rtol=0.01)
    assert reported[2] > 1.2 * np.degrees(abs(CABLE_COUPLING[2, 2]) * errors.psm["psm1"].actuator_play[2])
