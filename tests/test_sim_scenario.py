"""Scenarios: presets, TOML files, --set overrides, and clear rejection of bad values."""

import dataclasses

import pytest

from handeye_opt.errors import RecordingFormatError, ValidationError
from handeye_opt.sim import simulate
from handeye_opt.sim.scenario import (
    Scenario,
    load_preset,
    load_scenario_file,
    parse_override,
    preset_names,
    resolve_scenario,
)


def test_the_presets_load_with_their_defining_settings():
    assert set(preset_names()) == {
        "glove-suturing", "prostatectomy", "prostatectomy-suj", "calibration-rcm", "calibration-free"
    }  # fmt: skip
    glove, prost = load_preset("glove-suturing"), load_preset("prostatectomy")
    assert glove.ecm.mode == "static" and glove.occluders.slots == 0 and not glove.render.specular
    assert prost.ecm.mode == "bursts" and prost.occluders.slots > 0 and prost.render.specular and prost.render.blood
    assert prost.hand_eye.drift_mm == pytest.approx(2.15) and prost.hand_eye.drift_deg == pytest.approx(0.54)
    assert prost.kinematic_error.arm_offset_deg[1] > glove.kinematic_error.arm_offset_deg[1]
    assert load_preset("calibration-rcm").calibration.motion == "rcm"
    assert load_preset("calibration-free").calibration.motion == "free"
    assert load_preset("calibration-free").kind == "calibration"
    # prostatectomy-suj is prostatectomy (its base preset) with 15 mm of setup-joint error per arm
    suj = load_preset("prostatectomy-suj")
    assert suj.name == "prostatectomy-suj" and suj.kinematic_error.suj_translation_mm == 15.0
    assert dataclasses.replace(suj, name=prost.name, kinematic_error=prost.kinematic_error) == prost
    assert dataclasses.replace(prost.kinematic_error, suj_translation_mm=15.0) == suj.kinematic_error


def test_overrides_parse_toml_values_and_reach_every_section():
    s = load_preset("glove-suturing").with_overrides(
        [
            "detector.sigma_px=1.25",
            "ecm.mode=bursts",  # a bare word is a string
            'detector.keypoints=["tip", "wrist"]',
            "kinematic_error.coupling=false",
            "render.image_size=[320, 180]",
            "calibration.n_views=5",
            "frames=77",
        ]
    )
    assert s.detector.sigma_px == 1.25 and s.ecm.mode == "bursts"
    assert s.detector.keypoints == ("tip", "wrist")
    assert s.kinematic_error.coupling is False
    assert s.render.image_size == (320, 180) and s.calibration.n_views == 5 and s.frames == 77
    assert parse_override("motion.band_hz=[0.1, 0.5]") == ("motion.band_hz", [0.1, 0.5])


def test_round_trip_through_plain_data():
    s = load_preset("prostatectomy")
    assert Scenario.from_dict(s.to_dict()) == s


def test_scenario_file_over_its_preset_then_overrides(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('preset = "prostatectomy"\nframes = 120\n[detector]\nsigma_px = 1.5\n')
    s = load_scenario_file(path)
    assert s.name == "prostatectomy" and s.frames == 120 and s.detector.sigma_px == 1.5
    assert s.ecm.mode == "bursts"  # from the preset
    s2 = resolve_scenario("glove-suturing", file=path, overrides=["detector.sigma_px=2.0"], frames=50)
    assert s2.ecm.mode == "static"  # an explicit preset wins over the file's
    assert s2.detector.sigma_px == 2.0 and s2.frames == 50


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("frames=-5", r"frames: -5 must be an integer >= 1"),
        ("frames=0", r"frames: 0 must be an integer >= 1"),
        ("fps=0", r"fps: 0 must be > 0"),
        ("motion.yaw_limit_deg=120", r"motion\.yaw_limit_deg: 120.0 deg is outside the PSM joint range \+-91\.0 deg"),
        ("motion.tip_distance_m=[0.05, 0.3]", r"motion\.tip_distance_m: .*within \[0\.045, 0\.2335\]"),
        ("motion.tip_distance_m=[0.2, 0.1]", r"motion\.tip_distance_m: .*min 0\.2 is greater than max 0\.1"),
        ("ecm.home_pitch_deg=60", r"ecm\.home_pitch_deg: 60.0 \+- 8.0 deg leaves the ECM pitch joint range"),
        ("ecm.home_insertion_m=0.25", r"ecm\.home_insertion_m: .*leaves the ECM insertion joint range \[0, 0\.255\]"),
        ("ecm.mode=wobble", r"ecm\.mode: 'wobble' is not one of static, bursts"),
        ("detector.miss_rate=1.5", r"detector\.miss_rate: 1\.5 must be <= 1"),
        ('detector.keypoints=["nose"]', r"detector\.keypoints: 'nose' is not one of tip, wrist"),
        ("detector.sigma_px=fast", r"detector\.sigma_px: 'fast' is not a finite number"),
        ("camera.model=webcam", r"camera\.model: 'webcam' is not one of dvrk-hd, xi-endovis, classic-sd"),
        ("rig.scope=fisheye", r"rig\.scope: 'fisheye' is not one of straight, 30up, 30down"),
        ("motion.nonsense=1", r"unknown key 'motion\.nonsense'; valid keys in motion: tip_distance_m, yaw_limit_deg"),
        ("nosection.key=1", r"unknown section 'nosection'; sections: camera, rig, ecm"),
        ("motion=1", r"'motion' is a section; set one of its keys: tip_distance_m"),
        ("sigma", r"expected key=value"),
    ],
)
def test_bad_values_are_rejected_naming_the_field(override, message):
    with pytest.raises(ValidationError, match=message):
        load_preset("glove-suturing").with_overrides([override])


