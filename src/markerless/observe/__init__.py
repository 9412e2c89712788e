"""The observation stage: foreground masks, edge (gradient) maps and region maps.

Five modules, one step each:

- :mod:`markerless.observe.foreground` — where the person is: background
  subtraction against a plate (:func:`foreground_mask`, :class:`PlateForeground`)
  or an adaptive model (:class:`MogForeground`), and the cleanup of masks;
- :mod:`markerless.observe.background` — a plate learnt from the video itself
  where a camera has none: the temporal median of sampled frames (:func:`learn_plate`);
- :mod:`markerless.observe.maps` — what the likelihood reads: the gradient and
  region maps of a frame's masks (:func:`observe_frame` -> :class:`Observation`);
- :mod:`markerless.observe.keypoints` — a user's 2D keypoint detections, one
  person per view, where a run reads them (:func:`frame_keypoints`);
- :mod:`markerless.observe.stream` — the two over a sequence
  (:func:`iter_observations`, :class:`ObserveParams`), read ahead in a thread
  (:func:`prefetch`).

Their public names are all importable from here::

    from markerless.observe import ObserveParams, iter_observations
    for f, obs in iter_observations(open_sequence("SEQ"), ObserveParams()):
        obs.masks, obs.edges, obs.regions          # (V, H, W) each
"""

from markerless.observe.foreground import (
    GAIN_STRIDE,
    ForegroundParams,
    MaskCleanup,
    MogForeground,
    MogParams,
    PlateForeground,
    clean_mask,
    estimate_gain,
    fill_holes,
    foreground_mask,
    grow,
    keep_largest_components,
    keep_touching,
    mask_iou,
)
from markerless.observe.keypoints import KeypointFrame, choose_person, frame_keypoints, projected_keypoints
from markerless.observe.maps import (
    Observation, common_frame, edge_map, edge_normaliser, image_edges, observe_frame, region_map, remask,
)
from markerless.observe.background import BackgroundParams, LearntPlate, learn_plate, sample_frames, temporal_median
from markerless.observe.stream import ObserveParams, iter_observations, keep_near, mask_source, prefetch

__all__ = [
    "BackgroundParams",
    "GAIN_STRIDE",
    "KeypointFrame",
    "LearntPlate",
    "ForegroundParams",
    "MaskCleanup",
    "MogForeground",
    "MogParams",
    "Observation",
    "ObserveParams",
    "PlateForeground",
    "choose_person",
    "clean_mask",
    "common_frame",
    "frame_keypoints",
    "projected_keypoints",
    "edge_map",
    "edge_normaliser",
    "estimate_gain",
    "fill_holes",
    "foreground_mask",
    "grow",
    "image_edges",
    "iter_observations",
    "keep_largest_components",
    "keep_near",
    "keep_touching",
    "learn_plate",
    "mask_iou",
    "mask_source",
    "observe_frame",
    "prefetch",
    "region_map",
    "remask",
    "sample_frames",
    "temporal_median",
]
