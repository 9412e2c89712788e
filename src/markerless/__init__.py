"""markerless: model-based markerless 3D human motion capture by particle filtering.

The flagship tracker is the two-level (coarse-to-fine) hierarchical particle
filter of Dong & DeSouza; Condensation and the annealed particle filter ship
beside it as baselines.

Shape letters used throughout the package (docstrings and comments):

====  ==========================================================
N     particles (or any batch of states)
D     degrees of freedom of the body model (length of a state)
J     joints (15 evaluation joints unless stated otherwise)
K     body parts
P     sample points (per part, or in all)
V     views (cameras)
Q     people detected in one image (2D keypoints)
B     keypoints of a detector's layout (25 for OpenPose BODY_25, ...)
F     frames
H×W   image height × width in pixels
====  ==========================================================
"""

__version__ = "0.1.0"
