"""The configuration of a tracking run: every setting declared once, and what each stage is given.

:class:`TrackConfig` is the one definition of a ``markerless track`` setting:
its name, type, default, allowed values, help text and command-line option
(:func:`markerless.schema.setting`). Everything else reads it from there:

- the command line's options are generated from it (:mod:`markerless.cli`),
  and ``--set name=value`` reaches the settings without an option of their own;
- ``run.toml`` is written from it and read back through the same checker
  (:meth:`TrackConfig.to_toml`, :meth:`TrackConfig.from_toml`), and so are a
  batch manifest's settings and sweeps (:mod:`markerless.batch`);
- each stage gets its own settings from it by an explicit conversion:
  :func:`filter_settings` (the three filters'), :meth:`TrackConfig.likelihood_settings`
  and :meth:`TrackConfig.observe_params`. A rule that joins settings of the
  run and of a stage lives in its conversion: the limb search runs only with
  ``search_min_views`` views or more, and only with limbs to search (:func:`hpf_settings`).

Adding a setting is one field of :class:`TrackConfig` (with ``before=`` the
value that reproduces how runs went before it existed, if that differs from
its default) and its use in a conversion::

    my_gain: float = setting(1.0, "Hierarchical filter: my gain.", POSITIVE, cli="--my-gain", before=0.0)
    ...
    return HPFSettings(..., my_gain=config.my_gain)        # in hpf_settings

Then ``markerless track --my-gain 2``, ``--set my_gain=2``, ``my_gain = 2`` in
run.toml and ``--sweep my_gain=1,2`` in a batch all work and are checked alike.

The defaults are not the paper's Algorithm 1. They (N = 200 and M = 450,
greedy aggregation, feedback, 3 fine rounds with fine_scale 1.5, A = 0,
noise_scale 1.5, explore 0.4 in the first round, limb_search 0.4, a round of the
compass search on the coarse estimate and 2 after the aggregation, its root steps
holding the limbs' ends, the image's edges inside the silhouette, a 13-pixel
gradient map) were chosen in docs/tuning.md
(``benchmarks/tune.py``); the paper's algorithm is N = 300 and M = 500,
aggregation "paper", feedback false, 1 fine round, fine_scale 1, A = 0.2,
noise_scale 1, explore 0, limb_search 0, descent_rounds 0, coarse_descent_rounds 0,
edge_ksize 5, inner_edges false.
"""

from __future__ import annotations

import tomllib
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

from numpy.typing import ArrayLike

from markerless import __version__
from markerless.errors import InputError, show_value
from markerless.filters import FILTERS, APFSettings, CondensationSettings, Filter, HPFSettings
from markerless.filters.hpf import AGGREGATIONS
from markerless.io.toml_text import toml_string, toml_value
from markerless.likelihood import DEVICES, LIKELIHOODS, LikelihoodSettings
from markerless.observe import ObserveParams
from markerless.recovery import RecoverySettings
from markerless.schema import (
    CAMERA_NAMES,
    COUNT,
    FRACTION,
    NON_NEGATIVE,
    ODD,
    PART_NAMES,
    POSITIVE,
    check_fields,
    choices,
    setting,
    settings_of,
)

if TYPE_CHECKING:
    from markerless.body.model import BodyModel

__all__ = [
    "TrackConfig",
    "apf_settings",
    "check_setting",
    "check_sweep",
    "condensation_settings",
    "filter_settings",
    "hpf_settings",
    "make_filter",
    "parse_assignments",
    "parse_setting",
]

_HPF = "Hierarchical filter: "