def test_unknown_preset_names_the_known_ones():
    with pytest.raises(ValidationError, match="unknown preset 'surgery'; presets: calibration-free, calibration-rcm"):
        resolve_scenario("surgery")


def test_bad_scenario_files(tmp_path):
    with pytest.raises(ValidationError, match="no such scenario file"):
        load_scenario_file(tmp_path / "absent.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[motion\n")
    with pytest.raises(ValidationError, match="not valid TOML"):
        load_scenario_file(broken)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[motoin]\nhome_x = 0.1\n")
    with pytest.raises(ValidationError, match="unknown section 'motoin'; sections: camera, rig"):
        load_scenario_file(unknown)
    typo = tmp_path / "typo.toml"
    typo.write_text("[detector]\nsigma = 0.1\n")
    with pytest.raises(ValidationError, match=r"unknown key 'detector\.sigma'; valid keys in detector: keypoints"):
        load_scenario_file(typo)


def test_sections_are_frozen():
    s = Scenario()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.frames = 3  # type: ignore[misc]


def test_camera_section_builds_models_resized_or_from_a_file(tmp_path):
    from handeye_opt.camera import save_opencv_yaml
    from handeye_opt.sim.cameras import CAMERA_MODELS, CameraConfig

    hd = CAMERA_MODELS["dvrk-hd"]
    assert CameraConfig().build() == hd
    small = CameraConfig(image_size=(640, 360)).build()
    assert small.image_size == (640, 360) and small.K[0, 0] == pytest.approx(hd.K[0, 0] / 3)
    assert CameraConfig(model="xi-endovis").build().image_size == (1280, 1024)
    path = tmp_path / "cam.yaml"
    save_opencv_yaml(CAMERA_MODELS["classic-sd"], path)
    assert CameraConfig(file=str(path)).build() == CAMERA_MODELS["classic-sd"]
    with pytest.raises(RecordingFormatError, match=r"camera\.file: .*absent\.yaml: no such camera file"):
        CameraConfig(file=str(tmp_path / "absent.yaml")).build()
    with pytest.raises(ValidationError, match=r"camera\.image_size: \[10, 10\], expected \[width, height\]"):
        CameraConfig(image_size=[10, 10])


def test_overrides_may_be_a_mapping_or_one_string_and_frames_errors_name_the_argument():
    # a dict was read as its keys (`--set 'detector.sigma_px': expected key=value`), a string letter by letter
    assert resolve_scenario("glove-suturing", overrides={"detector.sigma_px": 2.0}).detector.sigma_px == 2.0
    assert resolve_scenario("glove-suturing", overrides="detector.sigma_px=3.5").detector.sigma_px == 3.5
    assert resolve_scenario("glove-suturing", overrides=None) == resolve_scenario("glove-suturing")  # was a TypeError
    with pytest.raises(ValidationError, match=r"^the frames argument: frames: 0 must be an integer >= 1"):
        resolve_scenario("glove-suturing", frames=0)


def test_settings_a_kind_does_not_use_are_named_when_set_and_simulate_warns(caplog):
    # a surgery preset turned into a calibration session, or a detector section in a calibration file, was
    # simulated without a word about the settings it ignored
    assert all(load_preset(name).ignored_settings() == [] for name in preset_names())
    assert load_preset("glove-suturing").with_overrides(["kind=calibration"]).ignored_settings() == ["motion"]
    assert load_preset("calibration-rcm").with_overrides(["detector.sigma_px=9", "fps=60"]).ignored_settings() == [
        "fps",
        "detector",
    ]
    with caplog.at_level("WARNING", logger="handeye_opt.sim.simulate"):
        simulate("glove-suturing", frames=3, overrides=["calibration.n_views=12"])
    (record,) = caplog.records
    assert "a surgery scenario does not use calibration" in record.getMessage()
