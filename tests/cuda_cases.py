"""The GPU kernels against the CPU kernels, on one small scene (used by test_cuda.py).

Run as ``python tests/cuda_cases.py`` it prints the largest differences as JSON;
test_cuda.py runs it under numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``),
which must be set before numba is imported, hence a process of its own.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from markerless.body import load_preset
from markerless.cameras import Rig, default_rig
from markerless.body.kernels import joint_positions_fast
from markerless.likelihood import LIKELIHOODS, LikelihoodSettings
from markerless.observe import observe_frame
from markerless.outline import render_silhouettes


def largest_differences(n_states: int = 5) -> dict[str, float]:
    """Max |GPU − CPU| of each likelihood's per-part terms and of the joints, for ``n_states`` states.

    Two views of different image sizes (view 0 cut to 330×300, through the person, so
    that the kernels read the common buffer beyond its own image); the states scatter
    around a pose (one of them far outside every view); view 1's mask is emptied, so
    the coverage term sees a view without foreground.
    """
    from markerless import cuda_kernels

    model, base = load_preset("default"), default_rig(2)
    rig = Rig((replace(base[0], size=(330, 300)), base[1]))
    x = model.rest_state()
    for name, v in [("root_tz", 950.0), ("root_yaw", 0.7), ("r_knee_flex", 0.6), ("l_elbow_flex", 0.4)]:
        x[model.dof_index(name)] = v
    masks = render_silhouettes(model, x, rig)
    obs = observe_frame([masks[v, :h, :w] for v, (w, h) in enumerate(rig.sizes.tolist())])
    obs.masks[1] = False
    rng = np.random.default_rng(4)
    states = model.clip(x + rng.normal(0, 1, (n_states, model.D)) * np.where(model.is_rotation, 0.3, 80.0))
    states[0, 0] = 1e6
    settings = LikelihoodSettings(n_coverage=40)
    out = {}
    for name, cls in LIKELIHOODS.items():
        cpu = cls(model, rig, settings, backend="numba")(states, obs).parts
        gpu = cls(model, rig, settings, backend="cuda")(states, obs).parts
        out[name] = float(np.abs(gpu - cpu).max())
    out["joints"] = float(np.abs(cuda_kernels.joint_positions(model, states) - joint_positions_fast(model, states)).max())
    return out


if __name__ == "__main__":
    print(json.dumps(largest_differences()))