@dataclass(frozen=True)
class TrackConfig:
    """Everything that determines a tracking run (written to ``run.toml``); see the module docstring.

    Each field's help text says what it is (``settings_of(TrackConfig)[name].help``,
    or ``markerless track --help``). Every value is checked when a config is
    built, from Python, the command line, ``run.toml`` or a batch manifest
    (:mod:`markerless.schema`): ints are integers, not booleans; floats accept
    integers, are stored as floats and must be finite; names are stored as a
    tuple; and each obeys its rule. ``stop`` is absent (None: to the end) or
    greater than ``start``. A bad value raises :class:`InputError` naming the field.
    """

    filter: str = setting("hpf", "Tracking filter.", choices(FILTERS), cli="--filter")
    coarse: int = setting(200, _HPF + "coarse particles N (paper: 50 or 300).", COUNT, cli="--coarse")
    fine: int = setting(450, _HPF + "fine particles M (paper: 200 or 500).", COUNT, cli="--fine")
    particles: int = setting(1000, "Condensation: particles; APF: particles per layer.", COUNT, cli="--particles")
    layers: int = setting(5, "Annealed particle filter: layers L.", COUNT, cli="--layers")
    aggregation: str = setting(
        "greedy", _HPF + "paper (eq. 8), tree (parents first) or greedy (parents first, kept only if the whole "
        "body scores higher).", choices(AGGREGATIONS), cli="--aggregation")
    likelihood: str = setting("silhouette", "edge-region: the paper's eq. (3); silhouette: eq. (3) + mismatch.",
                              choices(LIKELIHOODS), cli="--likelihood")
    delta_scale: float = setting(1.0, "Factor on the quantisation steps δ.", POSITIVE)
    delta_file: str = setting("", "A TOML file of δ (`markerless learn-delta`; empty: the shipped δ).")
    A: float = setting(0.0, "A in eq. (2) (paper: 0.2).", NON_NEGATIVE, cli="--velocity-gain")
    noise_scale: float = setting(1.5, "B = scale · diag(δ) in eq. (2); 1 is the paper's.", POSITIVE,
                                 cli="--noise-scale")
    fine_scale: float = setting(1.5, "D = scale · diag(δ) in eq. (5) (paper: 1).", POSITIVE, cli="--fine-scale")
    grid_scale: float = setting(1.0, _HPF + "quantisation step = scale · δ (paper: 1).", POSITIVE)
    feedback: bool = setting(True, _HPF + "the estimate joins the next frame's coarse set (paper: no).",
                             cli="--feedback/--no-feedback", before=False)
    fine_rounds: int = setting(3, _HPF + "split M over this many rounds, each around the last round's estimate "
                               "with D shrunk by --fine-shrink (paper: 1).", COUNT, cli="--fine-rounds", before=1)
    fine_shrink: float = setting(0.6, _HPF + "D's factor per fine round.", POSITIVE, cli="--fine-shrink")
    explore: float = setting(0.4, _HPF + "fraction of fine particles with one rotation redrawn within its limits "
                             "(paper: 0).", FRACTION, cli="--explore", before=0.0)
    explore_first: bool = setting(True, _HPF + "only the first fine round explores.",
                                  cli="--explore-first/--explore-every-round", before=False)
    explore_limbs: tuple[str, ...] = setting(
        (), _HPF + "parts whose whole subtree half the exploring particles redraw, checked on the silhouettes, "
        "e.g. l_uarm,r_uarm (default: none).", PART_NAMES, cli="--explore-limbs")
    explore_limb_share: float = setting(0.5, _HPF + "the share of the exploring particles that redraw a whole limb.",
                                        FRACTION)
    search_limbs: tuple[str, ...] = setting(
        ("l_uarm", "r_uarm", "l_thigh", "r_thigh"), _HPF + "parts whose subtrees the limb search redraws after "
        "the first fine round, with 3 views or more (\"\": none).", PART_NAMES, cli="--search-limbs")
    limb_search: float = setting(0.4, _HPF + "fraction of the fine particles spent on the limb search (paper: 0).",
                                 FRACTION, cli="--limb-search", before=0.0)
    search_margin: float = setting(0.5, _HPF + "log-likelihood a limb-search draw must gain to replace the "
                                   "estimate.", NON_NEGATIVE, cli="--search-margin")
    descent_rounds: int = setting(2, _HPF + "rounds of the compass search on the estimate, one degree of freedom "
                                  "at a time, 2D + 1 evaluations each (paper: 0).", NON_NEGATIVE,
                                  cli="--descent-rounds", before=0)
    coarse_descent_rounds: int = setting(1, _HPF + "rounds of the same compass search on the coarse estimate, "
                                         "before the fine level (paper: 0).", NON_NEGATIVE,
                                         cli="--coarse-descent-rounds", before=0)
    descent_hold: bool = setting(True, _HPF + "the compass searches step the root with the limbs' angles that hold "
                                 "the head, wrists and ankles in place (paper: no).",
                                 cli="--descent-hold/--no-descent-hold", before=False)
    search_min_views: int = setting(3, _HPF + "the fewest views with which the limb search runs (with fewer, a "
                                    "wrong limb lies inside every silhouette too often: docs/tuning.md).", COUNT)
    views: tuple[str, ...] = setting((), "Cameras to use, e.g. C1,C2 (default: all).", CAMERA_NAMES, cli="--views")
    seed: int = setting(0, "Random seed; the same seed reproduces the run bit for bit.", NON_NEGATIVE, cli="--seed")
    start: int = setting(0, "First frame.", NON_NEGATIVE, cli="--start")
    stop: int | None = setting(None, "Stop before this frame (default: the end).", cli="--stop")
    body: str = setting("default", "The body model preset.")
    sigma_g: float = setting(LikelihoodSettings.sigma_g, "σ_g of eq. (3), the edge term.", POSITIVE)
    sigma_r: float = setting(LikelihoodSettings.sigma_r, "σ_r of eq. (3), the region term.", POSITIVE)
    sigma_m: float = setting(LikelihoodSettings.sigma_m, "σ of the mismatch term (silhouette likelihood).", POSITIVE)
    n_edge: int = setting(LikelihoodSettings.n_edge, "Edge samples per part, on each contour line.", COUNT)
    n_region: int = setting(LikelihoodSettings.n_region, "Region samples per part.", COUNT)
    n_coverage: int = setting(LikelihoodSettings.n_coverage, "Foreground pixels per view that the mismatch term "
                              "(silhouette likelihood) tests for cover.", COUNT)
    keypoints: bool = setting(False, "Score the projected joints against the 2D keypoints of SEQ/keypoints/<cam>/ "
                              "too (the likelihood's keypoint term; docs/algorithms.md).",
                              cli="--keypoints/--no-keypoints")
    anchor_start: bool = setting(False, "At the start frame, score the states against init_joints.csv's joints "
                                 "projected into the views too, as the keypoint term scores detections: the "
                                 "user's joints are evidence of that frame.", cli="--anchor-start/--no-anchor-start")
    start_as_given: bool = setting(True, "Where init_joints.csv holds the start frame, report the pose it gives "
                                   "there (the body fitted to its joints, init_residuals_mm off them) rather "
                                   "than the filter's first estimate; the filter goes on from its own particles "
                                   "either way.", cli="--start-as-given/--no-start-as-given", before=False)
    sigma_k: float = setting(LikelihoodSettings.sigma_k, "σ_k of the keypoint term, px: the detection error its "
                             "robust penalty treats as small.", POSITIVE)
    keypoint_weight: float = setting(LikelihoodSettings.keypoint_weight, "w of the keypoint term: its weight "
                                     "beside the silhouettes.", POSITIVE)
    sigma_upright: float = setting(LikelihoodSettings.sigma_upright, "σ of a prior that holds the head upright "
                                   "in the world, rad (0: none; docs/algorithms.md).", NON_NEGATIVE)
    edge_ksize: int = setting(ObserveParams.edge_ksize, "The gradient map's Gaussian, odd (paper: 5; 13 tolerates "
                              "the model's shape error, docs/tuning.md).", ODD, before=5)
    inner_edges: bool = setting(True, "Score the outline also against the image's own edges inside the "
                                "silhouette, where the image is decoded (an arm in front of the torso; "
                                "docs/tuning.md).", cli="--inner-edges/--no-inner-edges", before=False)
    background: str = setting(
        "median", "Cameras with neither masks nor a plate: median (a plate learnt from the video, its temporal "
        "median; MOG2 where that is unreliable) or mog (OpenCV's MOG2 from the first frame).",
        choices(("median", "mog")), cli="--background", before="mog")
    background_refine: bool = setting(
        True, "With learnt plates: track once with a quarter of the particles to find the person, and learn the "
        "plates again without the pixels the model covers.", cli="--background-refine/--no-background-refine",
        before=False)
    near_model: float = setting(
        0.1, "Keep only the foreground components that touch the previous frame's estimate, projected and dilated "
        "by this fraction of its height, in each view (0: keep every component).", FRACTION, cli="--near-model",
        before=0.0)
    device: str = setting("cpu", "Where the likelihood runs; cuda needs an NVIDIA GPU and markerless[cuda] (without "
                          "a GPU it warns and runs on the CPU).", choices(DEVICES), cli="--device")
    threads: int = setting(0, "Threads of the numba kernels (0: every core, and one while another program keeps "
                           "them busy: markerless.threads). Results do not depend on it.", NON_NEGATIVE,
                           cli="--threads")
    checkpoint_every: int = setting(25, "Frames between checkpoints.", COUNT, cli="--checkpoint-every")
    recover: bool = setting(True, "Notice a lost track (its log-likelihood far below its running level, or its "
                            "joints off the silhouettes) and search the frame for the person again "
                            "(markerless.recovery).", cli="--recover/--no-recover", before=False)
    recover_wait: int = setting(RecoverySettings.wait, "Frames a lost track waits for its next search after one "
                                "that found nothing better (0: a search on every lost frame).", NON_NEGATIVE, before=0)
    shape_frames: int = setting(10, "Frames tracked first to fit the body's radii to the silhouettes, before the run "
                                "(markerless.shape; 0: the radii scale with the body's size).", NON_NEGATIVE,
                                cli="--shape-frames", before=0)
    shape: str = setting("", "An earlier run's folder whose body radii this run takes (instead of fitting its own).",
                         cli="--shape")
    facing: str = setting("", "Which way the person faces at the start frame, for the first-pose search from the "
                          "images: a camera's name (facing it; names are read first), +x, -x, +y, -y, or a heading in "
                          "degrees (0: +x, 90: +y). Default: from the person's walk, else the silhouettes alone "
                          "(front and back look alike).", cli="--facing")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.stop is not None and self.stop <= self.start:
            raise InputError(f"must be greater than start = {self.start} (or absent: to the end), got {self.stop}",
                             field="stop")

    @property
    def likelihood_settings(self) -> LikelihoodSettings:
        """What the likelihood is given."""
        return LikelihoodSettings(sigma_g=self.sigma_g, sigma_r=self.sigma_r, sigma_m=self.sigma_m,
                                  n_edge=self.n_edge, n_region=self.n_region, n_coverage=self.n_coverage,
                                  sigma_k=self.sigma_k,
                                  keypoint_weight=self.keypoint_weight, sigma_upright=self.sigma_upright)

    @property
    def observe_params(self) -> ObserveParams:
        """What the observation stage is given."""
        return ObserveParams(edge_ksize=self.edge_ksize, inner_edges=self.inner_edges)

    def to_toml(self, sequence: Path) -> str:
        """The ``run.toml`` text: ``[run]`` (version, the sequence folder) and ``[config]`` (every setting)."""
        lines = ["# The run that produced this folder: `markerless track --config run.toml` repeats it.",
                 "[run]", f"version = {toml_string(__version__)}", f"sequence = {toml_string(str(sequence))}", "",
                 "[config]"]
        for f in fields(self):
            value = getattr(self, f.name)
            if value is not None:  # TOML has no null: absent means "None"
                lines.append(f"{f.name} = {toml_value(value)}")
        return "\n".join(lines) + "\n"

    @classmethod
    def from_toml(cls, path: str | Path) -> tuple[TrackConfig, Path | None]:
        """Read ``run.toml``: (config, the sequence it names, if any).

        A setting the file lacks was added after the file was written; it takes
        the value that behaves as the program did before it existed (its
        ``before``), so an old run replays as it ran.

        Raises
        ------
        InputError
            The file cannot be read, is not UTF-8 or not TOML, ``[run]`` or
            ``[config]`` is not a table, or a setting is unknown, of the wrong
            type or out of range; the message names the file and the field
            (``config.coarse``).
        """
        path = Path(path)
        try:
            doc = tomllib.loads(path.read_bytes().decode("utf-8"))
        except OSError as exc:
            raise InputError(f"cannot read run configuration: {exc.strerror or exc}", path=path) from None
        except UnicodeDecodeError as exc:
            raise InputError(f"not UTF-8 text: {exc}", path=path) from None
        except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
            raise InputError(f"not valid TOML: {exc}", path=path) from None
        for table in ("run", "config"):
            value = doc.get(table, {})
            if isinstance(value, list) and all(isinstance(v, dict) for v in value):
                raise InputError(f"expected a [{table}] table, got an array of tables: write [{table}], "
                                 f"not [[{table}]]", path=path, field=table)
            if not isinstance(value, dict):
                raise InputError(f"expected a [{table}] table, got {show_value(value)}", path=path, field=table)
        raw = dict(doc.get("config", {}))
        settings = settings_of(cls)
        unknown = set(raw) - set(settings)
        if unknown:
            raise InputError(f"unknown settings {sorted(unknown)}", path=path, field="config")
        before = {name: s.before for name, s in settings.items() if s.before is not MISSING}
        try:
            config = cls(**{**before, **raw})
        except InputError as exc:
            raise InputError(exc.message, path=path, field=f"config.{exc.field}" if exc.field else "config") from None
        seq = doc.get("run", {}).get("sequence")
        if seq is not None and (not isinstance(seq, str) or not seq):
            raise InputError(f"expected the sequence folder as a string, got {show_value(seq)}", path=path,
                             field="run.sequence")
        return config, None if seq is None else Path(seq)


