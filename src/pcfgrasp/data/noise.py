"""Depth-image noise for simulated views.

Two models, each a small frozen dataclass of parameters plus one function:

- :class:`GaussianNoise` (the default, METHOD.md section 3, as in Contact-GraspNet): independent
  ``N(0, sigma)`` per valid pixel, clipped to ``+-clip``, added to the depth.
- :class:`SensorNoise`: a heavier structured-light-camera-like model in the spirit of the simulated
  camera noise of Dex-Net 2.0 and GIGA: one multiplicative Gamma-distributed depth scale per image,
  spatially correlated additive noise (a coarse Gaussian field upsampled bilinearly to the image), white
  per-pixel noise, and dropout (pixels at depth discontinuities and a few random pixels become 0).

Conventions: depth images are (H, W) in metres; a pixel is *valid* when its depth is finite and > 0.
Invalid pixels are never changed (0 stays 0, NaN stays NaN); noise can only remove valid pixels (dropout),
never create new ones. Valid pixels stay positive. All randomness comes from the NumPy Generator (or seed)
passed in, so the same seed gives byte-identical output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from pcfgrasp.validation import check_number

__all__ = ["GaussianNoise", "NoiseModel", "SensorNoise", "add_depth_noise", "gaussian_noise", "sensor_noise"]

_MIN_DEPTH = 1e-6  # valid pixels never fall to 0 or below through additive noise


def _check_nonneg(value: float, name: str) -> None:
    check_number(value, name, 0.0, what="a non-negative number")


def _check_prob(value: float, name: str) -> None:
    check_number(value, name, 0.0, 1.0, "a probability in [0, 1]")


@dataclass(frozen=True)
class GaussianNoise:
    """Independent Gaussian depth noise (the paper's and Contact-GraspNet's model).

    Attributes:
        sigma: standard deviation in metres before clipping (default 0.001).
        clip: the noise is clipped to ``[-clip, clip]`` metres (default 0.005).
    """

    sigma: float = 0.001
    clip: float = 0.005

    def __post_init__(self) -> None:
        _check_nonneg(self.sigma, "sigma")
        _check_nonneg(self.clip, "clip")


@dataclass(frozen=True)
class SensorNoise:
    """Structured, sensor-like depth noise.

    Applied in this order to the valid pixels:

    1. ``depth *= s`` with one ``s ~ Gamma(shape=gamma_shape, scale=1/gamma_shape)`` per image (mean 1,
       standard deviation ``1/sqrt(gamma_shape)``): a global depth-scale error. ``gamma_shape = 0`` turns
       it off.
    2. ``+ field``: a Gaussian field with standard deviation ``field_sigma`` metres drawn on a grid
       ``field_scale`` times coarser than the image and upsampled bilinearly, so that the noise is
       correlated over about ``field_scale`` pixels (smooth bumps and waves on surfaces).
    3. ``+ N(0, pixel_sigma)`` per pixel, clipped to ``+-pixel_clip``.
    4. Dropout to 0: a valid pixel whose depth differs from a 4-neighbour's by more than
       ``edge_threshold`` metres, or that borders an invalid pixel, is an edge pixel and drops with
       probability ``edge_dropout``; any valid pixel drops with probability ``random_dropout``.

    Attributes:
        gamma_shape: shape k of the per-image multiplicative Gamma noise (default 1e5: a scale error of
            standard deviation 0.32 %, about 3 mm at 1 m). Until 2026-12-16 the default was 1000, i.e.
            3.2 % (3 cm at 1 m, not the 3 mm its description said): the simulated cell's whole scene was
            off by centimetres per image (``docs/sim/oracle.md``).
        field_sigma: standard deviation of the correlated additive field, metres (default 0.002).
        field_scale: correlation length in pixels; the field is drawn on a ceil(H / s) x ceil(W / s) grid
            (default 8).
        pixel_sigma: white per-pixel noise, metres (default 0.001).
        pixel_clip: clip of the white noise, metres (default 0.005).
        edge_threshold: depth jump in metres that marks an edge pixel (default 0.01).
        edge_dropout: probability that an edge pixel is dropped (default 0.5).
        random_dropout: probability that any valid pixel is dropped (default 0.002).
    """

    gamma_shape: float = 100_000.0
    field_sigma: float = 0.002
    field_scale: float = 8.0
    pixel_sigma: float = 0.001
    pixel_clip: float = 0.005
    edge_threshold: float = 0.01
    edge_dropout: float = 0.5
    random_dropout: float = 0.002

    def __post_init__(self) -> None:
        for key in ("gamma_shape", "field_sigma", "pixel_sigma", "pixel_clip"):
            _check_nonneg(getattr(self, key), key)
        if not np.isfinite(self.field_scale) or self.field_scale < 1:
            raise ValueError(f"field_scale: expected a number >= 1 (pixels), got {self.field_scale}")
        if not np.isfinite(self.edge_threshold) or self.edge_threshold <= 0:
            raise ValueError(
                f"edge_threshold: expected a positive depth jump in metres, got {self.edge_threshold}"
            )
        _check_prob(self.edge_dropout, "edge_dropout")
        _check_prob(self.random_dropout, "random_dropout")


#: Any noise model accepted by :func:`add_depth_noise` (``None`` = no noise).
NoiseModel = GaussianNoise | SensorNoise | None


def _prepare(
    depth: np.ndarray, rng: np.random.Generator | int | None
) -> tuple[np.ndarray, np.ndarray, np.random.Generator]:
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ValueError(f"depth: expected an (H, W) image, got shape {d.shape}")
    if d.dtype.kind != "f":
        raise ValueError(f"depth: expected a floating-point image in metres, got dtype {d.dtype}")
    if isinstance(rng, np.random.Generator):
        gen = rng
    elif rng is None or (isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and rng >= 0):
        gen = np.random.default_rng(rng)
    else:
        raise ValueError(f"rng: expected a numpy Generator or a non-negative integer seed, got {rng!r}")
    valid = np.isfinite(d) & (d > 0)
    return d, valid, gen


def gaussian_noise(
    depth: np.ndarray, rng: np.random.Generator | int | None, params: GaussianNoise = GaussianNoise()
) -> np.ndarray:
    """Add clipped independent Gaussian noise to the valid pixels of a depth image.

    Args:
        depth: (H, W) float depth in metres (0 or NaN = invalid).
        rng: NumPy Generator or seed.
        params: the model parameters.

    Returns:
        (H, W) noisy depth with the input's dtype; invalid pixels unchanged.
    """
    d, valid, gen = _prepare(depth, rng)
    noise = np.clip(gen.normal(0.0, params.sigma, size=d.shape), -params.clip, params.clip)
    out = d.astype(np.float64, copy=True)
    out[valid] = np.maximum(out[valid] + noise[valid], _MIN_DEPTH)
    return out.astype(d.dtype)


def _upsampled_field(
    shape: tuple[int, int], scale: float, sigma: float, gen: np.random.Generator
) -> np.ndarray:
    h, w = shape
    gh, gw = max(2, int(np.ceil(h / scale)) + 1), max(2, int(np.ceil(w / scale)) + 1)
    coarse = gen.normal(0.0, sigma, size=(gh, gw))
    rows = np.linspace(0, gh - 1, h)
    cols = np.linspace(0, gw - 1, w)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    return ndimage.map_coordinates(coarse, [rr, cc], order=1, mode="nearest")


def _edge_pixels(d: np.ndarray, valid: np.ndarray, threshold: float) -> np.ndarray:
    z = np.where(valid, d, np.nan)
    edge = np.zeros(d.shape, dtype=bool)
    for axis in (0, 1):
        diff = np.abs(np.diff(z, axis=axis))
        jump = ~(diff <= threshold)  # NaN (an invalid neighbour) counts as a jump
        lo = [slice(None), slice(None)]
        hi = [slice(None), slice(None)]
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        edge[tuple(lo)] |= jump
        edge[tuple(hi)] |= jump
    return edge & valid


def sensor_noise(
    depth: np.ndarray, rng: np.random.Generator | int | None, params: SensorNoise = SensorNoise()
) -> np.ndarray:
    """Apply :class:`SensorNoise` to a depth image.

    Args:
        depth: (H, W) float depth in metres (0 or NaN = invalid).
        rng: NumPy Generator or seed.
        params: the model parameters.

    Returns:
        (H, W) noisy depth with the input's dtype; invalid pixels unchanged, dropped pixels 0.
    """
    d, valid, gen = _prepare(depth, rng)
    out = d.astype(np.float64, copy=True)
    scale = gen.gamma(params.gamma_shape, 1.0 / params.gamma_shape) if params.gamma_shape > 0 else 1.0
    field = _upsampled_field(d.shape, params.field_scale, params.field_sigma, gen)
    white = np.clip(gen.normal(0.0, params.pixel_sigma, size=d.shape), -params.pixel_clip, params.pixel_clip)
    drop_edge = gen.random(d.shape) < params.edge_dropout
    drop_any = gen.random(d.shape) < params.random_dropout
    edge = _edge_pixels(d, valid, params.edge_threshold)
    out[valid] = np.maximum(out[valid] * scale + field[valid] + white[valid], _MIN_DEPTH)
    out[valid & ((edge & drop_edge) | drop_any)] = 0.0
    return out.astype(d.dtype)


def add_depth_noise(
    depth: np.ndarray, rng: np.random.Generator | int | None, model: NoiseModel = GaussianNoise()
) -> np.ndarray:
    """Apply a noise model (``None`` returns a copy of ``depth``).

    Args:
        depth: (H, W) float depth in metres.
        rng: NumPy Generator or seed.
        model: :class:`GaussianNoise` (default), :class:`SensorNoise` or ``None``.

    Returns:
        (H, W) noisy depth, same dtype.
    """
    if model is None:
        d, _, _ = _prepare(depth, rng)
        return d.copy()
    if isinstance(model, GaussianNoise):
        return gaussian_noise(depth, rng, model)
    if isinstance(model, SensorNoise):
        return sensor_noise(depth, rng, model)
    raise ValueError(f"model: expected GaussianNoise, SensorNoise or None, got {type(model).__name__}")
