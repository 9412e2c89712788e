"""Procedural textures: solid noise and a few woven, painted and built patterns.

Everything here maps points (P, 3) or plane coordinates (P,) to tones (P,), as
whole arrays. The room (:mod:`.room`) textures its floor, walls and furniture
in world coordinates; a person's clothes (:mod:`.render`) are textured in each
solid's own frame, so the pattern moves with the limb that wears it.

:class:`SolidNoise` is a sum of plane waves with random directions, wave
lengths and phases, ``n(X) = Σ a_i sin(k_i · X + φ_i) / √(Σ a_i² / 2)``: smooth,
band-limited (no aliasing at the wave lengths chosen), of unit variance, and
defined everywhere in space without a lattice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SolidNoise:
    """Band-limited 3D noise: wave vectors k (n, 3) rad/mm, phases (n,), amplitudes (n,)."""

    k: np.ndarray
    phase: np.ndarray
    amp: np.ndarray

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """Noise at points (P, 3) mm: (P,), zero mean, unit variance over space."""
        waves = np.sin(np.asarray(X, float) @ self.k.T + self.phase)          # (P, n)
        return waves @ self.amp / np.sqrt(0.5 * np.sum(self.amp ** 2))


def random_noise(rng: np.random.Generator, wavelengths: tuple[float, float], n: int = 8,
                 flat: bool = False) -> SolidNoise:
    """Noise with ``n`` waves of wave lengths log-uniform in ``wavelengths`` (mm), amplitude ∝ wave length.

    flat: waves in the x-y plane only (for textures read on a plane's two coordinates).
    """
    direction = rng.standard_normal((n, 3))
    if flat:
        direction[:, 2] = 0.0
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    lam = np.exp(rng.uniform(np.log(wavelengths[0]), np.log(wavelengths[1]), n))
    return SolidNoise(direction * (2 * np.pi / lam)[:, None], rng.uniform(0, 2 * np.pi, n), lam / lam.max())


def smooth_square(x: np.ndarray, duty: float = 0.5, soft: float = 0.08) -> np.ndarray:
    """A square wave of period 1 in [0, 1] with softened edges (``soft`` of a period): 1 on the first ``duty``."""
    f = np.mod(x, 1.0)
    rise = np.clip(f / soft, 0, 1)
    fall = np.clip((duty - f) / soft + 1, 0, 1)
    return np.minimum(rise, fall)


def hash01(*ints: np.ndarray) -> np.ndarray:
    """A deterministic pseudo-random value in [0, 1) per integer tuple (cell indices): same shape as inputs."""
    h = np.zeros(np.broadcast(*ints).shape, np.uint64)
    for i, v in enumerate(ints):
        h ^= (np.asarray(v).astype(np.int64).astype(np.uint64) + np.uint64(0x9E3779B97F4A7C15 * (i + 1) % 2**64))
        h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        h ^= h >> np.uint64(31)
    return (h >> np.uint64(11)).astype(np.float64) / float(2**53)


def bricks(u: np.ndarray, v: np.ndarray, length: float = 225.0, height: float = 75.0,
           mortar: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Running-bond brickwork on plane coordinates u (along), v (up) mm: (is mortar (P,) bool, per-brick value in [0, 1))."""
    row = np.floor(v / height)
    shifted = u + 0.5 * length * (row % 2)
    col = np.floor(shifted / length)
    joint = (np.mod(v, height) < mortar) | (np.mod(shifted, length) < mortar)
    return joint, hash01(row, col)


def planks(u: np.ndarray, v: np.ndarray, width: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Floor boards along u, ``width`` mm wide, ending every ``length`` mm with a per-board stagger:
    (is a gap (P,) bool, per-board value in [0, 1))."""
    board = np.floor(v / width)
    stagger = hash01(board, np.zeros_like(board)) * length
    piece = np.floor((u + stagger) / length)
    gap = (np.mod(v, width) < 4.0) | (np.mod(u + stagger, length) < 4.0)
    return gap, hash01(board, piece)
