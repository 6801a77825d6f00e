"""Soak run: gtsam-window over a long simulated stream with bounded memory.

Streams N frames (default 100,000) of a simulated prostatectomy scene through one live session
(the session API a robot-side process would use) and prints the resident memory every 10,000 frames,
its peak, and the growth per 10,000 frames after warm-up (needs 20,000 frames or more). Memory is the
process RSS (GTSAM's C++ allocations included) and its peak the high-water mark, read from /proc/self/status.

    python benchmarks/soak_window.py [--frames 100000] [--window 30] [--chunk 5000]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from handeye_opt.methods import StreamSpec, get_method
from handeye_opt.sim import simulate


def rss_mb(field: str = "VmRSS") -> float:
    """The process's resident memory (MB), or with ``field="VmHWM"`` its peak so far."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(f"{field}:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no {field} in /proc/self/status")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--window", type=int, default=30)
    parser.add_argument("--chunk", type=int, default=5_000, help="frames simulated at a time")
    parser.add_argument("--preset", default="prostatectomy")
    args = parser.parse_args()

    method = get_method("gtsam-window")
    first = simulate(args.preset, frames=args.chunk, seed=0)
    session = method.open_session(StreamSpec.from_recording(first), window=args.window)
    samples: list[tuple[int, float]] = [(0, rss_mb())]
    latencies = []
    done, seed, start = 0, 0, time.perf_counter()
    t_offset = 0.0
    rec = first
    while True:
        for frame in rec.frames():
            if done >= args.frames:
                break
            frame = dataclasses.replace(frame, index=done, time=frame.time + t_offset)
            t0 = time.perf_counter()
            out = session.update(frame)
            latencies.append(time.perf_counter() - t0)
            if not np.isfinite(out.T_cam_ecm).all():
                raise SystemExit(f"non-finite estimate at frame {done}")
            done += 1
            if done % 10_000 == 0:
                samples.append((done, rss_mb()))
                print(
                    f"{done:>7} frames  RSS {samples[-1][1]:8.1f} MB  "
                    f"median {np.median(latencies[-10_000:]) * 1e3:.3f} ms/frame",
                    flush=True,
                )
        if done >= args.frames:
            break
        t_offset += rec.time[-1] - rec.time[0] + (rec.time[1] - rec.time[0])
        seed += 1
        rec = simulate(args.preset, frames=args.chunk, seed=seed)
    elapsed = time.perf_counter() - start
    frames_at = np.array([f for f, _ in samples])
    rss = np.array([m for _, m in samples])
    warm = frames_at >= 10_000  # after the first 10,000 frames (allocator and caches warm)
    if warm.sum() >= 2:
        growth = f"{np.polyfit(frames_at[warm], rss[warm], 1)[0] * 10_000:+.2f} MB per 10,000 frames"
    else:
        growth = "not measured (needs at least two samples after it: 20,000 frames or more)"
    print(
        f"frames {done}, wall {elapsed:.1f} s (simulation included), peak RSS {rss_mb('VmHWM'):.1f} MB, "
        f"growth after warm-up {growth}"
    )
    print(
        f"latency median {np.median(latencies) * 1e3:.3f} ms, p95 {np.percentile(latencies, 95) * 1e3:.3f} ms, "
        f"max {np.max(latencies) * 1e3:.2f} ms"
    )
    print(f"diagnostics: {session.diagnostics()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
