"""Fault injection into the online stream: the session never raises, stays finite, recovers, counts faults."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import faults_online  # noqa: E402

from handeye_opt.factorgraph.change import ChangeConfig  # noqa: E402
from handeye_opt.factorgraph.methods import WINDOW_PARAMS  # noqa: E402

RECOVERY_BOUND = 120  # frames (4 s at 30 fps) after a data fault ends
DETECTION_BOUND = ChangeConfig(
    check_frames=WINDOW_PARAMS["change_check_frames"].default,
    window_frames=WINDOW_PARAMS["change_window_frames"].default,
    consecutive_checks=WINDOW_PARAMS["change_checks"].default,
).detection_delay_bound()
"""gtsam-window declares a change of the hand-eye at most M + K C - 2 frames after it (48 by default)."""
JUMP_RECOVERY_BOUND = DETECTION_BOUND + 60
"""Frames to follow a 1.8 deg / 4.1 mm jump of the true hand-eye: the detection bound, then the restarted
window gathers data until its error is back at the fault-free run's (measured 0-30 frames after the
restart for gtsam-window on glove-suturing seeds 0-3, 34-67 frames after the jump in all); 60 frames (2 s)."""


@pytest.fixture(scope="module")
def scene():
    from handeye_opt.sim import simulate

    return simulate("glove-suturing", frames=600, seed=2, overrides=faults_online.EXACT_KINEMATICS)


def check(rows, consumed, *, sees_detections=True):
    """Every fault survived; a fault in a stream the method reads online must show in its diagnostics.

    A method that does not read detections online cannot notice a jump of the true hand-eye, so it
    is not required to recover from one (the learned network maps images and kinematics only).
    """
    for row in rows:
        assert row["raised"] is None, row
        assert row["non_finite"] == 0, row
        bound = JUMP_RECOVERY_BOUND if row["stream"] == "truth" else RECOVERY_BOUND
        if row["stream"] != "truth" or sees_detections:
            assert row["recovered_after"] is not None and row["recovered_after"] <= bound, row
        if row["stream"] in consumed:
            assert row["diagnostics"], f"{row['fault']}: no diagnostic counter saw it"
        assert all(type(v) is int for v in row["diagnostics"].values()), row  # counts, no fractions
        assert not any(k.endswith("_frame") for k in row["diagnostics"]), row  # nor frame numbers


@pytest.mark.filterwarnings("error::RuntimeWarning")  # nor does numpy warn of a fault's values on the way
def test_gtsam_window_survives_every_fault(scene):
    # exact kinematics: the detector's 2.5 px is the noise model, every other parameter the default; the
    # jump of the true hand-eye is held out by the robust kernel until change detection restarts the window
    rows = faults_online.inject(scene, "gtsam-window", {"sigma_px": 2.5}, start=150, length=90)
    check(rows, consumed={"kinematics", "keypoints", "time"})
    changes = {row["fault"]: row["diagnostics"].get("changes_detected", 0) for row in rows}
    assert changes.pop("handeye-jump") == 1  # the jump is declared once
    jump = next(row for row in rows if row["fault"] == "handeye-jump")
    assert jump["changed"]["last_change_frame"][0] is None  # a frame number: shown old -> new, not counted
    assert not any(changes.values()), changes  # data faults (bursts, blackouts, NaN, time) are not changes


def test_only_counters_are_counted():
    # lstm's fraction and counter; gtsam-window's frame numbers (one unset without the fault) and a longest run
    base = {"frames": 600, "outlying_inputs": 0.01, "stale_frames": 0, "last_change_frame": None, "longest_blackout": 1}
    faulted = {**base, "outlying_inputs": 0.2, "stale_frames": 90, "last_change_frame": 340, "longest_blackout": 90}
    faulted["arm_retest_frame"] = 401  # only in the faulted run
    counted, changed = faults_online.diagnostics_changes(base, faulted)
    assert counted == {"stale_frames": 90}
    assert changed == {
        "outlying_inputs": (0.01, 0.2),
        "last_change_frame": (None, 340),
        "longest_blackout": (1, 90),
        "arm_retest_frame": (None, 401),
    }


@pytest.mark.slow
def test_lstm_survives_every_fault(tmp_path):
    from comparisons.learned import TrainConfig, train
    from handeye_opt.sim import simulate

    rec = simulate("glove-suturing", frames=420, seed=3, images=True, overrides=faults_online.EXACT_KINEMATICS)
    model = train(TrainConfig().with_overrides({"epochs": 2}), [rec], [], progress=False)
    path = model.save(tmp_path / "m.pt")
    rows = faults_online.inject(rec, "lstm", {"model": str(path)}, start=150, length=90)
    check(rows, consumed={"kinematics", "time"}, sees_detections=False)  # online it reads images and kinematics