# --------------------------------------------------------------------------- one setting at a time


def _setting(key: str, path: str | Path | None, field: str | None):
    settings = settings_of(TrackConfig)
    if key not in settings:
        raise InputError(f"unknown setting {key!r}; settings are {sorted(settings)}", path=path, field=field or key)
    return settings[key]


def check_setting(key: str, value, *, path: str | Path | None = None, field: str | None = None):
    """One setting's value from TOML (a run.toml, a batch manifest) or Python, checked and normalised.

    Raises
    ------
    InputError
        Unknown key, or a value of the wrong type or out of range; the message
        names ``path`` and ``field`` (default: the key).
    """
    setting_ = _setting(key, path, field)
    try:
        return setting_.check(value)
    except InputError as exc:
        raise InputError(exc.message, path=path, field=field or key) from None


def parse_setting(key: str, text: str, *, path: str | Path | None = None, field: str | None = None):
    """One setting's value from command-line text (``--set key=text``), checked; see :meth:`Setting.parse`."""
    setting_ = _setting(key, path, field)
    try:
        return setting_.parse(text)
    except InputError as exc:
        raise InputError(exc.message, path=path, field=field or key) from None


def check_sweep(key: str, values, *, path: str | Path | None = None, field: str | None = None) -> tuple:
    """A sweep's values of one setting: a non-empty list, each checked (:func:`check_setting`), none repeated."""
    where = dict(path=path, field=field or key)
    if not isinstance(values, (list, tuple)) or not values:
        raise InputError(f"a sweep needs a non-empty list of values, got {show_value(values)}", **where)
    checked = tuple(check_setting(key, v, **where) for v in values)
    if len(set(checked)) != len(checked):
        raise InputError(f"values repeat in {show_value(values)}", **where)
    return checked


