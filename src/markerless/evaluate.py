"""``markerless evaluate OUT SEQ``: score a tracking run against the sequence.

Reads ``OUT/track.npz`` and ``OUT/run.toml``, the sequence's ``groundtruth.csv``
(when present) and its foreground (masks, or background subtraction as the
tracker saw it: against the plates the run learnt, ``OUT/learnt_plates/``, and only
near the previous frame's estimate, :mod:`markerless.scene`), renders the estimate's silhouette in every view and writes
``OUT/metrics.json`` (DESIGN.md §5): the 3D error (``mpjpe_mm``,
``per_joint_mm``, ``per_frame_mm``), the 2D error per view (``mpjpe_2d_px``),
silhouette ``precision`` and ``recall`` (also ``*_per_view``), and

- for the hierarchical filter, ``coarse_precision`` / ``coarse_recall``: the
  same overlap for its coarse estimate X̂_c (``track.npz``'s
  ``diag_coarse_estimate (F, D)``), the "coarse" columns of the paper's Table 1;
- ``estimate_log_likelihood`` and ``per_frame_log_likelihood``: the run's own
  likelihood (``run.toml``'s ``likelihood`` and σ's) of the estimate, scored
  afresh for every filter alike. Filters report different things as their
  log-likelihood (Condensation and the APF: their best particle's), so this is
  the number to compare across filters (the paper's Fig. 4).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from markerless.errors import InputError
from markerless.io.joints_csv import read_joints_csv
from markerless.io.run import subject_from_arrays
from markerless.io.sequence import open_sequence
from markerless.likelihood import make_likelihood
from markerless.metrics import SequenceMetrics, silhouette_overlap, summarise
from markerless.observe import iter_observations
from markerless.outline import render_silhouettes
from markerless.scene import near_model, read_plates
from markerless.config import TrackConfig


def load_track(out: Path) -> dict[str, np.ndarray]:
    """The arrays of ``OUT/track.npz`` (no pickles)."""
    path = Path(out) / "track.npz"
    if not path.is_file():
        raise InputError("no track.npz: run `markerless track` first", path=path)
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def evaluate_run(out: str | Path, seq: str | Path) -> SequenceMetrics:
    """Compute the metrics of the run in ``out`` on sequence ``seq`` and write ``metrics.json``."""
    out, seq = Path(out), Path(seq)
    track = load_track(out)
    config, _ = TrackConfig.from_toml(out / "run.toml")
    model = subject_from_arrays(track, config.body)
    sequence = open_sequence(seq)
    views = [str(v) for v in track["views"]]
    rig = sequence.rig.subset(views)
    frames = track["frames"]
    truth = None
    if sequence.groundtruth_path is not None:
        gt_frames, gt = read_joints_csv(sequence.groundtruth_path)
        index = {int(f): i for i, f in enumerate(gt_frames)}
        missing = [int(f) for f in frames if int(f) not in index]
        if missing:
            raise InputError(f"no ground truth for frames {missing[:5]}", path=sequence.groundtruth_path)
        truth = gt[[index[int(f)] for f in frames]]
    coarse = track.get("diag_coarse_estimate")  # (F, D), hierarchical filter only
    if coarse is not None and coarse.shape != track["states"].shape:
        raise InputError(f"diag_coarse_estimate has shape {coarse.shape}, states {track['states'].shape}",
                         path=out / "track.npz", field="diag_coarse_estimate")
    likelihood = make_likelihood(config.likelihood, model, rig, config.likelihood_settings, config.device)
    V, F = len(views), len(frames)
    precision, recall = np.zeros((V, F)), np.zeros((V, F))
    coarse_p, coarse_r = (np.zeros((V, F)), np.zeros((V, F))) if coarse is not None else (None, None)
    estimate_ll = np.full(F, np.nan)
    row = {int(f): i for i, f in enumerate(frames)}
    first = track.get("initial_state", track["states"][0] if F else None)  # (D,) before the first frame
    if F:
        stream = iter_observations(sequence, config.observe_params, views, int(frames.min()), int(frames.max()) + 1,
                                   read_plates(out))  # the foreground as the tracker saw it
        for f, obs in stream:
            if f not in row:
                continue
            i = row[f]
            state = track["states"][i]
            obs = near_model(obs, model, track["states"][i - 1] if i else first, rig, config)
            precision[:, i], recall[:, i] = silhouette_overlap(render_silhouettes(model, state, rig), obs.masks)
            if coarse is not None:
                coarse_p[:, i], coarse_r[:, i] = silhouette_overlap(render_silhouettes(model, coarse[i], rig), obs.masks)
            estimate_ll[i] = likelihood(state[None], obs).total[0]
    metrics = summarise(track["joints3d"], truth, rig, precision, recall,
                        track["log_likelihood"], track["n_evaluations"], track["seconds"],
                        coarse_precision=coarse_p, coarse_recall=coarse_r, estimate_log_likelihood=estimate_ll)
    (out / "metrics.json").write_text(json.dumps(metrics.to_dict(), indent=2) + "\n")
    return metrics
