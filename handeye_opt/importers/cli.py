"""``handeye-opt import KIND ...``: DeepLabCut, dVRK bags, JIGSAWS, video, pose streams and camera files."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..atomic import check_writable
from ..camera import save_opencv_yaml, save_ros_yaml
from ..errors import ParameterError, ValidationError
from ..recording_io import load_recording, save_recording
from .cameras import load_calibration
from .dlc import add_dlc_tracks, parse_offset, parse_pairs, read_dlc
from .jigsaws import jigsaws_recording, read_jigsaws_kinematics
from .poses import (
    SETUPS,
    PoseStream,
    load_ethz_csv,
    load_moveit_samples,
    load_tabb_robot_cali,
    pose_recording,
)
from .rosbag import KINEMATICS_MODES, import_dvrk_bag
from .surgpose import read_surgpose_keypoints
from .video import add_video, read_video, recording_from_video

LARGEST_IMAGE_SIDE_PX = 16384
"""A ``--size`` side beyond this (px) is no endoscope's (8K video is 7680 wide): a typo, refused before
OpenCV tries to allocate it."""


def _size(text: str) -> tuple[int, int]:
    width, sep, height = text.lower().partition("x")
    try:
        size = (int(width), int(height))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r}: expected WIDTHxHEIGHT, e.g. 640x480") from None
    if not sep or min(size) <= 0:
        raise argparse.ArgumentTypeError(f"size {text!r}: expected WIDTHxHEIGHT with positive numbers")
    if max(size) > LARGEST_IMAGE_SIDE_PX:
        raise argparse.ArgumentTypeError(f"size {text!r}: at most {LARGEST_IMAGE_SIDE_PX} px a side")
    return size


def _camera_args(parser: argparse.ArgumentParser, required: bool) -> None:
    parser.add_argument("--camera", required=required, help="calibration: OpenCV or ROS YAML, or stereo INI")
    parser.add_argument("--side", choices=("left", "right"), default="left", help="camera of a stereo INI")
    parser.add_argument("--one-based", action="store_true", help="the INI's principal point is 1-based (MATLAB)")


def _camera(args: argparse.Namespace):
    return load_calibration(args.camera, args.side, one_based=args.one_based) if args.camera else None


_INPUTS = ("file", "bag", "kinematics", "video", "hand", "target", "camera")
"""The arguments of the import kinds that name files they read."""


def _check_output(args: argparse.Namespace) -> None:
    """Before the import: refuse an output that cannot be written or that is a file the import reads (but
    ``--into``, which an import into a recording replaces by design)."""
    output = args.output if args.output is not None else getattr(args, "into", None)
    if output is not None:
        check_writable(output, inputs=[getattr(args, name, None) for name in _INPUTS])


def _write(recording, args: argparse.Namespace, report) -> int:
    save_recording(recording, args.output)
    print(report.line())
    print(
        f"wrote {args.output} ({recording.n_frames} frames, streams: "
        f"{', '.join(recording.summary()['streams']) or 'none'})"
    )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``import`` command and its kinds."""
    parser = subparsers.add_parser(
        "import",
        help="build or extend a recording from DeepLabCut, dVRK bags, JIGSAWS, video, pose files; convert cameras",
        description="Import data users already have. Every import prints one summary line of what it kept and dropped.",
    )
    kinds = parser.add_subparsers(dest="kind", required=True, metavar="KIND")

    p = kinds.add_parser(
        "dlc", help="DeepLabCut CSV/H5 detections (or SurgPose keypoint YAML labels) as keypoint tracks"
    )
    p.add_argument("file", help="DeepLabCut .csv or .h5, or a SurgPose keypoints_left.yaml (ids as body parts)")
    p.add_argument("--into", required=True, help="the recording to add the tracks to")
    p.add_argument("-o", "--output", help="write here instead of replacing --into")
    p.add_argument("--map", action="append", default=[], metavar="BODYPART=KEYPOINT", required=True)
    p.add_argument("--psm", action="append", default=[], metavar="KEYPOINT=PSM", help="PSM of a keypoint")
    p.add_argument("--offset", action="append", default=[], metavar="KEYPOINT=X,Y,Z", help="point in the PSM frame, m")
    p.add_argument("--frame-offset", type=int, default=0, help="file frame i is video frame i + N")
    p.add_argument("--truncate", action="store_true", help="import the overlap when the lengths differ")
    p.add_argument("--replace", action="store_true", help="overwrite keypoints that exist")
    p.add_argument("--min-likelihood", type=float, default=0.0, help="drop detections below this likelihood")
    p.set_defaults(run=run_dlc)

    p = kinds.add_parser("rosbag", help="a dVRK ROS 1 .bag or ROS 2 bag folder as a recording")
    p.add_argument("bag")
    p.add_argument("-o", "--output", required=True)
    _camera_args(p, required=False)
    p.add_argument("--arm", action="append", dest="arms", metavar="PSMx", help="arms to read (default PSM1, PSM2)")
    p.add_argument("--kinematics", choices=KINEMATICS_MODES, default="auto")
    p.add_argument(
        "--topic",
        action="append",
        default=[],
        metavar="ARM/STREAM=TOPIC",
        help="override a topic, e.g. PSM1/measured=/psm1/cp (streams measured, local, joints, suj)",
    )
    p.add_argument("--image-topic")
    p.add_argument("--camera-info-topic")
    p.add_argument("--no-images", action="store_true", help="do not keep the video frames")
    p.add_argument("--size", type=_size, help="resize frames and camera to WIDTHxHEIGHT")
    p.add_argument(
        "--psm-base",
        action="append",
        default=[],
        metavar="PSMx=FILE.json",
        help="dVRK base-frame JSON: the PSM's RCM in the ECM tip frame (for local/joint kinematics)",
    )
    p.add_argument("--time-offset", type=float, default=0.0, help="t_video = t_kinematics + OFFSET, s")
    p.add_argument("--max-gap", type=float, help="longest stamp gap to interpolate across, s")
    p.add_argument("--name")
    p.set_defaults(run=run_rosbag)

    p = kinds.add_parser("jigsaws", help="JIGSAWS kinematics (76 columns) with its video")
    p.add_argument("kinematics")
    p.add_argument("-o", "--output", required=True)
    _camera_args(p, required=True)
    p.add_argument("--video", help="the trial's video (frame i = kinematics line i)")
    p.add_argument("--size", type=_size, help="decode the video at WIDTHxHEIGHT")
    p.add_argument("--rotation-layout", choices=("auto", "row", "column"), default="auto")
    p.add_argument("--arm-names", default="psm1,psm2", help="recording names of slave-left,slave-right")
    p.add_argument("--truncate", action="store_true", help="keep the frames video and kinematics share")
    p.set_defaults(run=run_jigsaws)

    p = kinds.add_parser("video", help="a video file as grayscale frames, new recording or added to one")
    p.add_argument("video")
    p.add_argument("-o", "--output", help="the recording to write (default with --into: replace that one)")
    _camera_args(p, required=False)
    p.add_argument("--into", help="add the frames to this recording instead of making a new one")
    p.add_argument(
        "--size", type=_size, help="decode at WIDTHxHEIGHT (with --into: the recording's image size or below)"
    )
    p.add_argument("--start", type=int, default=0)
    p.add_argument("--stop", type=int)
    p.add_argument("--step", type=int, default=1)
    p.add_argument("--fps", type=float, help="the video's frame rate, when its container's is wrong")
    p.add_argument("--truncate", action="store_true")
    p.add_argument("--replace", action="store_true", help="with --into: replace the images the recording has")
    p.set_defaults(run=run_video)

    p = kinds.add_parser("poses", help="hand and target pose files (ethz CSV, moveit JSON, Tabb txt) for AX=XB")
    p.add_argument("--format", choices=("ethz", "moveit", "tabb"), required=True, dest="fmt")
    p.add_argument(
        "--hand", required=True, help="ethz: T_base_hand CSV; moveit: pose_samples.json; tabb: robot_cali.txt"
    )
    p.add_argument("--target", help="ethz: T_cam_target CSV")
    p.add_argument("-o", "--output", required=True)
    _camera_args(p, required=True)
    p.add_argument("--time-offset", type=float, help="t_hand = t_target + OFFSET, s (default: estimated)")
    p.add_argument("--max-offset", type=float, default=1.0, help="search range of the offset estimate, s")
    p.add_argument(
        "--setup",
        choices=SETUPS,
        default="eye-in-hand",
        help="eye-to-hand (a fixed camera, the target on the hand): the base plays the ECM, and a solve gives "
        "T_cam_base",
    )
    p.set_defaults(run=run_poses)

    p = kinds.add_parser("camera", help="convert a calibration (OpenCV/ROS YAML, stereo INI) to OpenCV or ROS YAML")
    p.add_argument("file")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--side", choices=("left", "right"), default="left")
    p.add_argument("--one-based", action="store_true")
    p.add_argument("--to", choices=("opencv", "ros"), default="opencv")
    p.set_defaults(run=run_camera)


