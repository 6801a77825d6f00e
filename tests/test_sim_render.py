"""Rendered instrument frames: geometry consistency, determinism, depth order, clipping, occluders, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from handeye_opt.errors import ValidationError
from handeye_opt.geometry import so3_exp
from handeye_opt.sim.cameras import CAMERA_MODELS
from handeye_opt.sim.render import InstrumentPoints, RenderStyle, render_frames

CAMERA = CAMERA_MODELS["dvrk-hd"]
VIEW = CAMERA.resized((640, 360))
SHARP = RenderStyle(tissue=False, noise=0.0, blur_px=0.0, vignetting=0.0)
JAW_LENGTH_M, WRIST_LENGTH_M = 0.0102, 0.0091


def instrument(wrist, forward, back, jaw_angle, side=None) -> InstrumentPoints:
    """An instrument per frame from its wrist point, jaw direction, shaft direction and opening (rad)."""
    wrist, forward, back = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (wrist, forward, back))
    forward = forward / np.linalg.norm(forward, axis=1, keepdims=True)
    back = back / np.linalg.norm(back, axis=1, keepdims=True)
    if side is None:
        side = np.cross(forward, [0.0, 0.0, 1.0])
    side = side - np.sum(side * forward, axis=1, keepdims=True) * forward
    side = side / np.linalg.norm(side, axis=1, keepdims=True)
    pivot = wrist + WRIST_LENGTH_M * forward
    half = 0.5 * np.broadcast_to(jaw_angle, wrist.shape[:1])[:, None]
    tips = np.stack(
        [pivot + JAW_LENGTH_M * (np.cos(half) * forward + s * np.sin(half) * side) for s in (1.0, -1.0)], axis=1
    )
    return InstrumentPoints(wrist + 0.08 * back, wrist, pivot, tips)


def random_instruments(n: int, seed: int) -> tuple[InstrumentPoints, np.ndarray]:
    """Instruments with their wrist in the central part of the view at 60-150 mm, random orientation."""
    rng = np.random.default_rng(seed)
    pixels = rng.uniform([120, 70], [520, 290], size=(n, 2))
    depth = rng.uniform(0.06, 0.15, size=n)
    rays = VIEW.undistort_points(pixels, normalized=True)
    wrist = np.column_stack([rays * depth[:, None], depth])
    forward = rng.standard_normal((n, 3))
    forward[:, 2] = 0.3 * forward[:, 2]  # mostly across the view, as instruments are seen
    bend = so3_exp(rng.uniform(-0.8, 0.8, size=(n, 3)))
    back = -np.einsum("nij,nj->ni", bend, forward)
    return instrument(wrist, forward, back, rng.uniform(0.0, 1.0, size=n)), rng.integers(0, 1 << 30, size=n)


def drawn_tip(frame: np.ndarray, background: float, tip_px: np.ndarray, pivot_px: np.ndarray) -> np.ndarray | None:
    """Centroid of the jaw's pixels (at least half way from the background to the jaw's grey) that lie
    furthest along the pivot->tip direction; None if something else is drawn over the tip region."""
    direction = (tip_px - pivot_px) / np.linalg.norm(tip_px - pivot_px)
    inner = np.rint(pivot_px + 0.6 * (tip_px - pivot_px)).astype(int)
    jaw = float(frame[inner[1], inner[0]])
    if abs(jaw - background) < 20:
        return None
    reach = int(np.linalg.norm(tip_px - pivot_px)) + 8
    x0, y0 = (max(int(c) - reach, 0) for c in tip_px)
    window = frame[y0 : int(tip_px[1]) + reach, x0 : int(tip_px[0]) + reach].astype(float)
    coverage = (window - background) / (jaw - background)
    ys, xs = np.mgrid[y0 : y0 + window.shape[0], x0 : x0 + window.shape[1]]
    points = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
    along = (points - tip_px) @ direction
    lateral = np.abs((points - tip_px) @ np.array([-direction[1], direction[0]]))
    region = (lateral < 6.0) & (along > -0.5 * np.linalg.norm(tip_px - pivot_px)) & (along < 6.0)
    if np.any(region & (coverage.ravel() < -0.25)):
        return None  # the shaft or the other instrument crosses the tip
    mask = region & (coverage.ravel() >= 0.5)
    extreme = mask & (along >= along[mask].max() - 1.0)
    return points[extreme].mean(axis=0)


@pytest.mark.parametrize("blur_px", [0.0, 0.7])
def test_drawn_jaw_tip_is_at_the_projected_tip(blur_px: float) -> None:
    # Every jaw is a polygon whose distal edge is centred on the projected tip; antialiased drawing
    # puts the half-coverage contour on the edge (to 1/16 px fixed point), and a symmetric blur keeps
    # a straight edge's half-contrast crossing in place. The centroid of the extremal pixel row
    # (pixel centres, 1 px band) therefore sits within ~1 px of the projected tip: measured mean
    # 0.35 px, max 0.96 px; pointed (triangular) jaws would reach 1.8 px, jaws 2 mm too long 5.4 px.
    style = RenderStyle(tissue=False, noise=0.0, blur_px=blur_px, vignetting=0.0)
    points, _ = random_instruments(40, seed=11)
    frames = render_frames(CAMERA, {"psm1": points}, None, style, seed=0)
    background = float(frames[0, 0, 0])
    tips_px = VIEW.project(points.jaw_tips.reshape(-1, 3)).reshape(-1, 2, 2)
    pivot_px = VIEW.project(points.jaw_pivot)
    checked = 0
    for i in range(len(frames)):
        for k in range(2):
            length = np.linalg.norm(tips_px[i, k] - pivot_px[i])
            other = np.linalg.norm(tips_px[i, 1 - k] - tips_px[i, k])
            if length < 15 or other < 12 or not VIEW.in_image(tips_px[i, k : k + 1], margin_px=8)[0]:
                continue  # foreshortened jaw, or tips too close to tell apart, or near the border
            drawn = drawn_tip(frames[i], background, tips_px[i, k], pivot_px[i])
            if drawn is None:
                continue
            error = np.linalg.norm(drawn - tips_px[i, k])
            assert error < 1.5, f"frame {i} jaw {k}: drawn tip {error:.2f} px from the projected tip"
            checked += 1
    assert checked >= 20


def test_same_seed_same_bytes_and_seeds_matter() -> None:
    points, _ = random_instruments(6, seed=2)
    discs = np.full((6, 2, 3), np.nan)
    discs[:, 0] = [900.0, 500.0, 150.0]
    style = RenderStyle(specular=True, blood=True, texture_seed=5)
    first = render_frames(CAMERA, {"psm1": points}, discs, style, seed=7)
    again = render_frames(CAMERA, {"psm1": points}, discs, style, seed=7)
    assert first.dtype == np.uint8 and first.shape == (6, 360, 640)
    assert first.tobytes() == again.tobytes()
    other_noise = render_frames(CAMERA, {"psm1": points}, discs, style, seed=8)
    # sensor noise sigma 2.5 grey levels: independent draws differ by ~3.5 levels RMS
    assert 2.0 < np.sqrt(np.mean((first.astype(float) - other_noise) ** 2)) < 6.0
    other_texture = render_frames(CAMERA, {"psm1": points}, discs, RenderStyle(texture_seed=6), seed=7)
    assert np.mean(np.abs(first.astype(float) - other_texture)) > 10.0


def test_nearer_instrument_is_drawn_on_top() -> None:
    # two instruments crossing at the image centre; psm_near is 30 mm nearer, whatever the mapping order
    centre = np.append(VIEW.undistort_points(np.array([[320.0, 180.0]]), normalized=True)[0], 1.0)
    near = instrument(0.07 * centre + [-0.012, 0.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.3], 0.0)
    far = instrument(0.10 * centre + [0.0, -0.015, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.3], 0.0)
    alone = render_frames(CAMERA, {"near": near}, None, SHARP, seed=0)[0]
    for mapping in ({"far": far, "near": near}, {"near": near, "far": far}):
        both = render_frames(CAMERA, mapping, None, SHARP, seed=0)[0]
        covered = alone != alone[0, 0]
        assert covered.sum() > 200
        np.testing.assert_array_equal(both[covered & (alone == alone[180, 320])], alone[180, 320])


def test_geometry_behind_the_camera_or_out_of_view_draws_nothing() -> None:
    empty = render_frames(CAMERA, {}, np.full((1, 0, 3), np.nan), SHARP, seed=0)[0]
    behind = instrument([0.0, 0.0, -0.05], [1.0, 0.0, 0.0], [-1.0, 0.0, -1.0], 0.3)
    outside = instrument([0.4, 0.0, 0.05], [1.0, 0.0, 0.0], [1.0, 0.0, 0.1], 0.3)  # far right, pointing away
    for points in (behind, outside):
        np.testing.assert_array_equal(render_frames(CAMERA, {"psm1": points}, None, SHARP, seed=0)[0], empty)


def test_shaft_crossing_the_near_plane_is_clipped_not_dropped() -> None:
    # the wrist is in view at 60 mm while the shaft comes towards the lens and passes behind it
    centre = np.append(VIEW.undistort_points(np.array([[320.0, 180.0]]), normalized=True)[0], 1.0)
    points = instrument(0.06 * centre, [0.3, 0.1, 1.0], [0.3, 0.2, -1.0], 0.5)
    frame = render_frames(CAMERA, {"psm1": points}, None, SHARP, seed=0)[0]
    dark = frame < 0.5 * frame[0, 0]  # the dark shaft (albedo <= 0.28 against the flat 0.45)
    assert dark.sum() > 5000
    assert frame[180, 320] != frame[0, 0]


def test_occluder_hides_the_instrument_inside_its_disc() -> None:
    points, _ = random_instruments(3, seed=4)
    pivot_full = CAMERA.project(points.jaw_pivot)
    discs = np.concatenate([pivot_full, np.full((3, 1), 120.0)], axis=1)[:, None, :]
    style = RenderStyle(noise=0.0, blur_px=0.0)
    with_instrument = render_frames(CAMERA, {"psm1": points}, discs, style, seed=0)
    without = render_frames(CAMERA, {}, discs, style, seed=0)
    plain = render_frames(CAMERA, {"psm1": points}, None, style, seed=0)
    rows, cols = np.mgrid[0:360, 0:640]
    for i, (u, v, r) in enumerate(discs[:, 0]):
        cu, cv, rr = (u + 0.5) / 3 - 0.5, (v + 0.5) / 3 - 0.5, r / 3
        inside = (cols - cu) ** 2 + (rows - cv) ** 2 < (rr - 1.0) ** 2
        np.testing.assert_array_equal(with_instrument[i][inside], without[i][inside])
        assert np.any(plain[i][inside] != without[i][inside])  # the instrument was there to hide


def test_blood_darkens_and_specularity_saturates_the_tissue() -> None:
    none = np.full((1, 0, 3), np.nan)
    base = render_frames(CAMERA, {}, none, RenderStyle(noise=0.0), seed=0)[0].astype(float)
    blood = render_frames(CAMERA, {}, none, RenderStyle(noise=0.0, blood=True), seed=0)[0].astype(float)
    glints = render_frames(CAMERA, {}, none, RenderStyle(noise=0.0, specular=True), seed=0)[0]
    # pools cover ~12 % of the view at up to 72 % darkening
    assert np.mean(blood < 0.6 * base) > 0.03
    assert np.mean(base > 235) < 1e-4 and np.sum(glints > 235) > 20


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"image_size": (0, 10)}, "render.image_size"),
        ({"noise": -1.0}, "render.noise"),
        ({"vignetting": 2.0}, "render.vignetting"),
        ({"texture_seed": 1.5}, "render.texture_seed"),
        ({"texture_seed": -1}, "render.texture_seed: -1, expected an integer >= 0"),
        ({"specular": "no"}, "render.specular: 'no' is not true or false"),
        ({"tissue": "off"}, "render.tissue: 'off' is not true or false"),
        ({"blood": 0}, "render.blood: 0 is not true or false"),
    ],
)
def test_bad_style_is_rejected(kwargs: dict, message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        RenderStyle(**kwargs)


def test_bad_inputs_are_rejected() -> None:
    points, _ = random_instruments(3, seed=1)
    with pytest.raises(ValidationError, match="InstrumentPoints.jaw_tips"):
        InstrumentPoints(points.shaft, points.wrist, points.jaw_pivot, points.jaw_tips[:, 0])
    with pytest.raises(ValidationError, match="InstrumentPoints: the arrays disagree on the number of frames"):
        InstrumentPoints(points.shaft, points.wrist[:2], points.jaw_pivot, points.jaw_tips)
    with pytest.raises(ValidationError, match="disagree on the number of frames"):
        render_frames(CAMERA, {"psm1": points}, np.full((4, 1, 3), np.nan), RenderStyle(), seed=0)
    with pytest.raises(ValidationError, match="occluders"):
        render_frames(CAMERA, {"psm1": points}, np.zeros((3, 2)), RenderStyle(), seed=0)
    with pytest.raises(ValidationError, match="number of frames"):
        render_frames(CAMERA, {}, None, RenderStyle(), seed=0)
    with pytest.raises(ValidationError, match="seed"):
        render_frames(CAMERA, {"psm1": points}, None, RenderStyle(), seed=-1)
    with pytest.raises(ValidationError, match="not InstrumentPoints"):
        render_frames(CAMERA, {"psm1": points.wrist}, None, RenderStyle(), seed=0)
    with pytest.raises(ValidationError, match="render_frames: instruments is a list, expected a mapping"):
        render_frames(CAMERA, [points], None, RenderStyle(), seed=0)
    for radius in ("0.004", True):
        with pytest.raises(ValidationError, match=f"InstrumentPoints.shaft_radius_m: {radius!r}, expected a number"):
            InstrumentPoints(points.shaft, points.wrist, points.jaw_pivot, points.jaw_tips, radius)


@pytest.mark.parametrize(
    "disc",
    [(320.0, 180.0, -50.0), (320.0, 180.0, np.inf), (320.0, 180.0, 1e9), (np.nan, 180.0, 60.0), (np.inf, 180.0, 60.0)],
)
def test_bad_occluders_are_rejected(disc: tuple[float, float, float]) -> None:
    occluders = np.full((2, 2, 3), np.nan)
    occluders[1, 1] = disc
    with pytest.raises(ValidationError, match=r"occluders\[1, 1\]: .*radius in \[0, 10000\]"):
        render_frames(CAMERA, {}, occluders, RenderStyle(), seed=0)


def test_empty_zero_and_largest_occluders_are_drawn() -> None:
    occluders = np.array([[[np.nan] * 3, [960.0, 540.0, 0.0]], [[np.nan] * 3, [960.0, 540.0, 1e4]]])
    style = RenderStyle(image_size=(64, 36), noise=0.0)
    frames = render_frames(CAMERA, {}, occluders, style, seed=0)
    background = render_frames(CAMERA, {}, np.full((1, 0, 3), np.nan), style, seed=0)[0]
    np.testing.assert_array_equal(frames[0], background)  # no disc: the bare background
    assert np.mean(frames[1] != background) > 0.9  # the scenarios' largest disc covers the view
