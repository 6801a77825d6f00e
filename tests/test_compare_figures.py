"""Figure helpers: camera-motion periods from T_base_ecm, sample frames, and the files each figure writes."""

from __future__ import annotations

import dataclasses

import numpy as np
from synthetic import synthetic_recording

from comparisons import figures
from comparisons.figures import _spans, camera_motion, sample_frames, training_figure, training_title
from handeye_opt.geometry import make_transform, so3_exp


def test_camera_motion_marks_the_frames_where_the_ecm_moves():
    n = 40
    angles = np.zeros(n)
    angles[10:15] = np.linspace(0.01, 0.05, 5)  # moves over frames 10-14, then holds its new pose
    angles[15:] = 0.05
    angles[30:33] = [0.06, 0.07, 0.08]
    angles[33:] = 0.08
    T_base_ecm = make_transform(so3_exp(np.outer(angles, [0.0, 0.0, 1.0])), np.zeros((n, 3)))
    rec = dataclasses.replace(synthetic_recording(n, 0), T_base_ecm=T_base_ecm)
    moving = camera_motion(rec)
    assert _spans(moving) == [(10, 15), (30, 33)]
    assert camera_motion(synthetic_recording(n, 0)) is None


def test_sample_frames_prefer_frames_with_every_detection():
    rec = synthetic_recording(60, 1, miss_rate=0.5)
    frames = sample_frames(rec, 3)
    assert len(frames) == 3
    assert all(kp.detected[frames].all() for kp in rec.keypoints.values())


def test_training_figure_writes_png_and_pdf(tmp_path):
    paths = training_figure({"lstm": {"val_px": [30.0, 20.0, 15.0], "val_px_nominal": 40.0}}, "t", tmp_path / "tr")
    assert [p.name for p in paths] == ["tr.png", "tr.pdf"]
    assert paths[0].read_bytes()[:4] == b"\x89PNG" and paths[1].read_bytes()[:4] == b"%PDF"


def test_the_training_figure_title_fits_the_figure(monkeypatch):
    drawn = []
    monkeypatch.setattr(figures, "save_figure", lambda fig, stem: drawn.append(fig) or [])
    histories = {m: {"val_px": [30.0, 20.0], "val_px_nominal": 40.0} for m in ("lstm", "lstm-fixed")}
    training_figure(histories, training_title("glove-suturing-val-s0"), "unused")
    fig = drawn[0]
    fig.canvas.draw()
    title = fig.axes[0].title.get_window_extent(fig.canvas.get_renderer())
    assert 0 <= title.x0 and title.x1 <= fig.bbox.width and title.y1 <= fig.bbox.height


def test_translation_figure_bands_and_axes_that_fit_the_curves(tmp_path):
    from comparisons.figures import _figure, _limit_to, translation_figure
    from handeye_opt import Estimate

    rec = synthetic_recording(30, 2)
    cov = np.broadcast_to(np.diag([1e-6] * 3 + [0.1**2] * 3), (30, 6, 6))  # a 100 mm prior
    est = Estimate("window", rec.truth.T_cam_ecm, np.zeros(30), covariance=cov)
    paths = translation_figure(rec, {"window": est}, tmp_path / "tr")
    assert [p.name for p in paths] == ["tr.png", "tr.pdf"]
    _, axes = _figure(4.0, 3.0)
    ax = axes[0][0]
    ax.fill_between([0, 1], [-100.0, -100.0], [100.0, 100.0])
    _limit_to(ax, [np.array([2.0, 12.0]), np.array([np.nan, 4.0])])
    assert ax.get_ylim() == (2.0 - 1.5, 12.0 + 1.5)
    _limit_to(ax, [np.array([5.0, 5.0])])  # a constant line gets the minimum pad
    assert ax.get_ylim() == (4.0, 6.0)


def test_the_reprojection_figure_draws_the_tips_where_the_scorer_places_them(tmp_path, monkeypatch):
    # psm1's kinematics 3 mm off and an estimate that corrects them: the drawn '+' marks are the true
    # hand-eye's projection of the corrected points, i.e. the clean pixels (to rounding), not the points
    # as recorded (~30 px away at this depth)
    import comparisons.figures as figures
    from handeye_opt import Estimate

    rec = synthetic_recording(20, 3, sigma_px=0.0)
    b = np.array([0.003, -0.002, 0.001])
    reported = dict(rec.T_ecm_psm)
    reported["psm1"] = reported["psm1"].copy()
    reported["psm1"][:, :3, 3] += b
    biased = dataclasses.replace(rec, T_ecm_psm=reported)
    est = Estimate("m", rec.truth.T_cam_ecm, np.zeros(20), psm_correction_m={"psm1": np.broadcast_to(-b, (20, 3))})
    drawn = {}
    monkeypatch.setattr(figures, "save_figure", lambda fig, stem: drawn.setdefault("fig", fig) and [])
    figures.reprojection_figure(biased, {"m": est}, tmp_path / "f", frames=[7])
    (marks,) = [line for line in drawn["fig"].axes[0].get_lines() if line.get_label() == "m"]
    clean = np.stack([rec.truth.keypoints[name][7] for name in rec.keypoints])
    np.testing.assert_allclose(np.column_stack(marks.get_data()), clean, atol=1e-6)