def read_tracks(path: str):
    """DeepLabCut files by default; ``.yaml``/``.yml`` are SurgPose keypoint labels."""
    return read_surgpose_keypoints(path) if Path(path).suffix.lower() in (".yaml", ".yml") else read_dlc(path)


def run_dlc(args: argparse.Namespace) -> int:
    _check_output(args)
    recording = load_recording(args.into)
    offsets = {k: parse_offset(v, k) for k, v in parse_pairs(args.offset, "--offset").items()}
    out, report = add_dlc_tracks(
        recording,
        read_tracks(args.file),
        parse_pairs(args.map, "--map"),
        psm=parse_pairs(args.psm, "--psm"),
        offsets=offsets,
        frame_offset=args.frame_offset,
        truncate=args.truncate,
        replace=args.replace,
        min_likelihood=args.min_likelihood,
    )
    args.output = args.output if args.output is not None else args.into
    return _write(out, args, report)


def run_rosbag(args: argparse.Namespace) -> int:
    from ..exporters.readers import read_psm_base

    _check_output(args)
    topics = parse_pairs(args.topic, "--topic")
    base = {arm.upper(): read_psm_base(path) for arm, path in parse_pairs(args.psm_base, "--psm-base").items()}
    rec, report = import_dvrk_bag(
        args.bag,
        psms=args.arms or ("PSM1", "PSM2"),
        camera=_camera(args),
        kinematics=args.kinematics,
        topics=topics,
        image_topic=args.image_topic,
        camera_info_topic=args.camera_info_topic,
        images=not args.no_images,
        image_size=args.size,
        psm_base=base,
        time_offset_s=args.time_offset,
        max_gap_s=args.max_gap,
        name=args.name,
    )
    return _write(rec, args, report)


