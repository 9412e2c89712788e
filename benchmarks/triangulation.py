"""Triangulating corrupted 2D keypoints: the robust pipeline against a plain DLT.

    python benchmarks/triangulation.py [--seeds 11 12 13] [--frames 40] [--mocap-dir DIR]

Known joints — ``--frames`` frames spread over each CMU clip in the mocap folder
(``--mocap-dir``, else ``$MARKERLESS_MOCAP_DIR``, else the developer layout, as
``benchmarks/_common.py`` says; centred in the rig as ``markerless synth`` does)
and the fixed pose of tests/test_keypoints.py — are projected into several rigs
and corrupted by :func:`markerless.synth.keypoints.detect` (5 px of noise per
axis, 10 % dropouts, 5 % of the left/right pairs swapped per view; one seed per
run). Each frame is triangulated by :func:`markerless.triangulate.triangulate`
and, as the baseline without the robust steps, by a confidence-weighted DLT
over all views (:func:`markerless.triangulate.dlt`). A line per rig gives, over
all frames, clips and seeds: the mean joint error (each frame's mean over the
joints it returns), its median and 95th percentile over frames, the share of
joints returned, and the joints more than 150 mm off. (A plain DLT now and then
puts a swapped joint metres away, hence its means far above its medians.)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from _common import use_mocap_dir
from markerless.body.kinematics import joint_positions
from markerless.body.model import load_preset
from markerless.cameras import Camera, Rig, default_rig
from markerless.mocap import load_motion_joints, mocap_dir
from markerless.synth.keypoints import detect
from markerless.synth.sequence import centre_motion
from markerless.triangulate import dlt, triangulate, undistort_points


def fixed_pose() -> np.ndarray:
    """The fixed pose of tests/test_keypoints.py, (J, 3) mm."""
    model = load_preset()
    x = model.rest_state()
    for name, v in [("root_tx", 150.0), ("root_ty", -100.0), ("root_tz", 930.0), ("root_yaw", 0.6),
                    ("l_hip_flex", 0.45), ("r_hip_flex", -0.3), ("l_knee_flex", 0.35),
                    ("r_knee_flex", 0.6), ("l_shoulder_flex", -0.5), ("r_shoulder_flex", 0.6),
                    ("l_elbow_flex", 0.4), ("r_elbow_flex", 1.1), ("l_shoulder_abd", 0.25)]:
        x[model.dof_index(name)] = v
    return joint_positions(model, x[None])[0]


def distorted(rig: Rig) -> Rig:
    """The rig with strong barrel distortion, as in tests/test_keypoints.py."""
    dist = np.array([-0.28, 0.09, 0.0008, -0.0006, -0.012])
    return Rig(tuple(Camera(c.name, c.size, c.K, dist, c.rvec, c.tvec) for c in rig))


def rigs() -> dict[str, Rig]:
    hd = default_rig(4, size=(1920, 1080))
    return {
        "4 views 1920x1080": hd,
        "4 views 1920x1080, distorted": distorted(hd),
        "4 views 640x480": default_rig(4),
        "2 views 1920x1080 (C1, C2)": hd.subset(["C1", "C2"]),
        "8 views 1920x1080": default_rig(8, size=(1920, 1080)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[11, 12, 13])
    parser.add_argument("--frames", type=int, default=40, help="frames per clip")
    parser.add_argument("--mocap-dir", type=Path, default=None,
                        help="folder of the CMU BVH clips (default: $MARKERLESS_MOCAP_DIR, else ../shared/data/mocap/cmu)")
    args = parser.parse_args()
    use_mocap_dir(args.mocap_dir)
    poses = {"fixed pose": np.stack([fixed_pose()] * args.frames)}
    root = mocap_dir()
    for path in sorted(root.glob("*.bvh")) if root is not None else []:
        joints = centre_motion(load_motion_joints(path, fps=60.0)[0])[0]
        poses[path.stem] = joints[np.linspace(0, len(joints) - 1, args.frames).astype(int)]
    print(f"{len(poses)} motions ({', '.join(poses)}), {args.frames} frames each, "
          f"seeds {args.seeds}")
    print(f"{'':32s} {'robust: mean':>12s} {'median':>6s} {'p95':>6s} {'found':>6s} {'>150':>5s}"
          f"   {'plain DLT: mean':>15s} {'median':>6s} {'p95':>6s} {'>150':>5s}")
    for name, rig in rigs().items():
        stats = {k: {"frame": [], "found": [], "gross": 0} for k in ("robust", "plain")}
        for seed in args.seeds:
            rng = np.random.default_rng(seed)
            for frames in poses.values():
                for X in frames:
                    uv, conf = detect(rig, X, rng)
                    estimates = {
                        "robust": triangulate(rig, uv, conf).joints,
                        "plain": dlt(undistort_points(uv, rig.K, rig.dist), conf, rig.R, rig.t),
                    }
                    for key, Y in estimates.items():
                        e = np.linalg.norm(Y - X, axis=-1)
                        stats[key]["frame"].append(np.nanmean(e))
                        stats[key]["found"].append(np.isfinite(e).mean())
                        stats[key]["gross"] += int((e > 150.0).sum())
        r, p = stats["robust"], stats["plain"]
        print(f"{name:32s} {np.mean(r['frame']):12.1f} {np.median(r['frame']):6.1f} "
              f"{np.percentile(r['frame'], 95):6.1f} {100 * np.mean(r['found']):5.1f}% "
              f"{r['gross']:5d}   {np.mean(p['frame']):15.1f} {np.median(p['frame']):6.1f} "
              f"{np.percentile(p['frame'], 95):6.1f} {p['gross']:5d}")


if __name__ == "__main__":
    main()
