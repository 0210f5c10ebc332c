"""Configuration of the YCB generator (seed 001): objects, textures, camera, lights,
scenes, physics. Defaults follow Mak's thesis (``001_3a30fc69cbf3b219.txt``); the section
of each is cited in its field's docstring."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from clutterkit.camera import PinholeCamera
from clutterkit.errors import UserError
from clutterkit.synth.grasp_labels import LabelConfig
from clutterkit.synth.gripper import GripperConfig
from clutterkit.synth.textures import THESIS_TEXTURE_COUNT
from clutterkit.synth.ycb_objects import BY_NAME, OBJECT_NAMES


@dataclass
class ObjectsConfig:
    """Which meshes to use."""

    root: str | None = None
    """Folder of real YCB meshes: the PyBullet layout (``Ycb<Name>/model.urdf``, e.g.
    ``pybullet-object-models/pybullet_object_models/ycb_objects``) or the official one
    (``<id>_<name>/google_16k/textured.obj``); None: the built-in stand-ins."""
    names: list[str] = field(default_factory=lambda: list(OBJECT_NAMES))
    """Objects that appear (Table 4.1 names); categories stay the 16 of Table 4.1."""


@dataclass
class TexturesConfig:
    """The background texture bank (§3.1.2)."""

    root: str | None = None
    """Folder of texture images (VisTex or any); None: the built-in procedural bank."""
    count: int = field(default=THESIS_TEXTURE_COUNT, metadata={"min": 1})
    """Size of the procedural bank (§3.1.2: 252 textures)."""


@dataclass
class CameraConfig(PinholeCamera):
    """The fixed overhead RGB-D camera (§4.1: an RGB-D camera aimed at the workspace).

    Image size and intrinsics as :class:`~clutterkit.camera.PinholeCamera`: 640×480
    (the issue default; 448×448 / 224×224 crops are model inputs), f = 615 px
    (RealSense-like, 55° horizontal field of view at 640 px), principal point at the image
    centre (W − 1) / 2, (H − 1) / 2 (OpenCV pixel centres)."""

    distance: float = field(default=0.75, metadata={"min": 0.05})
    """Camera height above the table top in metres (the §4.4 scenarios)."""
    single_distance: float = field(default=0.45, metadata={"min": 0.05})
    """Camera height for ``scenes: single``, closer so one object fills more of the view."""
    jitter_xy: float = field(default=0.02, metadata={"min": 0.0})
    """Uniform ± jitter of the camera position over the table, metres."""
    jitter_distance: float = field(default=0.05, metadata={"min": 0.0})
    """Uniform ± jitter of the camera height, metres."""
    tilt_deg: float = field(default=6.0, metadata={"min": 0.0, "max": 90.0})
    """Largest tilt of the optical axis away from straight down, degrees."""
    roll_deg: float = field(default=180.0, metadata={"min": 0.0, "max": 180.0})
    """Largest roll about the optical axis, degrees (180: any)."""


@dataclass
class LightsConfig:
    """Randomised lighting (issue §2: count, direction, intensity, colour)."""

    count: tuple[int, int] = (1, 3)
    """Inclusive range of the number of directional lights."""
    intensity: tuple[float, float] = (1.0, 3.0)
    """Per-light intensity range (pyrender units, W/m²)."""
    elevation_deg: tuple[float, float] = (35.0, 90.0)
    """Light elevation above the table, degrees (90: from straight above)."""
    color_jitter: float = field(default=0.15, metadata={"min": 0.0, "max": 1.0})
    """Each RGB channel of a light's colour is 1 − U(0, color_jitter)."""
    ambient: tuple[float, float] = (0.15, 0.35)
    """Ambient light level range."""


@dataclass
class SceneConfig:
    """Object counts and layout of the §4.4 scenarios."""

    isolated_objects: int = 4
    """Isolated: target + 3 others at fixed spots (§4.4.1)."""
    packed_objects: int = 5
    """Packed: target + 4 others, pushed together (§4.4.2)."""
    piled_objects: int = 6
    """Piled: target + 5 dropped on it in a temporary box (§4.4.3)."""
    cluttered_objects: int = 15
    """Cluttered: target + 14 dropped in a temporary box (§4.4.4)."""
    spot_spacing: tuple[float, float] = (0.34, 0.24)
    """Isolated: distance between the four spots along x and y, metres."""
    pile_box: float = field(default=0.20, metadata={"min": 0.05})
    """Piled: inner side of the temporary box, metres (Fig. A.1)."""
    clutter_box: float = field(default=0.26, metadata={"min": 0.05})
    """Cluttered: inner side of the temporary box, metres."""
    box_height: float = field(default=0.15, metadata={"min": 0.0})
    """Height of the temporary box's walls, metres."""
    pack_ring: float = field(default=0.16, metadata={"min": 0.0})
    """Packed: radius of the ring the others start on before being pushed together, metres."""
    distractors: int = field(default=0, metadata={"min": 0})
    """Up to this many unannotated primitives (boxes, spheres, cylinders) per image."""


