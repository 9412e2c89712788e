"""The observation stage over a sequence: one :class:`~markerless.observe.maps.Observation` per frame.

:func:`iter_observations` streams a sequence's frames, taking per camera the
precomputed masks when the folder has them, else background subtraction
against the plate, else MOG2 (:mod:`markerless.observe.foreground`), and turns
each frame's masks into edge and region maps (:mod:`markerless.observe.maps`);
:class:`ObserveParams` holds the settings of all of it. :func:`prefetch` runs
the stream a few frames ahead, in a thread, while the filter works::

    seq = open_sequence("SEQ")
    for f, obs in prefetch(iter_observations(seq, ObserveParams())):
        obs.masks, obs.edges, obs.regions          # (V, H, W) each
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence as SequenceOf
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import cv2
import numpy as np

from markerless.observe.foreground import ForegroundParams, MogForeground, MogParams, PlateForeground, keep_touching
from markerless.observe.maps import Observation, image_edges, observe_frame, remask
from markerless.schema import ODD, ODD_OR_OFF, check_fields, setting

if TYPE_CHECKING:
    from markerless.io.sequence import Sequence

__all__ = ["ObserveParams", "iter_observations", "keep_near", "mask_source", "prefetch"]


@dataclass(frozen=True)
class ObserveParams:
    """Settings of the observation stage.

    Attributes
    ----------
    foreground:
        Background subtraction against plates (:class:`ForegroundParams`).
    mog:
        Adaptive subtraction where a camera has no plate (:class:`MogParams`).
    edge_ksize, edge_sigma:
        Gaussian of the gradient map; sigma 0 = OpenCV's default (2.3 px for
        13). Default 13, where the paper has 5×5: the tracked model's radii are
        a guess and the person is not made of cones, so the model's outline
        lies a few pixels off the observed one, beyond the 2 px that a 5×5 map
        reaches. Chosen on CMU 131_01 (docs/tuning.md, "The gradient map's
        width"); ``markerless track --config`` with ``edge_ksize = 5`` gives
        the paper's map.
    region_blur:
        Blur of the region map (0: off).
    inner_edges:
        Merge the image's own edges inside the silhouette into the gradient map
        (:func:`~markerless.observe.maps.image_edges`), where the frame's image is
        decoded (not for a camera with masks and a video; grey levels converted
        from colour in both cases). Not in the paper; off here, on in ``TrackConfig``'s
        defaults (docs/tuning.md).
    """

    foreground: ForegroundParams = field(default_factory=ForegroundParams)
    mog: MogParams = field(default_factory=MogParams)
    edge_ksize: int = setting(13, rule=ODD)
    edge_sigma: float = setting(0.0)
    region_blur: int = setting(0, rule=ODD_OR_OFF)
    inner_edges: bool = setting(False)

    def __post_init__(self) -> None:
        check_fields(self)


def mask_source(sequence: Sequence, camera: str) -> Literal["masks", "background", "mog"]:
    """Where :func:`iter_observations` takes a camera's foreground from (without learnt plates)."""
    if sequence.has_masks(camera):
        return "masks"
    if sequence.has_background(camera):
        return "background"
    return "mog"


def keep_near(obs: Observation, regions: np.ndarray, params: ObserveParams = ObserveParams(),
              radii: np.ndarray | None = None, in_place: bool = False) -> Observation:
    """The observation with only the foreground components that touch ``regions``, in each view.

    regions (V, H, W) bool: where the person can be, e.g. the tracked body's
    projection (:func:`markerless.outline.render_silhouettes`), each grown by its
    view's entry of ``radii (V,)`` int pixels (:func:`markerless.outline.region_radii`;
    None: as given). Each view keeps the components of its mask that touch its
    region (:func:`~markerless.observe.foreground.keep_touching`), and its maps are
    made again from what is kept; the observation itself is returned when nothing
    is dropped. ``in_place``: the views that lose foreground are changed in ``obs``
    itself (:func:`~markerless.observe.maps.remask`, the same maps), for a caller
    that does not use ``obs`` as it was again; else a new observation is made.
    """
    own = [obs.view_mask(v) for v in range(obs.n_views)]
    radius = [0] * obs.n_views if radii is None else np.asarray(radii).tolist()
    kept = [keep_touching(m, regions[v, : m.shape[0], : m.shape[1]], radius[v]) for v, m in enumerate(own)]
    changed = {v: k for v, (k, m) in enumerate(zip(kept, own)) if k is not m}  # keep_touching hands back the rest
    if not changed:
        return obs
    if in_place:
        return remask(obs, changed, params.edge_ksize, params.edge_sigma, params.region_blur)
    return observe_frame(kept, params.edge_ksize, params.edge_sigma, params.region_blur, obs.image_edges)


def iter_observations(
    sequence: Sequence,
    params: ObserveParams = ObserveParams(),
    cameras: SequenceOf[str] | None = None,
    start: int = 0,
    stop: int | None = None,
    plates: Mapping[str, np.ndarray] | None = None,
) -> Iterator[tuple[int, Observation]]:
    """Stream the observations of a sequence, one frame at a time.

    Per camera the foreground comes from ``masks/<cam>/`` when present, else
    from background subtraction against ``background/<cam>.png``, else against
    the plate ``plates[cam]`` learnt from the video when one is given
    (:mod:`markerless.observe.background`), else from MOG2 learnt from frame
    ``start`` on (see :func:`mask_source`). Videos are decoded only for cameras
    that need them. Iteration ends early, with a warning, if a video is
    truncated (see :meth:`Sequence.iter_frames`); an image that its mask stands
    in for is still decoded, and a damaged one warned of and recorded in
    ``sequence.damaged`` (see :meth:`Sequence.iter_masks`).

    Parameters
    ----------
    sequence:
        An opened sequence.
    params:
        Settings.
    cameras:
        V camera names (default: all, in calibration order).
    start, stop:
        Frame range (default: all frames).
    plates:
        Camera name -> ``(H, W, 3)`` uint8 BGR plate, for cameras with neither
        masks nor a plate of their own (others' entries are not used).

    Yields
    ------
    f : int
        Frame number.
    observation : Observation
        V views, in the order of ``cameras``.
    """
    names = tuple(sequence.camera_names if cameras is None else cameras)
    sources = {name: mask_source(sequence, name) for name in names}
    from_masks = [n for n in names if sources[n] == "masks"]
    from_images = [n for n in names if sources[n] != "masks"]
    plates = {} if plates is None else plates
    subtractors = {n: PlateForeground(sequence.read_background(n), params.foreground) if sources[n] == "background"
                   else PlateForeground(plates[n], params.foreground) if n in plates
                   else MogForeground(params.mog) for n in from_images}
    stop = sequence.n_frames if stop is None else stop

    # the images beside the masks are checked; decoded in colour where their edges are wanted
    mask_stream = sequence.iter_checked_masks(from_masks, start, stop, params.inner_edges) if from_masks else None
    image_stream = sequence.iter_frames(from_images, start, stop) if from_images else None
    try:
        for f in range(start, stop):
            views: dict[str, np.ndarray] = {}
            images: dict[str, np.ndarray | None] = {}  # as decoded: BGR, or grey beside masks without inner_edges
            if mask_stream is not None:
                item = next(mask_stream, None)
                if item is None:
                    return
                views.update(zip(from_masks, item[1]))
                images.update(zip(from_masks, item[2]))
            if image_stream is not None:
                item = next(image_stream, None)
                if item is None:
                    return
                for name, image in zip(from_images, item[1]):
                    views[name] = subtractors[name].apply(image)
                    images[name] = image
            masks = [views[n] for n in names]  # each camera at its own size
            inner = None
            if params.inner_edges:
                inner = [None if images[n] is None else image_edges(cv2.cvtColor(images[n], cv2.COLOR_BGR2GRAY))
                         for n in names]
            yield f, observe_frame(masks, params.edge_ksize, params.edge_sigma, params.region_blur, inner)
    finally:
        for stream in (mask_stream, image_stream):
            if stream is not None:
                stream.close()


def prefetch(items: Iterator, depth: int = 2) -> Iterator:
    """Run an iterator in a background thread, ``depth`` items ahead of its consumer.

    Decoding images, background subtraction and edge maps (OpenCV, which releases
    the GIL) then overlap with the filter of the previous frame. Items arrive in
    order; an exception in the producer is raised in the consumer; closing the
    returned generator stops the producer.
    """
    import queue
    import threading

    buffer: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def produce() -> None:
        try:
            for item in items:
                while not stop.is_set():
                    try:
                        buffer.put(("item", item), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    break
            buffer.put(("end", done))
        except BaseException as exc:  # handed to the consumer, which re-raises it
            buffer.put(("error", exc))
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()

    thread = threading.Thread(target=produce, name="markerless-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            kind, value = buffer.get()
            if kind == "end":
                return
            if kind == "error":
                raise value
            yield value
    finally:
        stop.set()
        while thread.is_alive():  # drain so a producer blocked on put() can finish
            try:
                buffer.get(timeout=0.1)
            except queue.Empty:
                pass
        thread.join()
