"""Grayscale endoscope frames of the instruments over procedural tissue, drawn from the true 3D geometry.

Every drawn edge is the projection, through the camera's own distortion model, of a 3D point on the
instrument (:meth:`Camera.project`), so a keypoint projected from the geometry lands on the drawn part:
the jaws are tapered quads whose blunt distal edges are centred on the projected jaw tips, the shaft
and wrist are the projected silhouettes of cylinders. Frames are not photoreal; they are consistent with the geometry.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from ..camera import Camera
from ..errors import ValidationError
from . import checks

logger = logging.getLogger(__name__)

NEAR_M = 0.004
"""Geometry nearer than this to the camera (z, m) is clipped away."""

_SHIFT = 4  # sub-pixel bits of the OpenCV drawing calls (1/16 px)
_SCALE = float(1 << _SHIFT)
_SHAFT_SAMPLES = 10
_SHADE_WIDTHS = (1.0, 0.8, 0.58, 0.36, 0.16)  # cylinder shading bands, as fractions of the radius
_SHADE_TONES = (0.13, 0.17, 0.21, 0.25, 0.28)  # their albedo (a dark shaft lit from the camera)
_SPECULAR_TONE = 0.78  # the innermost band when highlights are on
_WRIST_RADIUS = 0.75  # wrist (clevis) radius as a fraction of the shaft radius
_JAW_HALF_WIDTH = (0.38, 0.1)  # jaw half-width at the pivot and at the (blunt) tip, fractions of the shaft radius
_WRIST_TONE = 0.62  # albedo of the metal clevis
_JAW_TONE = 0.85  # albedo of the metal jaws
_FLAT_LEVEL = 0.45  # the flat background's grey when style.tissue is False
_OCCLUDER_SHADOW = 0.45  # darkening of the shadow ring around an occluding tissue flap
_NOISE_BANK = 4  # noise fields drawn per call
_NOISE_PAD = 32  # each frame takes a window offset by up to this many px
_LIGHT_REFERENCE_M = 0.10  # instrument range at which the endoscope light gives the nominal brightness
_LIGHT_RANGE = (0.7, 1.3)  # the auto-exposed brightness factor stays in this range
# Largest occluder radius, full-resolution px: the scenarios' own cap (occluders.radius_px), 4.5 diagonals of a
# 1920x1080 view. A larger disc cannot be meant, and its shadow ring's blur (sigma 4 % of the drawn radius) takes
# seconds a frame at 1e4 drawn px, a minute at 1e5, and fails to allocate at 1e9.
_MAX_OCCLUDER_RADIUS_PX = 1e4


@dataclass(frozen=True, eq=False)
class InstrumentPoints:
    """The true points of one instrument per frame, in the camera (OpenCV optical) frame, metres.

    Parameters
    ----------
    shaft : (N, 3)
        A point on the shaft well behind the wrist (e.g. 80 mm back, or the RCM); only its direction
        from the wrist is used, the shaft is drawn :attr:`RenderStyle.shaft_length_m` long.
    wrist : (N, 3)
        The shaft's end, on the wrist-pitch axis.
    jaw_pivot : (N, 3)
        The jaw pivot (the PSM's ``measured_cp``).
    jaw_tips : (N, 2, 3)
        The two jaw tips (equal when the jaws are closed).
    shaft_radius_m : float
        Shaft radius, m (the Large Needle Driver's 8.4 mm shaft by default).
    """

    shaft: NDArray[np.float64]
    wrist: NDArray[np.float64]
    jaw_pivot: NDArray[np.float64]
    jaw_tips: NDArray[np.float64]
    shaft_radius_m: float = 0.0042

    def __post_init__(self) -> None:
        arrays = {name: np.array(getattr(self, name), dtype=np.float64) for name in ("shaft", "wrist", "jaw_pivot")}
        arrays["jaw_tips"] = np.array(self.jaw_tips, dtype=np.float64)
        for name, array in arrays.items():
            trailing = (2, 3) if name == "jaw_tips" else (3,)
            if array.ndim != len(trailing) + 1 or array.shape[1:] != trailing:
                raise ValidationError(
                    f"InstrumentPoints.{name}: shape {array.shape}, expected (N, {', '.join(map(str, trailing))}) "
                    "(metres, camera frame)"
                )
            if np.isinf(array).any():
                raise ValidationError(f"InstrumentPoints.{name}: contains inf; use NaN for a frame without geometry")
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        counts = {name: array.shape[0] for name, array in arrays.items()}
        if len(set(counts.values())) != 1:
            raise ValidationError(f"InstrumentPoints: the arrays disagree on the number of frames: {counts}")
        radius = self.shaft_radius_m
        if (
            isinstance(radius, bool)
            or not isinstance(radius, int | float | np.integer | np.floating)
            or not (np.isfinite(radius) and radius > 0)
        ):
            raise ValidationError(f"InstrumentPoints.shaft_radius_m: {radius!r}, expected a number > 0 m")

    @property
    def n_frames(self) -> int:
        return int(self.wrist.shape[0])


@dataclass(frozen=True)
class RenderStyle:
    """How frames look.

    Parameters
    ----------
    image_size : (int, int)
        Output size (width, height), px; the paper's working size by default.
    specular : bool
        Specular highlights on wet tissue and along the instrument shafts.
    blood : bool
        Blood-like dark regions on the tissue.
    tissue : bool
        Draw the procedural tissue background; False gives a flat grey one (tests, detector debugging).
    texture_seed : int
        Seed of the tissue texture (and of the blood and highlight layout); the same seed gives the same scene.
    noise : float
        Sensor noise standard deviation, grey levels.
    blur_px : float
        Gaussian defocus blur sigma at ``image_size``, px (0 = sharp).
    vignetting : float
        Light fall-off towards the image corners: brightness ``1 - vignetting * r^2``, r = 1 at the corners.
    shaft_length_m : float
        Length of shaft drawn from the wrist backwards (it leaves the view long before its end in practice).
    """

    image_size: tuple[int, int] = (640, 360)
    specular: bool = False
    blood: bool = False
    tissue: bool = True
    texture_seed: int = 0
    noise: float = 2.5
    blur_px: float = 0.7
    vignetting: float = 0.45
    shaft_length_m: float = 0.25

    def __post_init__(self) -> None:
        size = self.image_size
        if not (
            isinstance(size, tuple | list)
            and len(size) == 2
            and all(isinstance(v, int | np.integer) and not isinstance(v, bool) and v >= 16 for v in size)
        ):
            raise ValidationError(f"render.image_size: {size!r}, expected (width, height), integers >= 16 px")
        object.__setattr__(self, "image_size", (int(size[0]), int(size[1])))
        for name, high in (("noise", 64.0), ("blur_px", 20.0), ("vignetting", 1.0), ("shaft_length_m", 2.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not (0 <= value <= high):
                raise ValidationError(f"render.{name}: {value!r}, expected a number in [0, {high}]")
        if self.shaft_length_m <= 0:
            raise ValidationError("render.shaft_length_m: must be > 0 m")
        for name in ("specular", "blood", "tissue"):
            checks.boolean(f"render.{name}", getattr(self, name))
        seed = self.texture_seed
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValidationError(f"render.texture_seed: {seed!r}, expected an integer >= 0")


# --------------------------------------------------------------------------- public entry point


def render_frames(
    camera: Camera,
    instruments: Mapping[str, InstrumentPoints],
    occluders: NDArray | None,
    style: RenderStyle,
    seed: int,
    progress: bool = False,
) -> NDArray[np.uint8]:
    """Render grayscale frames ``(N, H, W)`` uint8 of the instruments over tissue.

    Parameters
    ----------
    camera : Camera
        The full-resolution camera the geometry refers to (e.g. 1920x1080 with distortion); frames
        are drawn at ``style.image_size`` with ``camera.resized(style.image_size)``.
    instruments : mapping of str to InstrumentPoints
        The instruments' true points in the camera frame, all with the same N frames.
    occluders : (N, M, 3) array or None
        Per-frame tissue discs ``(u, v, radius)`` in FULL-resolution pixels, finite, radius in [0, 1e4],
        all-NaN rows for none, drawn as tissue-like blobs over the instruments (each blob covers its disc).
    style : RenderStyle
        Size, texture, highlights, blood, noise.
    seed : int
        Seed of the per-frame randomness (sensor noise); the same inputs and seed give the same bytes.
    progress : bool
        Show a tqdm progress bar on stderr.

    Notes
    -----
    Per frame: the tissue background (fixed per ``style.texture_seed``), then the instruments from the
    farthest to the nearest (by wrist depth), each as a shaded shaft silhouette (the cylinder's
    outline points ``P +- r e`` with ``e`` perpendicular to the shaft and the viewing ray, projected),
    the wrist, and two tapered jaws whose distal edges are centred on the projected jaw tips; then the
    occluders, the defocus blur and sensor noise. Geometry with ``z < NEAR_M`` is clipped; points beyond the radius
    where the distortion polynomial stops being monotonic (outside the view) are dropped.
    """
    if not isinstance(camera, Camera):
        raise ValidationError("render_frames: camera must be a handeye_opt.Camera")
    if not isinstance(style, RenderStyle):
        raise ValidationError("render_frames: style must be a RenderStyle")
    if not isinstance(instruments, Mapping):
        raise ValidationError(
            f"render_frames: instruments is a {type(instruments).__name__}, expected a mapping of name to "
            "InstrumentPoints, e.g. {'psm1': points}"
        )
    for name, points in instruments.items():
        if not isinstance(points, InstrumentPoints):
            raise ValidationError(
                f"render_frames: instrument {name!r} is {type(points).__name__}, not InstrumentPoints"
            )
    counts = {name: points.n_frames for name, points in instruments.items()}
    if occluders is not None:
        occluders = np.asarray(occluders, dtype=np.float64)
        if occluders.ndim != 3 or occluders.shape[2] != 3:
            raise ValidationError(f"occluders: shape {occluders.shape}, expected (N, M, 3) discs (u, v, radius) px")
        radii = occluders[..., 2]
        disc = np.isfinite(occluders).all(axis=2) & (radii >= 0) & (radii <= _MAX_OCCLUDER_RADIUS_PX)
        bad = np.argwhere(~(disc | np.isnan(occluders).all(axis=2)))
        if bad.size:
            i, m = bad[0]
            raise ValidationError(
                f"occluders[{i}, {m}]: {occluders[i, m].tolist()}, expected a disc (u, v, radius) px, finite, "
                f"radius in [0, {_MAX_OCCLUDER_RADIUS_PX:g}], or an all-NaN row for none"
            )
        counts["occluders"] = occluders.shape[0]
    if not counts:
        raise ValidationError("render_frames: nothing gives the number of frames (no instruments, no occluders)")
    if len(set(counts.values())) != 1:
        raise ValidationError(f"render_frames: inputs disagree on the number of frames: {counts}")
    n_frames = next(iter(counts.values()))
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValidationError(f"render_frames: seed {seed!r}, expected an integer >= 0")

    logger.debug("rendering %d frames at %dx%d of %s", n_frames, *style.image_size, ", ".join(instruments) or "tissue")
    view = camera.resized(style.image_size)
    scene = _Scene.build(view, style, occluders is not None)
    sx, sy = style.image_size[0] / camera.width, style.image_size[1] / camera.height
    shapes = {
        name: _project_instrument(view, points, style, scene.radius_limit) for name, points in instruments.items()
    }
    rng = np.random.default_rng(seed)
    noise_pick = rng.integers(0, [_NOISE_BANK, 2 * _NOISE_PAD + 1, 2 * _NOISE_PAD + 1], size=(n_frames, 3))
    noise_bank = scene.noise_bank(style.noise, rng)
    w, h = style.image_size
    frames = np.empty((n_frames, h, w), dtype=np.uint8)
    for i in tqdm(range(n_frames), disable=not progress, desc="render", unit="frame"):
        image = scene.background.copy()
        order = sorted(shapes, key=lambda name: -shapes[name].depth[i] if np.isfinite(shapes[name].depth[i]) else 0.0)
        for name in order:
            shapes[name].draw(image, i, scene)
        if occluders is not None:
            _draw_occluders(image, occluders[i], sx, sy, scene)
        if style.blur_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), style.blur_px)
        if noise_bank is not None:
            b, dy, dx = noise_pick[i]
            noisy = image.astype(np.int16) + noise_bank[b, dy : dy + h, dx : dx + w]
            image = np.clip(noisy, 0, 255).astype(np.uint8)
        frames[i] = image
    return frames


# --------------------------------------------------------------------------- the scene (per call)


@dataclass(frozen=True, eq=False)
class _Scene:
    """What every frame of one call shares: background, occluder texture (if any), clipping radius."""

    camera: Camera
    background: NDArray[np.uint8]
    occluder_texture: NDArray[np.float32] | None
    radius_limit: float
    specular: bool

    @staticmethod
    def build(camera: Camera, style: RenderStyle, occluders: bool) -> _Scene:
        w, h = camera.image_size
        rng = np.random.default_rng(np.random.SeedSequence([int(style.texture_seed), 0x7155E]))
        scale = w / 640.0
        vignetting = vignetting_mask((w, h), style.vignetting)
        tissue = _tissue_texture(rng, (w, h), scale) if style.tissue else np.full((h, w), _FLAT_LEVEL, np.float32)
        if style.blood:
            tissue = _add_blood(tissue, rng, scale)
        if style.specular:
            tissue = _add_tissue_highlights(tissue, rng, scale)
        background = np.clip(np.rint(255.0 * tissue * vignetting), 0, 255).astype(np.uint8)
        occluder_texture = None
        if occluders:  # a nearer tissue flap: its own texture, a little brighter (nearer the light)
            occluder_texture = 255.0 * np.clip(1.2 * _tissue_texture(rng, (w, h), scale) + 0.05, 0, 1) * vignetting
        return _Scene(camera, background, occluder_texture, _radius_limit(camera), style.specular)

    def noise_bank(self, sigma: float, rng: np.random.Generator) -> NDArray[np.int16] | None:
        """A few padded fields of rounded Gaussian noise; frames add a randomly offset window of one."""
        if sigma <= 0:
            return None
        w, h = self.camera.image_size
        shape = (_NOISE_BANK, h + 2 * _NOISE_PAD, w + 2 * _NOISE_PAD)
        return np.rint(rng.normal(0.0, sigma, size=shape)).astype(np.int16)


@functools.lru_cache(maxsize=8)
def vignetting_mask(image_size: tuple[int, int], strength: float) -> NDArray[np.float32]:
    """Brightness factor ``(H, W)`` of the endoscope's light fall-off: ``1 - strength * r^2`` with
    ``r = 1`` at the image corners (read-only, cached)."""
    w, h = image_size
    u = (np.arange(w) - (w - 1) / 2) / ((w - 1) / 2)
    v = (np.arange(h) - (h - 1) / 2) / ((h - 1) / 2)
    r2 = (u[None, :] ** 2 + v[:, None] ** 2) / 2.0
    mask = (1.0 - strength * r2).astype(np.float32)
    mask.setflags(write=False)
    return mask


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], sigma_px: float) -> NDArray[np.float32]:
    """White noise low-passed by a Gaussian of ``sigma_px``, normalised to zero mean and unit deviation.

    Wide filters run on a grid coarsened by up to ``sigma / 3`` and are resized back (bicubic), which
    keeps the cost independent of the scale.
    """
    h, w = shape
    factor = max(1, int(sigma_px // 3))
    coarse = (max(h // factor, 2), max(w // factor, 2))
    field = cv2.GaussianBlur(rng.standard_normal(coarse).astype(np.float32), (0, 0), max(sigma_px / factor, 0.3))
    if factor > 1:
        field = cv2.resize(field, (w, h), interpolation=cv2.INTER_CUBIC)
    return (field - field.mean()) / max(float(field.std()), 1e-6)


def _tissue_texture(rng: np.random.Generator, image_size: tuple[int, int], scale: float) -> NDArray[np.float32]:
    """Smooth multi-scale tissue albedo ``(H, W)`` in [0, 1] with a few dark vessels."""
    w, h = image_size
    octaves = ((45.0, 1.0), (16.0, 0.55), (5.0, 0.3), (1.5, 0.12))
    field = sum(weight * _smooth_noise(rng, (h, w), sigma * scale) for sigma, weight in octaves)
    field = field / float(np.sqrt(sum(weight**2 for _, weight in octaves)))
    tissue = 0.45 + 0.1 * field
    vessels = np.zeros((h, w), dtype=np.float32)
    for _ in range(int(rng.integers(3, 7))):
        start = rng.uniform([0, 0], [w, h])
        heading = rng.uniform(0, 2 * np.pi)
        steps = np.cumsum(rng.normal(0.0, 0.25, size=40)) + heading
        path = start + np.cumsum(np.stack([np.cos(steps), np.sin(steps)], axis=1) * 12.0 * scale, axis=0)
        points = np.rint(path * _SCALE).astype(np.int32).reshape(-1, 1, 2)
        thickness = max(1, int(round(rng.uniform(1.0, 3.0) * scale)))
        cv2.polylines(vessels, [points], False, 1.0, thickness, cv2.LINE_AA, _SHIFT)
    vessels = cv2.GaussianBlur(vessels, (0, 0), 1.2 * scale)
    return np.clip(tissue - 0.12 * vessels, 0.0, 1.0).astype(np.float32)


def _add_blood(tissue: NDArray[np.float32], rng: np.random.Generator, scale: float) -> NDArray[np.float32]:
    """Darken the top ~12 % of a low-frequency field into soft-edged blood pools."""
    field = _smooth_noise(rng, tissue.shape, 38.0 * scale)
    level = np.quantile(field, 0.88)
    pool = np.clip((field - level) / 0.25, 0.0, 1.0)
    pool = cv2.GaussianBlur(pool, (0, 0), 2.0 * scale)
    return (tissue * (1.0 - 0.72 * pool)).astype(np.float32)


def _add_tissue_highlights(tissue: NDArray[np.float32], rng: np.random.Generator, scale: float) -> NDArray[np.float32]:
    """Small saturated glints of wet tissue (where its surface faces the light at the camera)."""
    h, w = tissue.shape
    glints = np.zeros((h, w), dtype=np.float32)
    for _ in range(int(rng.integers(18, 32))):
        centre = np.rint(rng.uniform([0, 0], [w, h]) * _SCALE).astype(np.int32)
        axes = np.rint(rng.uniform([1.5, 0.8], [6.0, 2.5]) * scale * _SCALE).astype(np.int32)
        angle = float(rng.uniform(0, 180))
        cv2.ellipse(glints, tuple(centre), tuple(axes), angle, 0, 360, 1.0, -1, cv2.LINE_AA, _SHIFT)
    glints = cv2.GaussianBlur(glints, (0, 0), 0.8 * scale)
    return np.clip(tissue + 1.0 * glints, 0.0, 1.0).astype(np.float32)


def _radius_limit(camera: Camera) -> float:
    """Largest normalised radius ``|(x, y)| / z`` below which the radial distortion stays monotonic."""
    dist = np.zeros(8)
    dist[: min(camera.dist.size, 8)] = camera.dist[:8]
    k1, k2, _, _, k3, k4, k5, k6 = dist
    r = np.linspace(0.0, 4.0, 4001)[1:]
    r2 = r * r
    distorted = r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    falling = np.flatnonzero(np.diff(distorted) <= 0)
    return float(r[falling[0]] * 0.98) if falling.size else float(r[-1])


# --------------------------------------------------------------------------- instruments


@dataclass(frozen=True, eq=False)
class _InstrumentShape:
    """One instrument's projected outlines for all frames, in 1/16 px fixed point."""

    shaft_bands: NDArray[np.float64]  # (N, bands, S, 2 sides, 2) px, NaN where clipped
    wrist: NDArray[np.float64]  # (N, 4, 2) px quad
    jaws: NDArray[np.float64]  # (N, 2 jaws, 4, 2) px quads (pivot side, tip side, tip side, pivot side)
    depth: NDArray[np.float64]  # (N,) wrist depth, m
    brightness: NDArray[np.float64]  # (N,) light factor (range fall-off x vignetting)

    def draw(self, image: NDArray[np.uint8], i: int, scene: _Scene) -> None:
        light = self.brightness[i]
        if not np.isfinite(light):
            return
        tones = _SHADE_TONES[:-1] + ((_SPECULAR_TONE,) if scene.specular else _SHADE_TONES[-1:])
        for band, tone in enumerate(tones):
            outline = self.shaft_bands[i, band]
            valid = np.isfinite(outline).all(axis=(1, 2))
            run = _first_run(valid)
            if run.size >= 2:
                polygon = np.concatenate([outline[run, 0], outline[run[::-1], 1]])
                _fill(image, polygon, _grey(tone * light))
        if np.isfinite(self.wrist[i]).all():
            _fill(image, self.wrist[i], _grey(_WRIST_TONE * light))
        for jaw in self.jaws[i]:
            if np.isfinite(jaw).all():
                _fill(image, jaw, _grey(_JAW_TONE * light))


def _grey(level: float) -> int:
    return int(np.clip(round(255.0 * level), 0, 255))


def _fill(image: NDArray[np.uint8], polygon: NDArray[np.float64], value: int) -> None:
    points = np.rint(np.clip(polygon, -1e5, 1e5) * _SCALE).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(image, [points], value, cv2.LINE_AA, _SHIFT)


def _first_run(valid: NDArray[np.bool_]) -> NDArray[np.intp]:
    """Indices of the first run of consecutive True values."""
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        return idx
    breaks = np.flatnonzero(np.diff(idx) > 1)
    return idx[: breaks[0] + 1] if breaks.size else idx


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / norm


def _project(camera: Camera, points: NDArray[np.float64], radius_limit: float) -> NDArray[np.float64]:
    """Project ``(..., 3)`` camera-frame points to px ``(..., 2)``; NaN if nearer than NEAR_M or beyond the limit."""
    flat = points.reshape(-1, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        radius = np.linalg.norm(flat[:, :2], axis=1) / flat[:, 2]
        ok = (flat[:, 2] >= NEAR_M * 0.999) & (radius <= radius_limit)
    pixels = camera.project(np.where(ok[:, None], flat, np.nan))
    return pixels.reshape(points.shape[:-1] + (2,))


def _project_instrument(
    camera: Camera, points: InstrumentPoints, style: RenderStyle, radius_limit: float
) -> _InstrumentShape:
    """Build the outlines of one instrument for every frame (vectorised over frames)."""
    radius = points.shaft_radius_m
    wrist, pivot, tips = points.wrist, points.jaw_pivot, points.jaw_tips
    axis = _unit(points.shaft - wrist)  # from the wrist back along the shaft
    # the part of the drawn shaft in front of the near plane: z(l) = z_w + l a_z > NEAR_M for l in [lo, hi]
    length = style.shaft_length_m
    z_w, a_z = wrist[:, 2], axis[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        l_cross = (NEAR_M - z_w) / a_z
    lo = np.where((z_w < NEAR_M) & (a_z > 0), l_cross, 0.0)
    hi = np.where((a_z < 0) & (l_cross < length), l_cross, length)
    hi = np.where(hi > lo, hi, np.nan)
    fractions = np.linspace(0.0, 1.0, _SHAFT_SAMPLES)
    along = lo[:, None] + (hi - lo)[:, None] * fractions[None, :]
    centres = wrist[:, None, :] + along[..., None] * axis[:, None, :]  # (N, S, 3)
    side = _unit(np.cross(axis[:, None, :], centres))  # perpendicular to the shaft and the viewing ray
    bands = np.stack(
        [np.stack([centres + k * radius * side, centres - k * radius * side], axis=2) for k in _SHADE_WIDTHS],
        axis=1,
    )  # (N, bands, S, 2, 3)
    shaft_px = _project(camera, bands, radius_limit)

    wrist_axis = _unit(pivot - wrist)
    wrist_side = _unit(np.cross(wrist_axis, wrist)) * (_WRIST_RADIUS * radius)
    wrist_quad = np.stack([wrist + wrist_side, pivot + wrist_side, pivot - wrist_side, wrist - wrist_side], axis=1)
    wrist_px = _project(camera, wrist_quad, radius_limit)

    jaw_axis = _unit(tips - pivot[:, None, :])  # (N, 2, 3)
    jaw_side = _unit(np.cross(jaw_axis, pivot[:, None, :])) * radius
    base = pivot[:, None, :]
    wide, narrow = _JAW_HALF_WIDTH
    jaws = np.stack(
        [base + wide * jaw_side, tips + narrow * jaw_side, tips - narrow * jaw_side, base - wide * jaw_side], 2
    )
    jaws_px = _project(camera, jaws, radius_limit)

    with np.errstate(invalid="ignore", divide="ignore"):
        range_m = np.linalg.norm(pivot, axis=1)
        light = np.clip(_LIGHT_REFERENCE_M / range_m, *_LIGHT_RANGE)
    centre_px = camera.project(np.where((pivot[:, 2] > NEAR_M)[:, None], pivot, np.nan))
    w, h = camera.image_size
    col = np.clip(np.nan_to_num(centre_px[:, 0], nan=w / 2), 0, w - 1).astype(int)
    row = np.clip(np.nan_to_num(centre_px[:, 1], nan=h / 2), 0, h - 1).astype(int)
    vignetting = vignetting_mask((w, h), style.vignetting)[row, col]
    return _InstrumentShape(shaft_px, wrist_px, jaws_px, wrist[:, 2].copy(), light * vignetting)


# --------------------------------------------------------------------------- occluders


def _draw_occluders(image: NDArray[np.uint8], discs: NDArray[np.float64], sx: float, sy: float, scene: _Scene) -> None:
    """Composite tissue-textured blobs covering the discs ``(M, 3)`` (full-resolution px) onto ``image``."""
    h, w = image.shape
    for u, v, r in discs:
        if np.isnan(r) or r == 0:  # an empty (all-NaN) row or a zero disc; render_frames checked the rest
            continue
        cu, cv_, radius = (u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5, r * 0.5 * (sx + sy)
        outline = _blob_outline(cu, cv_, radius, seed=(int(u * 7919) ^ int(v * 104729)) & 0xFFFF)
        # the flap casts a soft shadow ring (the light is beside the lens) a few pixels wide
        rim = max(2.0, 0.08 * radius)
        shadow = (outline - [cu, cv_]) * (1.0 + rim / radius) + [cu, cv_]
        x0, y0 = (max(int(np.floor(shadow[:, k].min())) - 2, 0) for k in (0, 1))
        x1, y1 = min(int(np.ceil(shadow[:, 0].max())) + 3, w), min(int(np.ceil(shadow[:, 1].max())) + 3, h)
        if x1 <= x0 or y1 <= y0:
            continue
        corner = np.array([x0, y0])
        shadow_mask = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
        _fill(shadow_mask, shadow - corner, 255)
        shadow_alpha = cv2.GaussianBlur(shadow_mask, (0, 0), 0.5 * rim).astype(np.float32) / 255.0
        mask = np.zeros_like(shadow_mask)
        _fill(mask, outline - corner, 255)
        alpha = mask.astype(np.float32) / 255.0
        roi = image[y0:y1, x0:x1].astype(np.float32) * (1.0 - _OCCLUDER_SHADOW * shadow_alpha)
        blended = roi + alpha * (scene.occluder_texture[y0:y1, x0:x1] - roi)
        image[y0:y1, x0:x1] = np.clip(np.rint(blended), 0, 255).astype(np.uint8)


def _blob_outline(u: float, v: float, radius: float, seed: int) -> NDArray[np.float64]:
    """An irregular closed outline ``(36, 2)`` px whose radius stays in ``[1, 1.25] x radius`` (covers the disc)."""
    rng = np.random.default_rng(seed)
    angle = np.linspace(0.0, 2 * np.pi, 36, endpoint=False)
    wobble = sum(rng.uniform(0, 1) * np.sin(k * angle + rng.uniform(0, 2 * np.pi)) for k in (2, 3, 5))
    span = max(float(np.ptp(wobble)), 1e-9)
    scale = 1.0 + 0.25 * (wobble - wobble.min()) / span
    return np.stack([u + radius * scale * np.cos(angle), v + radius * scale * np.sin(angle)], axis=1)
