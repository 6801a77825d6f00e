"""Batched float64 forward kinematics of the dVRK PSM and ECM from their URDF chains (pytorch-kinematics).

The chains are the package's URDF files (``handeye_opt/sim/urdf``), written from the modified-DH
tables of :mod:`handeye_opt.sim.dh`. Every function takes all frames at once, ``q (N, n)``, runs one
pytorch-kinematics forward pass in float64 and returns numpy arrays. Frames are those of the dVRK:
the chain's root is centred on the arm's remote centre of motion (RCM); ``psm_fk`` is the PSM's
``local/measured_cp`` (the jaw pivot), ``ecm_fk`` the ECM's (the endoscope tip, z along the optical axis).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from importlib import resources
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ValidationError
from .dh import ECM_CLASSIC, ECM_SCOPES, PSM_CLASSIC_LND, PSM_JAW_RANGE

if TYPE_CHECKING:
    import pytorch_kinematics as pk

PSM_JOINT_NAMES: tuple[str, ...] = tuple(link.name for link in PSM_CLASSIC_LND)
"""PSM joints in order: yaw, pitch, insertion, roll, wrist_pitch, wrist_yaw (as dVRK ``measured_js``)."""

ECM_JOINT_NAMES: tuple[str, ...] = tuple(link.name for link in ECM_CLASSIC)
"""ECM joints in order: yaw, pitch, insertion, roll."""

PSM_LIMITS: NDArray[np.float64] = np.array([[link.qmin, link.qmax] for link in PSM_CLASSIC_LND])
"""PSM joint ranges ``(6, 2)`` ``[min, max]`` (rad; insertion in m)."""

ECM_LIMITS: NDArray[np.float64] = np.array([[link.qmin, link.qmax] for link in ECM_CLASSIC])
"""ECM joint ranges ``(4, 2)`` ``[min, max]`` (rad; insertion in m)."""

PSM_JAW_LIMITS: NDArray[np.float64] = np.array(PSM_JAW_RANGE)
"""Jaw opening range ``(2,)`` rad."""

JAW_TIP_LENGTH_M = 0.0102
"""Distance from the jaw pivot (``measured_cp``) to the closed jaws' tip along the tip frame's z, m."""

PSM_RCM_TIP_Z_AT_ZERO_M = 0.0065
"""Derived: at q = 0 the PSM jaw pivot is at (0, 0, +0.0065) m in the RCM frame; it is ``q3 - 0.0065`` past it."""

PSM_LINK_FRAMES: dict[str, str] = {
    "yaw": "psm_yaw_link",
    "pitch": "psm_pitch_link",
    "insertion": "psm_insertion_link",
    "shaft": "psm_roll_link",
    "wrist_pitch": "psm_wrist_pitch_link",
    "wrist_yaw": "psm_wrist_yaw_link",
    "tip": "psm_tip",
    "jaw_tip": "psm_jaw_tip",
}
"""Names :func:`psm_link_frames` returns, mapped to URDF links. ``shaft`` (after the roll joint) has its
origin on the wrist-pitch axis at the shaft's end and z along the shaft, away from the RCM;
``wrist_yaw`` is on the jaw pivot; ``tip`` is ``measured_cp``; ``jaw_tip`` the closed jaws' tip."""

_URDF_FILES = {"psm": "psm_classic_lnd.urdf"} | {f"ecm-{s}": f"ecm_classic_{s}.urdf" for s in ECM_SCOPES}


