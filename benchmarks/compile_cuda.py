"""Compile the GPU kernels to PTX without a GPU: does the CUDA backend build for a card?

    pip install "markerless[cuda]"   # NVIDIA's numba-cuda and the CUDA 12 compilers (NVVM)
    python benchmarks/compile_cuda.py [--cc 9.0]

The CUDA simulator that the tests use runs the kernels' Python code, so it
does not see what only the CUDA compiler rejects (types, unsupported calls).
This script compiles both kernels of ``markerless.cuda_kernels`` to PTX for
compute capability ``--cc`` (9.0: H100 / H200) with the argument types the
backend launches them with, and prints the size of each. No driver is needed,
but numba-cuda asks the current device for its compute capability when it
compiles a device function, so that one call is answered with ``--cc`` here.
"""

from __future__ import annotations

import argparse
import types

import numba
import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cc", default="9.0", help="compute capability, major.minor (default 9.0)")
    args = parser.parse_args()
    cc = tuple(int(x) for x in args.cc.split("."))

    from numba import cuda
    import numba.cuda.dispatcher

    numba.cuda.dispatcher.get_current_device = lambda: types.SimpleNamespace(compute_capability=cc)
    from markerless import cuda_kernels, kernels
    from markerless.body.kernels import model_arrays
    from markerless.body import load_preset
    from markerless.cameras import default_rig
    from markerless.likelihood import LikelihoodSettings

    model, rig, layout = load_preset("default"), default_rig(4), LikelihoodSettings().layout
    N, V, K, Q = 8, 4, model.K, LikelihoodSettings().n_coverage
    parents, offsets, segments, dof_kind, dof_axis, dof_part = model_arrays(model)
    samples = kernels.sample_layout(layout.edge_s, layout.region_s, layout.region_q)
    S, T = len(samples[0]), N * V
    maps = np.zeros((V, 482, 642), np.float32)
    likelihood_args = (
        np.zeros((N, model.D)), parents, offsets, dof_kind, dof_axis, dof_part, *kernels.shape_arrays(model),
        *kernels.rig_arrays(rig), *samples, len(layout.edge_s), maps, maps, 0.3, 0.3,
        np.zeros((V, Q)), np.zeros((V, Q)), np.zeros(V, np.int64), 0.3, True,
        np.zeros((T, K, 3, 3)), np.zeros((T, K, 3)), np.zeros((T, K, 3)), np.zeros((T, K, 10)), np.zeros((T, 2, 3)),
        np.zeros((T, 5, S)), np.zeros((T, Q)), np.zeros((T, Q)), np.zeros((T, Q), np.int64), np.zeros((V, N, K)),
    )
    J = len(model.joint_parts)
    joints_args = (np.zeros((N, model.D)), parents, offsets, segments, dof_kind, dof_axis, dof_part,
                   np.zeros(J, np.int64), np.zeros(J, np.bool_), np.zeros((N, K, 3, 3)), np.zeros((N, K, 3)),
                   np.zeros((N, J, 3)))
    print(f"numba {numba.__version__}, numba.cuda: {getattr(cuda, 'implementation', '?')}, compute capability {args.cc}")
    for name, kernel, kernel_args in (("likelihood", cuda_kernels._likelihood_kernel, likelihood_args),
                                      ("joints", cuda_kernels._joints_kernel, joints_args)):
        ptx, _ = cuda.compile_ptx(kernel.py_func, tuple(numba.typeof(a) for a in kernel_args), cc=cc)
        print(f"{name} kernel: {len(ptx):,} characters of PTX")


if __name__ == "__main__":
    main()
