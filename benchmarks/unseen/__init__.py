"""The "unseen" evaluation family: people, renderer and rigs the tracker was never tuned on.

The project's own sequences (``markerless.synth``) draw the tracker's own body
model — cones and a rigid torso fitted to the motion — so a tracker matches
its own shapes there. This package renders an evaluation family that the
tracker's model cannot describe exactly, to be kept apart from tuning
(docs/unseen.md):

- :mod:`.bodies` — a person of round cones, ellipsoids and boxes posed by the
  *whole* CMU skeleton (spine chain, clavicles, hands, toes) and its joint
  rotations, with random proportions and clothes; left-right mirroring;
- :mod:`.primitives` — those solids and their exact ray intersections, the z-buffer;
- :mod:`.room` — a hall of its own with boards, bricks, windows and furniture;
- :mod:`.render` — shading, a drifting light, soft floor shadows, the
  cameras' flicker, vignetting, blur and noise;
- :mod:`.textures` — solid noise and patterns;
- :mod:`.rigs` — 3-8 cameras per rig, uneven, at many heights, with lens
  distortion, the first four always in full view of the person;
- :mod:`.sequence` — one spec to one sequence folder (DESIGN.md §4), with
  exact masks kept where the tracker does not look.

``benchmarks/make_unseen.py`` renders the family of ``benchmarks/unseen.toml``
and ``benchmarks/eval_unseen.py`` tracks it. Beside the project's shape letters
(N, D, J, K, P, V, F, H×W; K here counts solids and P rays or pixels), L counts
the body's landmarks and Q bounding points.
"""