def parse_assignments(items, *, sweep: bool, option: str) -> dict:
    """Parse ``--set key=value`` (``sweep=False``) or ``--sweep key=v1,v2`` (``sweep=True``) options.

    Returns ``{key: value}``, or ``{key: (values...)}`` for sweeps, whose values
    are split at commas or given as a TOML list (``views=[["C1", "C2"], ["C3"]]``).

    Raises
    ------
    InputError
        Not ``KEY=VALUE``, a key given twice, or a bad value; the field names the option.
    """
    out: dict = {}
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise InputError(f"expected KEY=VALUE, got {show_value(item)}", field=option)
        if key in out:
            raise InputError(f"{key} is given twice", field=option)
        at = f"{option} {key}"
        if not sweep:
            out[key] = parse_setting(key, text, field=at)
        elif text.strip().startswith("["):
            try:
                values = tomllib.loads(f"v = {text}")["v"]
            except ValueError as exc:
                raise InputError(f"not a TOML list: {exc}", field=at) from None
            out[key] = check_sweep(key, values, field=at)
        else:
            out[key] = check_sweep(key, [parse_setting(key, t, field=at) for t in text.split(",") if t.strip()],
                                   field=at)
    return out


# --------------------------------------------------------------------------- the filters' settings


def hpf_settings(config: TrackConfig, n_views: int) -> HPFSettings:
    """The hierarchical filter's settings of a run with ``n_views`` cameras.

    The limb search runs only with at least ``search_min_views`` views (with
    fewer, a wrong limb lies inside every silhouette too often: docs/tuning.md)
    and only on limbs named in ``search_limbs`` (none named: no search).
    """
    search = bool(config.search_limbs) and n_views >= config.search_min_views
    return HPFSettings(
        n_coarse=config.coarse, n_fine=config.fine, A=config.A, noise_scale=config.noise_scale,
        grid_scale=config.grid_scale, fine_scale=config.fine_scale, aggregation=config.aggregation,
        fine_rounds=config.fine_rounds, fine_shrink=config.fine_shrink, feedback=config.feedback,
        explore=config.explore, explore_first=config.explore_first, explore_limbs=config.explore_limbs,
        explore_limb_share=config.explore_limb_share, search_limbs=config.search_limbs,
        limb_search=config.limb_search if search else 0.0,
        search_margin=config.search_margin, descent_rounds=config.descent_rounds,
        coarse_descent_rounds=config.coarse_descent_rounds, descent_hold=config.descent_hold,
    )


