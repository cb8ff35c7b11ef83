"""The sensor and its processing: vignetting, light gradient, exposure, shot and read noise,
black level, response curve, quantisation and an optional JPEG round trip.

Signal chain (all in normalised units where 1 is the sensor's full scale)::

    irradiance = radiance * vignetting * gradient            (relative, from the scene)
    linear     = exposure * irradiance                       (1 = saturation)
    noisy      = Poisson(linear * full_well_e) / full_well_e + N(0, read_noise)
    encoded    = black_level + (1 - black_level) * response(noisy), clipped to [0, 1]
    output     = round(encoded * max_code) as uint8 / 12-bit in uint16 / uint16, or float32

Image coordinates: pixel centres at integers, x right, y down (OpenCV).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

RESPONSES = ("linear", "srgb", "gamma", "scurve")
OUTPUTS = {"uint8": 255, "uint12": 4095, "uint16": 65535, "float32": 1}


def srgb_oetf(x: np.ndarray) -> np.ndarray:
    """The exact sRGB encoding (IEC 61966-2-1) of linear values in [0, 1]."""
    x = np.asarray(x, np.float64)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(np.maximum(x, 0.0031308), 1 / 2.4) - 0.055)


def gamma_oetf(x: np.ndarray, g: float) -> np.ndarray:
    """Pure power-law encoding ``x ** (1 / g)``."""
    return np.power(np.maximum(np.asarray(x, np.float64), 0.0), 1.0 / g)


def scurve_oetf(x: np.ndarray, contrast: float = 7.0, pivot: float = 0.45, blend: float = 0.6) -> np.ndarray:
    """A filmic S-curve: the sRGB encoding blended with a normalised logistic of it.

    ``(1 - blend) * u + blend * S(u)`` with ``u = srgb(x)`` and ``S`` the logistic of slope
    ``contrast`` around ``pivot`` rescaled so that ``S(0) = 0`` and ``S(1) = 1``: monotonic,
    maps 0 to 0 and 1 to 1, with a toe (flattened shadows) and a shoulder (rolled-off highlights).
    """
    u = srgb_oetf(x)

    def logistic(z: np.ndarray | float) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-contrast * (np.asarray(z) - pivot)))

    lo, hi = logistic(0.0), logistic(1.0)
    return (1 - blend) * u + blend * (logistic(u) - lo) / (hi - lo)


def response(x: np.ndarray, kind: str = "linear", gamma: float = 2.2) -> np.ndarray:
    """Encode linear values ``x`` (float, nominally [0, 1]) with the response ``kind``; values
    below 0 (read noise) are encoded odd-symmetrically so that noise stays zero-mean in the dark."""
    if kind not in RESPONSES:
        raise ValueError(f"unknown response {kind!r}; use one of {', '.join(RESPONSES)}")
    x = np.asarray(x, np.float64)
    if kind == "linear":
        return x
    a = np.abs(x)
    if kind == "srgb":
        y = srgb_oetf(a)
    elif kind == "gamma":
        y = gamma_oetf(a, gamma)
    else:
        y = scurve_oetf(np.minimum(a, 1.0))
    return np.sign(x) * y


def vignetting(
    size: tuple[int, int], f_px: float, strength: float, centre: tuple[float, float]
) -> np.ndarray:
    """Relative illumination (h, w) float32: ``cos^4`` of the field angle raised to ``strength``
    (``(1 + r^2 / f^2)^(-2 strength)``), ``r`` the distance (px) to ``centre`` (x, y)."""
    w, h = size
    x = (np.arange(w, dtype=np.float32) - centre[0]) / f_px
    y = (np.arange(h, dtype=np.float32) - centre[1]) / f_px
    r2 = x[None, :] ** 2 + y[:, None] ** 2
    return np.power(1 + r2, -2.0 * strength).astype(np.float32)


def light_gradient(size: tuple[int, int], strength: float, angle_deg: float) -> np.ndarray:
    """A linear illumination ramp (h, w) float32: ``1 + strength * s`` where ``s`` runs from -1
    to 1 across the image along the direction ``angle_deg`` (0 = towards +x, 90 = towards +y)."""
    w, h = size
    a = np.radians(angle_deg)
    dx, dy = np.cos(a), np.sin(a)
    half = 0.5 * (abs(dx) * (w - 1) + abs(dy) * (h - 1))
    x = np.arange(w, dtype=np.float32) - 0.5 * (w - 1)
    y = np.arange(h, dtype=np.float32) - 0.5 * (h - 1)
    s = (dx * x[None, :] + dy * y[:, None]) / max(half, 1e-9)
    return np.maximum(1 + strength * s, 0.0).astype(np.float32)


@dataclass(frozen=True)
class SensorSettings:
    """The camera's sensor and image processing.

    exposure: linear signal of a reflectance-1 surface under the reference light (1 = full scale).
    full_well_e: electrons at full scale for shot noise (0 = no shot noise).
    read_noise: rms read noise in full-scale units (e.g. 0.002).
    black_level: pedestal of the encoded output, full-scale units.
    response: ``linear``, ``srgb``, ``gamma`` (``gamma``: encoded = linear ** (1/gamma)) or ``scurve``.
    vignetting: strength (1 = the natural cos^4 law, 0 = none); ``vignetting_offset_px`` moves its
        centre away from the principal point (x, y).
    gradient, gradient_angle_deg: a linear light ramp across the image, +-``gradient`` at the edges.
    output: ``uint8``, ``uint12`` (0..4095 in uint16), ``uint16`` or ``float32`` ([0, 1]).
    jpeg_quality: JPEG round trip (greyscale) at this quality; None = none; needs ``uint8``.
    """

    exposure: float = 0.9
    full_well_e: float = 0.0
    read_noise: float = 0.0
    black_level: float = 0.0
    response: str = "linear"
    gamma: float = 2.2
    vignetting: float = 0.0
    vignetting_offset_px: tuple[float, float] = (0.0, 0.0)
    gradient: float = 0.0
    gradient_angle_deg: float = 30.0
    output: str = "uint8"
    jpeg_quality: int | None = None

    def __post_init__(self) -> None:
        if self.response not in RESPONSES:
            raise ValueError(f"unknown response {self.response!r}; use one of {', '.join(RESPONSES)}")
        if self.output not in OUTPUTS:
            raise ValueError(f"unknown output {self.output!r}; use one of {', '.join(OUTPUTS)}")
        if self.jpeg_quality is not None and self.output != "uint8":
            raise ValueError("a JPEG round trip needs output='uint8'")


def illumination_falloff(settings: SensorSettings, size: tuple[int, int], K: np.ndarray) -> np.ndarray | None:
    """Vignetting times light gradient (h, w) float32, or None when both are off."""
    field = None
    if settings.vignetting > 0:
        c = (K[0, 2] + settings.vignetting_offset_px[0], K[1, 2] + settings.vignetting_offset_px[1])
        field = vignetting(size, 0.5 * (K[0, 0] + K[1, 1]), settings.vignetting, c)
    if settings.gradient != 0:
        g = light_gradient(size, settings.gradient, settings.gradient_angle_deg)
        field = g if field is None else field * g
    return field


def expose(irradiance: np.ndarray, settings: SensorSettings, rng: np.random.Generator) -> np.ndarray:
    """Relative irradiance (h, w) to the output image (see the module docstring for the chain)."""
    lin = settings.exposure * np.asarray(irradiance, np.float64)
    if settings.full_well_e > 0:
        lam = np.clip(lin, 0.0, 4.0) * settings.full_well_e
        lin = rng.poisson(lam).astype(np.float64) / settings.full_well_e
    if settings.read_noise > 0:
        lin = lin + rng.normal(0.0, settings.read_noise, lin.shape)
    bl = settings.black_level
    enc = np.clip(bl + (1 - bl) * response(np.minimum(lin, 1.0), settings.response, settings.gamma), 0, 1)
    return quantise(enc, settings.output, settings.jpeg_quality)


def quantise(encoded: np.ndarray, output: str = "uint8", jpeg_quality: int | None = None) -> np.ndarray:
    """Encoded values in [0, 1] to the output type, then the optional JPEG round trip."""
    if output == "float32":
        return np.clip(encoded, 0, 1).astype(np.float32)
    top = OUTPUTS[output]
    img = np.rint(np.clip(encoded, 0, 1) * top).astype(np.uint8 if output == "uint8" else np.uint16)
    if jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return img
