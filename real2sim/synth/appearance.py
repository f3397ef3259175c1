"""Procedural textures for the environment (wood, tiles, speckled noise), drawn per scene.

A texture is described by a small tuple (so layouts stay frozen, comparable values) and turned
into pixels only when the MuJoCo spec is built:

    (kind, rgb1, rgb2, repeat, seed)   kind: "wood" | "checker" | "noise"
                                       rgb1, rgb2: (3,) colours in [0, 1]
                                       repeat: texture repeats per metre (MuJoCo texuniform)
                                       seed: int for the texture's own noise

Objects keep plain randomised material colours (specular, shininess); the environment gets
textures so that depth-free cues (colour edges, grain) do not coincide with geometry.
"""

from __future__ import annotations

import numpy as np

TEXTURE_SIZE = 128
KINDS = ("wood", "checker", "noise")


def sample_texture(rng: np.random.Generator, rgba: tuple, kinds: tuple = KINDS) -> tuple:
    """A texture around the base colour ``rgba`` (the second colour a darker/lighter variant)."""
    kind = kinds[int(rng.integers(len(kinds)))]
    base = np.asarray(rgba[:3], np.float64)
    other = np.clip(base * rng.uniform(0.55, 0.85) + rng.normal(0, 0.03, 3), 0, 1)
    if kind == "checker" and rng.random() < 0.5:
        other = np.clip(1.0 - base * rng.uniform(0.6, 1.0), 0, 1)
    repeat = {
        "wood": rng.uniform(1.5, 4.0),
        "checker": rng.uniform(2.0, 6.0),
        "noise": rng.uniform(2.0, 8.0),
    }[kind]
    return (
        kind,
        tuple(float(c) for c in base),
        tuple(float(c) for c in other),
        float(repeat),
        int(rng.integers(2**31)),
    )


def _periodic_noise(rng: np.random.Generator, size: int, sigma: float) -> np.ndarray:
    """(size, size) float32 smooth noise, zero mean, unit std, that tiles seamlessly (FFT blur)."""
    f = np.fft.fftfreq(size)
    g = np.exp(-2 * (np.pi * sigma) ** 2 * (f[:, None] ** 2 + f[None, :] ** 2))
    n = np.real(np.fft.ifft2(np.fft.fft2(rng.normal(0, 1, (size, size))) * g))
    return (n / max(float(n.std()), 1e-9)).astype(np.float32)


def texture_image(texture: tuple, size: int = TEXTURE_SIZE) -> np.ndarray:
    """(size, size, 3) uint8 pixels of a texture tuple (deterministic in its seed)."""
    kind, rgb1, rgb2, _, seed = texture
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if kind == "wood":
        warp = _periodic_noise(rng, size, 10.0)
        rings = 0.5 + 0.5 * np.sin(2 * np.pi * (int(rng.integers(3, 7)) * v + 0.12 * warp))
        grain = _periodic_noise(rng, size, 0.8)
        t = np.clip(0.15 + 0.55 * rings**2 + 0.1 * grain, 0, 1)
    elif kind == "checker":
        n = int(rng.integers(2, 5))
        t = ((np.floor(u * n) + np.floor(v * n)) % 2).astype(np.float32)
        t = np.clip(t + 0.06 * rng.normal(0, 1, (size, size)).astype(np.float32), 0, 1)
    elif kind == "noise":
        t = np.clip(0.5 + 0.2 * _periodic_noise(rng, size, 2.5), 0, 1)
    else:
        raise ValueError(f"unknown texture kind {kind!r}; expected one of {KINDS}")
    img = (1 - t[..., None]) * np.asarray(rgb1, np.float32) + t[..., None] * np.asarray(
        rgb2, np.float32
    )
    return np.clip(np.round(img * 255), 0, 255).astype(np.uint8)
