"""AX=XB inversion check: the fast check makes the full comparison's decision, over many seeds and inputs.

The check used to re-solve Park-Martin on the inverted hand poses and compare median fits. It now
reuses the shared motions, logs and residuals and stops early when the inverted fit's rotation term
alone clears the bar; the reference below is the full comparison written out from public pieces
(``np.median``, ``solve_park``, ``motion_residuals`` on freshly built motions), so these tests show
the decision is the same: inverted inputs caught as often as before, no false alarms on clean or
noisy inputs.
"""

from __future__ import annotations

import numpy as np
import pytest

import baselines.axxb.diagnostics as diagnostics_module
from baselines.axxb import METHODS, calibrate_hand_eye
from baselines.axxb.diagnostics import INVERSION_RATIO, inversion_check, motion_residuals
from baselines.axxb.motions import gate_motions, relative_motions
from baselines.axxb.solvers import SOLVERS, solve_park
from baselines.axxb.synthetic import synthetic_scene
from handeye_opt import solve
from handeye_opt.errors import ValidationError
from handeye_opt.geometry import inverse, rotation_error
from handeye_opt.sim import simulate

SETUPS = ("eye-in-hand", "eye-to-hand")
VARIANTS = ("clean", "noisy", "very noisy", "hand inverted", "target inverted")
NOISE = {
    "clean": {},
    "noisy": {"noise_rot_deg": 0.2, "noise_trans_m": 1e-3, "hand_noise_rot_deg": 0.05, "hand_noise_trans_m": 2e-4},
    "very noisy": {"noise_rot_deg": 1.0, "noise_trans_m": 5e-3, "hand_noise_rot_deg": 0.2, "hand_noise_trans_m": 1e-3},
    "hand inverted": {"noise_rot_deg": 0.2, "noise_trans_m": 1e-3},
    "target inverted": {"noise_rot_deg": 0.2, "noise_trans_m": 1e-3},
}


def _inputs(variant: str, setup: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    n_poses = 6 + seed % 10
    scene = synthetic_scene(n_poses, setup, seed=seed, **NOISE[variant])
    return scene.inputs(inverted=variant.removesuffix(" inverted") if variant.endswith(" inverted") else None)


def _full_comparison_says_inverted(T_base_hand, T_cam_target, method: str, setup: str, pairs: str) -> bool:
    """The original check, written out: Park on the inverted hand poses, median fits, ratio."""
    motions = relative_motions(T_base_hand, T_cam_target, setup, pairs)
    keep = gate_motions(motions, min_rotation_deg=1.0, max_rotation_deg=179.0).keep
    A, B = motions.A[keep], motions.B[keep]
    B_inverted = relative_motions(inverse(T_base_hand), T_cam_target, setup, pairs).B[keep]

    # one length for both fits: the larger median hand translation (a short one inflates a fit's score)
    length = max(max(float(np.median(np.linalg.norm(b[:, :3, 3], axis=-1))) for b in (B, B_inverted)), 1e-3)

    def score(B_k: np.ndarray, X: np.ndarray) -> float:
        rot, trans = motion_residuals(A, B_k, X)
        return float(np.median(rot)) + float(np.median(trans)) / length

    given = score(B, SOLVERS[method](A, B))
    return score(B_inverted, solve_park(A, B_inverted)) < INVERSION_RATIO * given


def _api_says_inverted(T_base_hand, T_cam_target, method: str, setup: str, pairs: str) -> bool:
    try:
        calibrate_hand_eye(T_base_hand, T_cam_target, method, setup, pairs=pairs)
    except ValidationError as error:
        assert "looks inverted" in str(error)
        return True
    return False


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("variant", VARIANTS)
def test_same_decision_as_the_full_comparison(variant: str, setup: str) -> None:
    # 40 seeds x 5 methods x 2 pair schemes per variant and setup: 400 decisions each.
    decisions = []
    for seed in range(40):
        T_base_hand, T_cam_target = _inputs(variant, setup, seed)
        for method in METHODS:
            for pairs in ("all", "consecutive"):
                expected = _full_comparison_says_inverted(T_base_hand, T_cam_target, method, setup, pairs)
                assert _api_says_inverted(T_base_hand, T_cam_target, method, setup, pairs) == expected, (
                    seed,
                    method,
                    pairs,
                )
                decisions.append(expected)
    # Inverted inputs are always caught and correct ones never flagged, in the reference as in the API.
    assert all(decisions) if "inverted" in variant else not any(decisions)


def test_undecided_by_rotation_goes_on_to_the_full_fit(monkeypatch) -> None:
    # Feeding the given motions as the "inverted" ones makes both fits equal. With a large
    # translation noise the translation term dominates the given score, so the inverted rotation
    # term alone (about the given one) stays below INVERSION_RATIO times it: the check must go on
    # to solve the inverted translation, and then pass (equal fits are not "far better").
    scene = synthetic_scene(10, seed=3, noise_rot_deg=0.01, noise_trans_m=0.02)
    motions = relative_motions(scene.T_base_hand, scene.T_cam_target)
    X = solve_park(motions.A, motions.B)
    solves = []
    translation = diagnostics_module.solve_translation
    monkeypatch.setattr(diagnostics_module, "solve_translation", lambda *args: solves.append(1) or translation(*args))
    inversion_check(motions.A, motions.B, X, motions.B, "eye-in-hand")
    assert len(solves) == 1


def test_decided_by_rotation_skips_the_translation(monkeypatch) -> None:
    # Correct, mildly noisy inputs: the inverted hypothesis misses by degrees in rotation alone.
    scene = synthetic_scene(10, seed=4, noise_rot_deg=0.2, noise_trans_m=1e-3)
    motions = relative_motions(scene.T_base_hand, scene.T_cam_target)
    inverted = relative_motions(inverse(scene.T_base_hand), scene.T_cam_target)
    monkeypatch.setattr(diagnostics_module, "solve_translation", None)
    inversion_check(motions.A, motions.B, solve_park(motions.A, motions.B), inverted.B, "eye-in-hand")


def test_a_narrow_rcm_session_is_not_called_inverted() -> None:
    # consecutive views of an RCM session: the given hand motions translate ~4x less than the inverted
    # ones, and with each fit's translation residual scaled by its own length the given input scored
    # worse (1.18 deg / 3.12 mm against 0.753 deg / 4.72 mm inverted) and was refused as inverted
    session = simulate("calibration-rcm", seed=0)
    estimate = solve(session, "tsai", pairs="consecutive")
    assert np.degrees(rotation_error(estimate.T_cam_ecm[0], session.truth.T_cam_ecm[0])) < 3.0
