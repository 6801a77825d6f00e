"""Synthetic recordings for the learned-method tests: tests/synthetic.py's scene plus noise frames."""

from __future__ import annotations

import dataclasses

import numpy as np
from synthetic import synthetic_recording

from handeye_opt import Recording

TINY_SETS = [
    part
    for setting in ("hidden_size=8", "head_sizes=16x8", "image_size=8x6", "sequence_length=8")
    for part in ("--set", setting)
]
"""``handeye-opt train`` options for a network small enough to train in a test."""


def recording_with_images(n: int, seed: int, *, image_size: tuple[int, int] = (64, 36), **kwargs) -> Recording:
    """``synthetic_recording(n, seed, **kwargs)`` with uniform-noise grayscale frames ``(n, h, w)``.

    The frames carry no information about the hand-eye, so whatever the network learns comes from
    the kinematics and the loss, which is what these tests probe.
    """
    rec = synthetic_recording(n, seed, **kwargs)
    rng = np.random.default_rng(1000 + seed)
    images = rng.integers(0, 256, size=(n, image_size[1], image_size[0]), dtype=np.uint8)
    return dataclasses.replace(rec, images=images)
