"""Benchmark of the learned methods: training time of the default configuration, inference latency, accuracy.

Simulates the paper's two datasets (glove suturing, prostatectomy) with rendered frames, holds out the
last fifth of each for validation (the paper validates on held-out frames of the same datasets), trains
``lstm`` and ``lstm-fixed`` with the default configuration (both datasets together), and prints the
training time (target: under 10 minutes on a 2-core CPU), the per-frame inference latency (target:
under 1 ms) and the validation reprojection errors per dataset and instrument, beside the nominal and the
true hand-eye's.

    python benchmarks/bench_learned.py [--frames 7500] [--epochs 50] [--out DIR] [--cache DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from comparisons.learned import TrainConfig, load_model, train
from comparisons.learned.data import prepare, split_recordings
from comparisons.learned.figures import save_loss_curve
from comparisons.learned.inference import predict_sequence, reprojection_px
from handeye_opt import load_recording, save_recording, score, solve
from handeye_opt.geometry import rotation_error, translation_error
from handeye_opt.sim.simulate import simulate

PRESETS = {"glove-suturing": 101, "prostatectomy": 202}
TRAIN_TARGET_S = 600.0
LATENCY_TARGET_MS = 1.0


def recordings(frames: int, cache: Path | None) -> list:
    out = []
    for preset, seed in PRESETS.items():
        path = None if cache is None else cache / f"{preset}-{frames}-{seed}.h5"
        if path is not None and path.is_file():
            out.append(load_recording(path))
            continue
        start = time.perf_counter()
        rec = simulate(preset, frames=frames, seed=seed, images=True)
        print(f"simulated {preset}: {frames} frames with images in {time.perf_counter() - start:.1f} s")
        if path is not None:
            save_recording(rec, path)
            rec = load_recording(path)
        out.append(rec)
    return out


def per_keypoint_px(T_cam_ecm: np.ndarray, rec, config: TrainConfig) -> dict[str, np.ndarray]:
    """Reprojection errors (px) of each keypoint's detections under ``T_cam_ecm (N, 4, 4)``."""
    out = {}
    for name in config.keypoints:
        single = TrainConfig.from_dict({**config.to_dict(), "keypoints": [name]})
        out[name] = reprojection_px(T_cam_ecm, prepare(rec, single))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=7500, help="frames per preset (last fifth validates)")
    parser.add_argument("--epochs", type=int, default=None, help="override the default 50 epochs")
    parser.add_argument("--methods", nargs="+", default=["lstm", "lstm-fixed"])
    parser.add_argument("--out", type=Path, default=None, help="folder for models and loss curves")
    parser.add_argument("--cache", type=Path, default=None, help="folder to keep/reuse the simulated recordings")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench-learned-"))
    out.mkdir(parents=True, exist_ok=True)
    if args.cache is not None:
        args.cache.mkdir(parents=True, exist_ok=True)
    train_recs, val_recs = split_recordings(recordings(args.frames, args.cache), 0.2)
    print(f"train {sum(r.n_frames for r in train_recs)} frames, validation {sum(r.n_frames for r in val_recs)} frames")
    for method in args.methods:
        config = TrainConfig(method=method)
        if args.epochs is not None:
            config = config.with_overrides({"epochs": args.epochs})
        model = train(config, train_recs, val_recs, progress=True)
        h = model.history
        path = model.save(out / f"{method}.pt")
        png, _ = save_loss_curve(model, out / f"{method}-loss")
        verdict = "PASS" if h["train_s"] < TRAIN_TARGET_S else "FAIL"
        print(
            f"\n== {method}: trained {config.epochs} epoch{'' if config.epochs == 1 else 's'} "
            f"({h['windows']} windows of {config.sequence_length}) "
            f"in {h['train_s']:.1f} s  [target < {TRAIN_TARGET_S:.0f} s: {verdict}]"
        )
        print(
            f"   loss {h['loss'][0]:.2f} -> {h['loss'][-1]:.2f}; validation {h['val_px_nominal']:.1f} px (nominal) -> "
            f"{h['val_px'][-1]:.1f} px (mean over detections); curves {png}"
        )
        model = load_model(path, method=method)
        for rec in val_recs:
            T = predict_sequence(model, prepare(rec, config))
            nominal = np.broadcast_to(np.reshape(config.nominal_T_cam_ecm, (4, 4)), T.shape).copy()
            truth = np.ascontiguousarray(rec.truth.T_cam_ecm)
            ours, nom, true = (per_keypoint_px(X, rec, config) for X in (T, nominal, truth))
            print(f"   {rec.name} (validation, {rec.n_frames} frames):")
            for name in config.keypoints:
                print(
                    f"     {name}: {method} {ours[name].mean():6.2f} +- {ours[name].std():5.2f} px "
                    f"(median {np.median(ours[name]):5.1f}); "
                    f"nominal {nom[name].mean():6.2f} +- {nom[name].std():5.2f}; "
                    f"true hand-eye {true[name].mean():6.2f} +- {true[name].std():5.2f}"
                )
            rot = np.degrees(rotation_error(T, truth))
            trans = translation_error(T, truth) * 1e3
            print(
                f"     hand-eye vs truth: rotation {rot.mean():.2f} deg, translation {trans.mean():.2f} mm "
                f"(nominal {np.degrees(rotation_error(nominal, truth)).mean():.2f} deg, "
                f"{translation_error(nominal, truth).mean() * 1e3:.2f} mm)"
            )
            estimate = solve(rec, method, model=str(path))
            s = score(estimate, rec).to_dict()
            lat = estimate.latency_s * 1e3
            verdict = "PASS" if np.median(lat) < LATENCY_TARGET_MS else "FAIL"
            print(
                f"     online solve: latency median {np.median(lat):.3f} ms, p95 {np.percentile(lat, 95):.3f} ms "
                f"[target < {LATENCY_TARGET_MS:.0f} ms: {verdict}]; causal score reproj median "
                f"{s['overall']['reproj_px']['median']:.1f} px (confidence >= {s['min_confidence']})"
            )


if __name__ == "__main__":
    main()
