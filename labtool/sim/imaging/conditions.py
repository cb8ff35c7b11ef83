"""Imaging conditions: print, optics, sensor and scene settings bundled, with named presets.

Every preset but ``ideal`` starts from ``linear`` (linear response, Gaussian PSF of 0.7 px,
shot and read noise, 8-bit output, a plain textured desk) and changes one thing, except the
combined ``webcam`` and ``desk`` presets. The pattern's style is not a condition: it is the
layout's choice.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from .optics import PSF
from .printing import PrintSettings
from .scene import SceneSettings
from .sensor import SensorSettings


@dataclass(frozen=True)
class ImagingConditions:
    """How a view is imaged.

    name: a label (the preset's name).
    printing, psf, sensor, scene: the stages' settings.
    supersampling: sub-samples per pixel along each axis (pixel area integration).
    scene_seed: when set, the printed sheet, desk, decoys, occluder and lamp are drawn from this
        seed instead of from the caller's generator, so they stay fixed across view seeds.
    """

    name: str = "custom"
    printing: PrintSettings = field(default_factory=PrintSettings)
    psf: PSF = field(default_factory=PSF)
    sensor: SensorSettings = field(default_factory=SensorSettings)
    scene: SceneSettings = field(default_factory=SceneSettings)
    supersampling: int = 3
    scene_seed: int | None = None

    def __post_init__(self) -> None:
        if self.supersampling < 1:
            raise ValueError(f"supersampling must be >= 1, got {self.supersampling}")

    def with_(self, name: str | None = None, **stages: object) -> ImagingConditions:
        """A copy with some stage settings replaced, e.g. ``c.with_(psf=PSF("gaussian", 1.0))``;
        a stage given as a dict updates only those fields of that stage."""
        changes: dict = {}
        for key, value in stages.items():
            changes[key] = replace(getattr(self, key), **value) if isinstance(value, dict) else value
        return replace(self, name=name or self.name, **changes)


NOISE = {"full_well_e": 12000.0, "read_noise": 0.002}

IDEAL = ImagingConditions(
    name="ideal",
    psf=PSF("none"),
    sensor=SensorSettings(response="linear", output="uint16"),
    scene=SceneSettings(desk_texture=0.0),
)

LINEAR = ImagingConditions(
    name="linear",
    psf=PSF("gaussian", sigma_px=0.7),
    sensor=SensorSettings(response="linear", **NOISE),
)


def _variant(name: str, **stages: object) -> ImagingConditions:
    return LINEAR.with_(name, **stages)


CONDITIONS: dict[str, ImagingConditions] = {
    "ideal": IDEAL,
    "linear": LINEAR,
    "srgb": _variant("srgb", sensor={"response": "srgb"}),
    "gamma1.8": _variant("gamma1.8", sensor={"response": "gamma", "gamma": 1.8}),
    "gamma2.4": _variant("gamma2.4", sensor={"response": "gamma", "gamma": 2.4}),
    "scurve": _variant("scurve", sensor={"response": "scurve"}),
    "blur1.5": _variant("blur1.5", psf=PSF("gaussian", sigma_px=1.5)),
    "defocus2": _variant("defocus2", psf=PSF("defocus", radius_px=2.0)),
    "motion5": _variant("motion5", psf=PSF("motion", length_px=5.0, angle_deg=30.0)),
    "lens-asym": _variant("lens-asym", psf=PSF("lens", sigma_px=0.9, asymmetry=0.6, angle_deg=35.0)),
    "vignette": _variant("vignette", sensor={"vignetting": 1.0, "vignetting_offset_px": (40.0, -25.0)}),
    "gradient": _variant("gradient", sensor={"gradient": 0.35, "gradient_angle_deg": 30.0}),
    "shading": _variant("shading", scene={"shading": 0.6}),
    "jpeg60": _variant("jpeg60", sensor={"jpeg_quality": 60}),
    "jpeg90": _variant("jpeg90", sensor={"jpeg_quality": 90}),
    "ink+0.15": _variant("ink+0.15", printing={"ink_spread_mm": 0.15}),
    "ink-0.15": _variant("ink-0.15", printing={"ink_spread_mm": -0.15}),
    "ink+0.1": _variant("ink+0.1", printing={"ink_spread_mm": 0.1}),
    "ink-feed0.1": _variant("ink-feed0.1", printing={"ink_spread_feed_mm": 0.1}),
    "print-blur": _variant("print-blur", printing={"print_blur_mm": 0.1}),
    "texture": _variant("texture", printing={"paper_texture": 0.03, "toner_variation": 0.15}),
    "decoys": _variant("decoys", scene={"decoys": True}),
    "bit12": _variant("bit12", sensor={"output": "uint12"}),
    "black-level": _variant("black-level", sensor={"output": "uint12", "black_level": 256 / 4095}),
    "bit16": _variant("bit16", sensor={"output": "uint16"}),
    "float": _variant("float", sensor={"output": "float32"}),
    "occluded": _variant("occluded", scene={"occluder": "bright"}),
    "occluded-dark": _variant("occluded-dark", scene={"occluder": "dark"}),
    "desk": _variant("desk", scene={"decoys": True, "shading": 0.5, "desk_texture": 0.2}),
    "webcam": _variant(
        "webcam",
        printing={"paper_texture": 0.02, "toner_variation": 0.1, "ink_spread_mm": 0.05},
        psf=PSF("gaussian", sigma_px=1.0),
        sensor={
            "response": "srgb",
            "vignetting": 0.8,
            "jpeg_quality": 85,
            "full_well_e": 4000.0,
            "read_noise": 0.004,
            "exposure": 0.8,
        },
        scene={"decoys": True, "shading": 0.4},
    ),
}