def run_jigsaws(args: argparse.Namespace) -> int:
    _check_output(args)
    names = [n.strip() for n in args.arm_names.split(",")]
    if len(names) != 2 or not all(names) or names[0] == names[1]:
        raise ParameterError(f"--arm-names {args.arm_names!r}: expected two different names, slave-left,slave-right")
    kin = read_jigsaws_kinematics(args.kinematics, rotation_layout=args.rotation_layout)
    video = read_video(args.video, size=args.size) if args.video else None
    rec, report = jigsaws_recording(
        kin,
        _camera(args),
        video=video,
        arm_names=dict(zip(("slave_left", "slave_right"), names, strict=True)),
        truncate=args.truncate,
    )
    return _write(rec, args, report)


def run_video(args: argparse.Namespace) -> int:
    _check_output(args)
    args.output = args.output if args.output is not None else args.into
    if args.output is None:
        raise ParameterError("import video: pass -o REC.h5 (or --into REC.h5 to add the frames to a recording)")
    if args.into and args.camera:
        raise ParameterError(
            "import video: --camera is for a new recording; with --into the frames take that recording's camera "
            "(decode them at its image size, or a working size below it, with --size WIDTHxHEIGHT)"
        )
    video = read_video(args.video, size=args.size, start=args.start, stop=args.stop, step=args.step, fps=args.fps)
    if args.into:
        rec, report = add_video(load_recording(args.into), video, truncate=args.truncate, replace=args.replace)
    else:
        camera = _camera(args)
        if camera is None:
            raise ParameterError(
                "import video: pass --camera CAMERA.yaml (or --into REC.h5 to add frames to a recording)"
            )
        rec, report = recording_from_video(video, camera)
    return _write(rec, args, report)


def run_poses(args: argparse.Namespace) -> int:
    _check_output(args)
    camera = _camera(args)
    target: PoseStream | None = None
    if args.fmt == "ethz":
        hand = load_ethz_csv(args.hand, parent="base", child="hand")
        if args.target:
            target = load_ethz_csv(args.target, parent="cam", child="target")
    elif args.target:
        holds = "holds both streams (pass it as --hand)" if args.fmt == "moveit" else "holds the hand poses only"
        raise ParameterError(f"import poses --format {args.fmt}: --target is for ethz; a {args.fmt} file {holds}")
    elif args.fmt == "moveit":
        hand, target = load_moveit_samples(args.hand)
    else:
        from ..geometry import inverse

        stream = load_tabb_robot_cali(args.hand)
        hand = PoseStream(inverse(stream.T), None, "base", "hand", stream.report)
        stream.report.note(
            "Tabb's file holds the robot's poses only: no AX=XB solve without the board's (detect the board in "
            "the dataset's images and pass them with pose_recording(..., target=...))"
        )
    rec, report = pose_recording(
        hand,
        camera,
        target=target,
        time_offset_s=args.time_offset,
        max_offset_s=args.max_offset,
        name=Path(args.hand).stem,
        setup=args.setup,
    )
    return _write(rec, args, report)


def run_camera(args: argparse.Namespace) -> int:
    if Path(args.output).suffix.lower() not in (".yaml", ".yml"):  # the readers tell a format by its suffix
        raise ValidationError(
            f"-o {args.output}: the camera is written as {args.to} YAML, which is read back by its suffix; "
            "name the output .yaml or .yml"
        )
    _check_output(args)
    camera = load_calibration(args.file, args.side, one_based=args.one_based)
    (save_opencv_yaml if args.to == "opencv" else save_ros_yaml)(camera, args.output)
    print(f"wrote {args.output} ({args.to} YAML): {camera!r}")
    return 0