@dataclass
class PhysicsConfig:
    """pybullet settling (synth/physics.py)."""

    max_settle_steps: int = field(default=1200, metadata={"min": 0})
    """Most steps per settling phase (240 Hz)."""
    steps_per_wave: int = field(default=60, metadata={"min": 0})
    """Steps after each wave of dropped bodies."""
    bodies_per_wave: int = field(default=5, metadata={"min": 1})
    """Bodies dropped per wave in piled/cluttered scenes (5: a pile's others in one wave, a
    clutter's 14 in three; 3 before issue 30, whose five waves of a clutter took 40 % more
    physics time for the same scene statistics, benchmarks/synth_ycb.py)."""
    push_steps: int = field(default=150, metadata={"min": 0})
    """Packed: steps during which the objects are pushed towards the centre."""
    friction: float = field(default=0.8, metadata={"min": 0.0})
    """Lateral friction coefficient of the objects (real PyBullet models: their URDF's)."""
    rolling_friction: float = field(default=0.02, metadata={"min": 0.0})
    """Rolling and spinning friction (keeps cans and balls from rolling out of view)."""
    solver_iterations: int = field(default=15, metadata={"min": 1})
    """pybullet constraint solver iterations per step."""
    settle_speed: float = field(default=0.01, metadata={"min": 0.0})
    """A pile rests when every object moves slower than this, m/s."""
    settle_spin: float = field(default=0.15, metadata={"min": 0.0})
    """… and turns slower than this, rad/s."""
    compound: bool = True
    """A real model's convex pieces (V-HACD) are one body with one compound shape; False:
    one fixed link per piece, the older and slower way
    (:attr:`clutterkit.synth.physics.SettleOptions.compound`)."""


@dataclass
class GraspsConfig(LabelConfig):
    """Grasp labels from simulated trials (:func:`clutterkit.synth.grasp_labels.scene_grasps`), written
    per annotation as ``grasps`` (``[[cx, cy, w, h, theta_deg], ...]``, pixels of the image,
    :mod:`clutterkit.grasp.rects`' convention). The candidate and test settings are
    :class:`~clutterkit.synth.grasp_labels.LabelConfig`'s: ``samples`` points per object, ``yaws``
    closing directions per point, at most ``tests`` candidates tested per object."""

    enabled: bool = False
    """Run the grasp tests (seconds per image) and write ``grasps`` in every annotation."""
    gripper: GripperConfig = field(default_factory=GripperConfig)
    """The simulated parallel-jaw gripper (``finger_width`` is the rectangles' ``h``)."""


@dataclass
class YcbConfig:
    """``clutterkit synth ycb``: YCB objects of seed 001 over plain or textured backgrounds."""

    scenes: Literal["single", "isolated", "packed", "piled", "cluttered"] = "single"
    """Scene type: the §3.1.2 training set (single) or a §4.4 scenario."""
    background: Literal["plain", "textured"] = "plain"
    """plain: the thesis's standard set; textured: its domain-randomised set (§3.1.2)."""
    plain_color: tuple[int, int, int] = field(default=(128, 128, 128), metadata={"min": 0, "max": 255})
    """RGB of the plain background."""
    per_object: int | None = None
    """single: images per object; when set, --num must be 16 × per_object (§3.1.2: 100)."""
    objects: ObjectsConfig = field(default_factory=ObjectsConfig)
    """Meshes (real YCB or stand-ins)."""
    textures: TexturesConfig = field(default_factory=TexturesConfig)
    """Background texture bank."""
    camera: CameraConfig = field(default_factory=CameraConfig)
    """Overhead camera."""
    lights: LightsConfig = field(default_factory=LightsConfig)
    """Randomised lights."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    """Scenario layout."""
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    """Settling."""
    grasps: GraspsConfig = field(default_factory=GraspsConfig)
    """Grasp labels from simulated trials (off by default)."""
    splits: tuple[float, float, float] = (8.0, 1.0, 1.0)
    """train:val:test ratios."""

    def check(self) -> None:
        unknown = [n for n in self.objects.names if n not in BY_NAME]
        if unknown:
            raise UserError(f"objects.names: unknown object(s) {unknown}; valid: {', '.join(OBJECT_NAMES)}")
        if not self.objects.names:
            raise UserError("objects.names: empty; name at least one object of Table 4.1")
        if len(set(self.objects.names)) != len(self.objects.names):
            raise UserError("objects.names: an object is listed twice")
        if self.per_object is not None and self.per_object < 1:
            raise UserError(f"per_object {self.per_object}: need at least 1 (or null)")
        for key in ("isolated_objects", "packed_objects", "piled_objects", "cluttered_objects"):
            if getattr(self.scene, key) < 1:
                raise UserError(f"scene.{key}: need at least 1 object")
        if self.scene.isolated_objects > 4:
            raise UserError("scene.isolated_objects: at most 4 (one per fixed spot, §4.4.1)")
        if self.lights.count[0] < 1 or self.lights.count[1] < self.lights.count[0]:
            raise UserError(f"lights.count {list(self.lights.count)}: need 1 <= low <= high")

    def objects_in(self, scenes: str) -> int:
        """Number of objects in one image of scene type ``scenes``."""
        if scenes == "single":
            return 1
        return min(getattr(self.scene, f"{scenes}_objects"), len(self.objects.names))
