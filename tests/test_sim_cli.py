"""``handeye-opt simulate`` through the console entry point."""

import numpy as np

from handeye_opt.cli.main import main
from handeye_opt.recording_io import load_recording


def test_simulate_writes_a_recording_and_prints_a_summary(tmp_path, capsys):
    out = tmp_path / "rec.h5"
    status = main(
        ["simulate", "--preset", "prostatectomy", "--frames", "90", "--seed", "4", "--set", "detector.sigma_px=1.5",
         "-o", str(out)]
    )  # fmt: skip
    assert status == 0
    printed = capsys.readouterr().out
    assert "prostatectomy: 90 frames" in printed and "mm RMS" in printed and str(out) in printed
    rec = load_recording(out)
    assert rec.n_frames == 90 and rec.meta["sim"]["scenario"]["detector"]["sigma_px"] == 1.5
    assert f"{rec.meta['sim']['tip_error_rms_mm']:.2f} mm" in printed
    assert main(["info", str(out)]) == 0
    assert "tip_error_rms_mm" in capsys.readouterr().out


def test_simulate_with_a_scenario_file(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    scenario.write_text('preset = "prostatectomy"\nframes = 40\n[detector]\nmiss_rate = 0.0\noutlier_rate = 0.0\n')
    out = tmp_path / "rec.h5"
    assert main(["simulate", "--scenario", str(scenario), "--seed", "1", "-q", "-o", str(out)]) == 0
    rec = load_recording(out)
    assert rec.n_frames == 40
    assert rec.name == "prostatectomy" and rec.meta["sim"]["scenario"]["ecm"]["mode"] == "bursts"  # the file's preset
    assert main(["simulate", "--preset", "glove-suturing", "--scenario", str(scenario), "-q", "-o", str(out)]) == 0
    assert load_recording(out).name == "glove-suturing"  # an explicit preset wins over the file's
    scenario.write_text("frames = 30\n")
    assert main(["simulate", "--scenario", str(scenario), "-q", "-o", str(out)]) == 0
    assert load_recording(out).name == "glove-suturing"  # no preset named anywhere: the default
    for kp in rec.keypoints.values():
        seen = np.isfinite(rec.truth.keypoints[kp.psm + "_tip"]).all(axis=1)
        assert kp.detected.sum() <= seen.sum()


def test_bad_input_exits_2_with_one_line(tmp_path, capsys):
    out = tmp_path / "x.h5"
    assert main(["simulate", "--preset", "nope", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unknown preset 'nope'; presets: calibration-free" in err and "Traceback" not in err
    assert main(["simulate", "--set", "motion.pitch_limit_deg=80", "-o", str(out)]) == 2
    assert "motion.pitch_limit_deg: 80.0 deg is outside the PSM joint range +-53.0 deg" in capsys.readouterr().err
    assert not out.exists()
