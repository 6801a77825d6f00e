"""Benchmark: frames per second of the instrument renderer and views per second of the calibration session.

Renderer: ``render_frames`` on the instruments of simulated ``glove-suturing`` and ``prostatectomy``
scenes (the simulator's geometry; occluders, blood and highlights as each preset sets them) at
640x360 and, for reference, every tenth frame (at least 50) of the same prostatectomy scene at
1920x1080. The overall rate includes the per-call set-up (tissue texture, noise bank); the per-frame
rate removes it, ``(n - 1) / (t(n frames) - t(1 frame))``, each time the best of three. Calibration:
``simulate_calibration`` for ``rcm`` and ``free`` motion, each in a fresh process: cold (its first
call: pixel-ray undistortion for the camera, chain construction) and warm. One OpenCV thread
(``cv2.setNumThreads(1)``) unless ``--threads`` says otherwise.

Run: ``python benchmarks/bench_render.py [--frames 2000] [--views 40] [--threads 1]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from functools import partial

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_opt.sim.calibration import CalibrationConfig, simulate_calibration
from handeye_opt.sim.render import InstrumentPoints, render_frames
from handeye_opt.sim.scenario import load_preset
from handeye_opt.sim.simulate import simulate_scene


def best_of(repeats: int, run: Callable[[], object]) -> float:
    """The shortest wall time of ``repeats`` calls, s."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def frames_of(instruments: dict[str, InstrumentPoints], frames: NDArray[np.intp]) -> dict[str, InstrumentPoints]:
    """The instruments' points at the given frames."""
    return {
        psm: InstrumentPoints(p.shaft[frames], p.wrist[frames], p.jaw_pivot[frames], p.jaw_tips[frames])
        for psm, p in instruments.items()
    }


def bench_renderer(preset: str, n_frames: int, sizes: dict[tuple[int, int], int]) -> None:
    """Render a simulated ``n_frames`` scene at each ``{image_size: n}``, n frames evenly spaced over it."""
    scenario = dataclasses.replace(load_preset(preset), frames=n_frames)
    scene = simulate_scene(scenario, seed=0)
    scene_instruments = {
        psm: InstrumentPoints(truth.rcm, truth.wrist, truth.jaw_pivot, truth.jaw_tips)
        for psm, truth in scene.instruments.items()
    }
    for image_size, n in sizes.items():
        frames = np.arange(n) * (n_frames // n)
        style = dataclasses.replace(scenario.render, image_size=image_size)
        instruments, first = frames_of(scene_instruments, frames), frames_of(scene_instruments, frames[:1])
        occluders = scene.occluders[frames] if scene.occluders.shape[1] else None
        first_occluders = None if occluders is None else occluders[:1]
        one_s = best_of(3, partial(render_frames, scene.camera, first, first_occluders, style, 1))
        total_s = best_of(3, partial(render_frames, scene.camera, instruments, occluders, style, 1))
        per_frame_s = (total_s - one_s) / (n - 1)
        n_discs = 0 if occluders is None else int((occluders[..., 2] > 0).sum())
        print(
            f"render {preset:15s} {image_size[0]}x{image_size[1]}: {n / total_s:7.1f} frames/s overall, "
            f"{1 / per_frame_s:7.1f} frames/s without the {one_s * 1e3:.0f} ms set-up "
            f"(specular={style.specular}, blood={style.blood}, occluder discs={n_discs} in {n} frames)"
        )


def bench_calibration(motion: str, n_views: int) -> list[str]:
    """The cold and the warm call's line; cold only if this is the process's first calibration session."""
    config = CalibrationConfig(motion=motion, n_views=n_views)
    lines = []
    for label in ("cold", "warm"):
        start = time.perf_counter()
        rec = simulate_calibration(config, seed=0, images=False)
        elapsed = time.perf_counter() - start
        report = rec.meta["calibration"]
        rotation, translation = report["target_rotation_error_deg_rms"], report["target_translation_error_mm_rms"]
        lines.append(
            f"calibration {motion:4s} {label}: {n_views / elapsed:6.1f} views/s ({elapsed:.2f} s for {n_views} views), "
            f"board in {report['detected_views']}/{n_views} views, target error "
            f"{rotation:.3f} deg / {translation:.3f} mm RMS"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000, help="frames per renderer run")
    parser.add_argument("--views", type=int, default=40, help="views per calibration session")
    parser.add_argument("--threads", type=int, default=1, help="OpenCV threads")
    args = parser.parse_args()
    cv2.setNumThreads(args.threads)
    bench_renderer("glove-suturing", args.frames, {(640, 360): args.frames})
    hd_frames = min(max(args.frames // 10, 50), args.frames)
    bench_renderer("prostatectomy", args.frames, {(640, 360): args.frames, (1920, 1080): hd_frames})
    for motion in ("rcm", "free"):  # each in a fresh process, so that its first call is cold
        spawn = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(1, mp_context=spawn, initializer=cv2.setNumThreads, initargs=(args.threads,)) as fresh:
            print("\n".join(fresh.submit(bench_calibration, motion, args.views).result()))


if __name__ == "__main__":
    main()