def _matrix_from_origin(xyz: list[float] | None, rpy: list[float] | None) -> NDArray[np.float64]:
    """URDF origin to a 4x4: ``Trans(xyz) Rz(yaw) Ry(pitch) Rx(roll)``, in float64."""
    r, p, y = rpy if rpy is not None else (0.0, 0.0, 0.0)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    T = np.eye(4)
    T[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    T[:3, 3] = xyz if xyz is not None else (0.0, 0.0, 0.0)
    return T


@cache
def _chain(key: str) -> pk.Chain:
    """The float64 chain of one URDF file.

    pytorch-kinematics parses URDF origins through float32, which costs ~1e-8 m over the PSM's 0.4 m;
    the joint offsets are therefore re-set from the URDF's own numbers in float64 before the chain's
    static structures are built. torch and pytorch-kinematics are imported here, on the first forward
    pass, not with the module: the simulator's configuration and constants import this module, and
    loading torch takes ~2 s of every command that only reads them (``handeye-opt simulate --help``).
    """
    import pytorch_kinematics as pk
    import torch
    from pytorch_kinematics.urdf_parser_py.urdf import URDF

    text = resources.files("handeye_opt.sim").joinpath("urdf").joinpath(_URDF_FILES[key]).read_text()
    origins = {j.child: j.origin for j in URDF.from_xml_string(text).joints}
    root = pk.build_chain_from_urdf(text)._root.to(device="cpu", dtype=torch.float64)
    stack = [root]
    while stack:
        frame = stack.pop()
        origin = origins.get(frame.link.name)
        if origin is not None:
            T = torch.from_numpy(_matrix_from_origin(origin.xyz, origin.rpy))
            frame.joint.offset = pk.Transform3d(matrix=T, dtype=torch.float64)
        stack.extend(frame.children)
    return pk.Chain(root, dtype=torch.float64)


def _joints(q: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    q = np.asarray(q, dtype=np.float64)
    if q.ndim == 1 and q.shape[0] == n:
        q = q[None]
    if q.ndim != 2 or q.shape[1] != n:
        raise ValidationError(f"{name}: shape {q.shape}, expected (N, {n}) joint values")
    if not np.isfinite(q).all():
        raise ValidationError(f"{name}: contains NaN or inf")
    return q


@contextmanager
def _one_torch_thread() -> Iterator[None]:
    """Run torch single-threaded inside the block, restoring the caller's setting afterwards.

    The FK kernels are small element-wise operations; on a busy machine torch's intra-op threads
    only contend (measured 4-5x slower with 2 threads than with 1 under load).
    """
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _fk(key: str, q: NDArray[np.float64], links: list[str]) -> dict[str, NDArray[np.float64]]:
    """One batched forward pass, over each run of repeated rows of ``q`` once (a resting arm)."""
    import torch

    chain = _chain(key)
    new_run = np.ones(q.shape[0], dtype=bool)
    new_run[1:] = (q[1:] != q[:-1]).any(axis=1)
    distinct, rows = (q[new_run], np.cumsum(new_run) - 1) if new_run.mean() < 0.8 else (q, None)
    with torch.no_grad(), _one_torch_thread():
        frames = chain.forward_kinematics_tensor(torch.from_numpy(np.ascontiguousarray(distinct))).numpy()
    out = {link: frames[chain.frame_to_idx[link]] for link in links}
    return {link: T[rows] if rows is not None else T.copy() for link, T in out.items()}


def psm_fk(q: ArrayLike) -> NDArray[np.float64]:
    """PSM jaw pivot in its RCM frame, ``T_rcm_tip`` ``(N, 4, 4)`` (dVRK ``local/measured_cp``).

    Parameters
    ----------
    q : array-like, shape (N, 6)
        Joints yaw, pitch (rad), insertion (m), roll, wrist_pitch, wrist_yaw (rad).
    """
    return _fk("psm", _joints(q, 6, "psm joints q"), ["psm_tip"])["psm_tip"]


def psm_link_frames(q: ArrayLike) -> dict[str, NDArray[np.float64]]:
    """The PSM frames of :data:`PSM_LINK_FRAMES` in the RCM frame, each ``(N, 4, 4)``, for ``q (N, 6)``."""
    frames = _fk("psm", _joints(q, 6, "psm joints q"), list(PSM_LINK_FRAMES.values()))
    return {name: frames[link] for name, link in PSM_LINK_FRAMES.items()}


def ecm_fk(q: ArrayLike, scope: str = "straight") -> NDArray[np.float64]:
    """ECM endoscope tip in its RCM frame, ``T_rcm_ecm`` ``(N, 4, 4)``, for ``q (N, 4)``.

    ``scope`` is one of ``"straight"``, ``"30up"``, ``"30down"``; the 30-degree scopes' tooltip rotation
    tilts the frame so that its z axis is the optical axis (as the dVRK configures them).
    """
    if scope not in ECM_SCOPES:
        raise ValidationError(f"unknown endoscope {scope!r}; known: {', '.join(ECM_SCOPES)}")
    return _fk(f"ecm-{scope}", _joints(q, 4, "ecm joints q"), ["ecm_tip"])["ecm_tip"]


def jaw_tip_points(T_x_tip: ArrayLike, jaw: ArrayLike) -> NDArray[np.float64]:
    """The two jaw tips ``(N, 2, 3)`` m in frame x, given the jaw pivot ``T_x_tip (N, 4, 4)`` and the
    opening ``jaw (N,)`` rad.

    The jaws turn about the wrist-yaw axis (the tip frame's x) by ``+-jaw / 2`` and are
    :data:`JAW_TIP_LENGTH_M` long; at ``jaw = 0`` both tips are the closed-jaw tip.
    """
    T_x_tip = np.asarray(T_x_tip, dtype=np.float64)
    half = 0.5 * np.asarray(jaw, dtype=np.float64)
    y = JAW_TIP_LENGTH_M * np.sin(half)
    z = JAW_TIP_LENGTH_M * np.cos(half)
    local = np.stack([np.stack([np.zeros_like(y), y, z], -1), np.stack([np.zeros_like(y), -y, z], -1)], axis=1)
    return np.einsum("nij,nkj->nki", T_x_tip[:, :3, :3], local) + T_x_tip[:, None, :3, 3]
