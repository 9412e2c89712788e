"""Likelihood throughput: particle-view evaluations per second.

    python benchmarks/bench_likelihood.py [--record] [--backend numba|numpy|both|cuda] [--keypoints]

Default body model, default sample counts, 640×480 views of the default rig. The
observation is the model's own silhouette (masks "model"), and the same made to look
like a real segmentation (masks "real-looking": grown or shrunk by a pixel or two, with
holes, specks elsewhere in the image and the person's shadow on the floor; issue 24's
target is set on these). Prints a table; ``--record``
appends it to docs/performance.md. ``--backend cuda`` times the GPU kernels
(needs an NVIDIA GPU and ``markerless[cuda]``), up to N = 100,000. ``--keypoints`` adds
rows of the silhouette likelihood with its keypoint term (the model's own joints
projected as the detections).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from _common import append_rows, machine, timeit
from markerless.body import load_preset
from markerless.cameras import default_rig
from markerless.body import joint_positions
from markerless.likelihood import LIKELIHOODS, LikelihoodSettings, gpu_available
from markerless.observe import observe_frame, projected_keypoints
from markerless.outline import render_silhouettes
from markerless.synth.sequence import corrupt_mask, shadow_maps


def real_looking(masks: np.ndarray, rig, joints: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """masks (V, H, W) bool as a background subtraction gives them: :func:`corrupt_mask`'s
    errors, and the floor's contact shadow under the person's ``joints (J, 3)`` taken for foreground."""
    shadow = shadow_maps(rig, joints) > 0.2
    return np.stack([corrupt_mask(m, rng) | s for m, s in zip(masks, shadow)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", action="store_true", help="append the table to docs/performance.md")
    parser.add_argument("--backend", default="both", choices=["numba", "numpy", "both", "cuda"])
    parser.add_argument("--keypoints", action="store_true", help="also the silhouette likelihood with keypoints")
    args = parser.parse_args()
    gpu = ""
    if args.backend == "cuda":
        if not gpu_available():
            raise SystemExit("--backend cuda: numba finds no CUDA GPU")
        from numba import cuda

        name = cuda.get_current_device().name
        gpu = f", GPU: {name.decode() if isinstance(name, bytes) else name}"
    backends = ["numba", "numpy"] if args.backend == "both" else [args.backend]
    model = load_preset("default")
    settings = LikelihoodSettings()
    x = model.rest_state()
    x[model.dof_index("root_tz")] = 950.0
    rng = np.random.default_rng(0)
    rows = []
    for V in (1, 4):
        rig = default_rig(4).subset([f"C{i + 1}" for i in range(V)])
        joints = joint_positions(model, x[None])[0]
        silhouettes = render_silhouettes(model, x, rig)
        for masks, seen_masks in (("model", silhouettes), ("real-looking", real_looking(silhouettes, rig, joints, rng))):
            obs = observe_frame(seen_masks)
            variants = {name: (cls, obs) for name, cls in LIKELIHOODS.items()}
            if args.keypoints:
                kp = projected_keypoints(rig, joints)
                variants["silhouette+keypoints"] = (LIKELIHOODS["silhouette"], replace(obs, keypoints=kp))
            for N in (100, 1_000, 10_000) + ((100_000,) if args.backend == "cuda" else ()):
                states = model.clip(x + rng.normal(0, 1, (N, model.D)) * np.where(model.is_rotation, 0.1, 30.0))
                for name, (cls, seen) in variants.items():
                    for backend in backends:
                        if backend == "numpy" and N * V > 4_000:
                            continue  # the reference path is for checking, not for speed
                        lik = cls(model, rig, settings, backend=backend)
                        med, spread = timeit(lambda: lik(states, seen), repeats=5)
                        rows.append([name, masks, backend, str(V), f"{N:,}", f"{med * 1e3:.1f}", f"{spread * 1e3:.1f}",
                                     f"{N * V / med:,.0f}", f"{med * 1e6 / (N * V):.2f}"])
    header = ["likelihood", "masks", "backend", "V", "N", "median ms", "spread ms", "particle-views/s",
              "µs per particle-view"]
    print(machine() + gpu)
    print(f"settings: {settings}")
    for r in [header] + rows:
        print("  ".join(f"{c:>12}" for c in r))
    if args.record:
        append_rows("Likelihood", header, rows,
                    f"Command: `python benchmarks/bench_likelihood.py --record{' --backend cuda' if gpu else ''}`. "
                    f"640×480, {settings}{gpu}.")


if __name__ == "__main__":
    main()
