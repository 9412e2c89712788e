"""Noticing a lost track, and finding the person again.

A particle filter that has lost its person does not notice: it keeps the best
of what it proposes, and its proposals stay near the wrong place. Two signs
tell a lost track from a hard frame:

- **The likelihood falls far below its own level.** :class:`LostDetector` keeps
  the estimate's log-likelihood over the last ``window`` frames; a frame is
  *low* when it falls below their median by more than ``spread`` times their
  robust spread (1.4826 · the median absolute deviation) and by at least
  ``drop`` log units. The person's own changes (a turn, an arm in front of the
  body) move the level slowly; a lost body drops it at once.
- **The joints leave the silhouettes.** :func:`joints_off_silhouettes` is the
  fraction of the 15 joints that fall off the foreground in most of the views
  that see them; above ``off_fraction`` the body is somewhere the person is not.

Two low frames in a row, or one off the silhouettes, make the frame *lost*.
Frames where a view sees no foreground at all tell nothing and are left out.
Then :func:`recover` searches the frame again as the first pose was found
(:func:`markerless.initialise.search_pose`): at the person's visual hull, with
the last good pose and the standing and walking poses of the prior, headings all
round, annealing and the limb search, keeping a body that faces within 90° of
the last good one (a person does not turn round between two frames; the
silhouettes barely tell front from back); the found state replaces the estimate
when it scores higher, and the filter starts again from it. A search that finds
nothing better says the track is where the person can best be found; the frames
right after look the same, so the next search waits ``wait`` frames (each search
costs some 10,000 evaluations, a dozen frames of the filter's).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from markerless.body import BodyModel
from markerless.cameras import Rig
from markerless.errors import InputError
from markerless.initialise import InitSettings, PoseSearch, locate_person, search_pose
from markerless.schema import COUNT, FRACTION, NON_NEGATIVE, POSITIVE, check_fields, setting
from markerless.scoring import ScoreFn

__all__ = ["LostDetector", "RecoverySettings", "joints_off_silhouettes", "recover"]


@dataclass(frozen=True)
class RecoverySettings:
    """When a track counts as lost, and how hard the search for the person is."""

    window: int = setting(30, "Frames of the log-likelihood's running level.", COUNT)
    warmup: int = setting(10, "Frames tracked before a track can count as lost.", COUNT)
    spread: float = setting(6.0, "A frame is low below the level by this many robust spreads ...", POSITIVE)
    drop: float = setting(1.0, "... and by at least this many log units.", POSITIVE)
    off_fraction: float = setting(0.5, "Lost when more than this fraction of the joints is off the silhouettes.",
                                  FRACTION)
    wait: int = setting(10, "Frames after a search that found nothing better before the next search (0: a search on "
                        "every lost frame).", NON_NEGATIVE)
    search: InitSettings = field(default_factory=lambda: InitSettings(headings=8, sectors=4, seeds=6, layers=5,
                                                                      particles=200, limb_draws=80, limb_rounds=2))

    def __post_init__(self) -> None:
        check_fields(self)


class LostDetector:
    """The running level of a track's log-likelihood, and whether a frame is lost (module docstring).

    Feed it every frame with :meth:`update`; frames it is told to skip (no
    foreground in a view) neither count nor move the level.
    """

    def __init__(self, settings: RecoverySettings = RecoverySettings()) -> None:
        self.settings = settings
        self.history: list[float] = []
        self.low_run = 0

    def level(self) -> tuple[float, float]:
        """(median, robust spread) of the last ``window`` log-likelihoods."""
        recent = np.asarray(self.history[-self.settings.window:])
        median = float(np.median(recent))
        return median, 1.4826 * float(np.median(np.abs(recent - median)))

    def update(self, log_likelihood: float, off_fraction: float) -> bool:
        """Whether this frame is lost, given its estimate's log-likelihood and joints off the silhouettes."""
        s = self.settings
        if len(self.history) < s.warmup:
            self.history.append(log_likelihood)
            return False
        median, spread = self.level()
        low = log_likelihood < median - max(s.spread * spread, s.drop)
        self.low_run = self.low_run + 1 if low else 0
        lost = self.low_run >= 2 or off_fraction > s.off_fraction
        if not lost:
            self.history.append(log_likelihood)  # a lost frame does not lower the level
        return lost

    def found(self, log_likelihood: float) -> None:
        """The track was found again: the recovered frame starts a new low-free run."""
        self.low_run = 0
        self.history.append(log_likelihood)


def joints_off_silhouettes(rig: Rig, masks: NDArray[np.bool_], joints: NDArray[np.float64]) -> float:
    """The fraction of joints off the foreground in most of the views that see them.

    rig: V cameras; masks (V, H, W) bool; joints (J, 3) world mm -> [0, 1]. A
    joint no view sees counts as off.
    """
    uv = np.rint(rig.project(joints))  # (V, J, 2)
    u, v = uv[..., 0], uv[..., 1]
    W, H = rig.sizes[:, 0, None], rig.sizes[:, 1, None]
    seen = (rig.depth(joints) > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)  # (V, J)
    views = np.arange(len(rig))[:, None]
    on = seen & masks[views, np.where(seen, v, 0).astype(np.intp), np.where(seen, u, 0).astype(np.intp)]
    off = on.sum(axis=0) * 2 <= seen.sum(axis=0)  # (J,) on the foreground in half the views or fewer
    return float(off.mean())


def recover(score: ScoreFn, model: BodyModel, rig: Rig, masks: NDArray[np.bool_], last_good: NDArray[np.float64],
            prior: NDArray[np.float64], rng: np.random.Generator, settings: RecoverySettings = RecoverySettings(),
            frame: int | None = None) -> PoseSearch | None:
    """Search the frame for the person (module docstring); None when the views show no person.

    last_good: (D,) the last state before the track was lost; prior: (P, D)
    root-relative poses (:func:`markerless.initialise.prior_states`).
    """
    try:
        blob = locate_person(rig, masks, settings.search, frame=frame)
    except InputError:
        return None
    pose = np.array(last_good, dtype=np.float64)
    heading = pose[model.dof_index("root_yaw")]
    for name in ("root_tx", "root_ty", "root_tz", "root_yaw"):
        pose[model.dof_index(name)] = 0.0
    facing = np.array([np.cos(heading), np.sin(heading)])  # a person does not turn round between two frames
    return search_pose(score, model, np.vstack([pose[None], prior]), blob.centre, rng, settings.search, facing,
                       heading0=heading)