def condensation_settings(config: TrackConfig, n_views: int) -> CondensationSettings:
    """Condensation's settings of a run (the same for any number of views)."""
    return CondensationSettings(n_particles=config.particles, A=config.A, noise_scale=config.noise_scale)


def apf_settings(config: TrackConfig, n_views: int) -> APFSettings:
    """The annealed particle filter's settings of a run (the same for any number of views)."""
    return APFSettings(n_particles=config.particles, n_layers=config.layers, A=config.A,
                       noise_scale=config.noise_scale)


_FILTER_SETTINGS = {"hpf": hpf_settings, "condensation": condensation_settings, "apf": apf_settings}


def filter_settings(config: TrackConfig, n_views: int) -> HPFSettings | CondensationSettings | APFSettings:
    """The settings of the filter ``config.filter`` names, for a run with ``n_views`` cameras."""
    return _FILTER_SETTINGS[config.filter](config, n_views)


def make_filter(config: TrackConfig, model: BodyModel, delta: ArrayLike | None, n_views: int) -> Filter:
    """The filter of a run: ``FILTERS[config.filter]`` with :func:`filter_settings`.

    Parameters
    ----------
    config:
        The run's configuration.
    model:
        The body model.
    delta:
        ``(D,)`` δ, or ``None`` for the shipped default.
    n_views:
        V, the cameras the run uses.
    """
    cls, _ = FILTERS[config.filter]
    return cls(model, delta, filter_settings(config, n_views))
