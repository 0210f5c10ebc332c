"""The 16 YCB objects of seed 001 (Table 4.1) and their built-in stand-in meshes.

Seed ``001_3a30fc69cbf3b219.txt`` (Mak's thesis), Table 4.1: the objects, their category
ids (1–16) and background (17, stuff). Without real meshes (``objects.root``, see
:mod:`clutterkit.synth.ycb_meshes`) every object is a *stand-in*: a procedural mesh with the
object's real size, dominant colours and markings. Stand-ins are told apart by shape and
appearance, but they are not the YCB scans; the card says so.

Object dimensions of the stand-ins (bounding box in the object frame, millimetres; the
sizes follow the YCB object set's published dimensions, Calli et al. 2015, for the boxes,
cans and fruit, and the extents of the YCB scans for the tools — approximate where noted):

=====  ==============  =====================  ======  ===========================================
 id    object          x × y × z (mm)         mass g  stand-in shape and markings
=====  ==============  =====================  ======  ===========================================
  1    Banana          190 × 60 × 36          66      curved tapered body, yellow, brown tips
  2    ChipsCan        75 × 75 × 250          205     tall cylinder, red label, face logo, lid
  3    CrackerBox      60 × 158 × 210         411     box, red, yellow band, white logo
  4    FoamBrick       75 × 50 × 50           28      box, speckled red-orange foam
  5    GelatinBox      85 × 73 × 28           97      flat box, red, white band, blue logo
  6    Hammer          330 × 130 × 32 (appr.) 665     handle with black grip, steel head + claw
  7    MasterChefCan   102 × 102 × 139        414     wide cylinder, blue label, gold lids
  8    MediumClamp     90 × 115 × 27 (appr.)  59      C-shaped clamp, orange, black pads
  9    MustardBottle   50 × 85 × 175          603     oval bottle, yellow, red cap, label
 10    Pear            66 × 66 × 100          49      pear body, yellow-green, brown stem
 11    PottedMeatCan   97 × 50 × 82           370     box can, blue, yellow band, silver lid
 12    PowerDrill      185 × 187 × 57 (appr.) 895     barrel, chuck, handle, battery; yellow/black
 13    Scissors        200 × 87 × 14          82      two steel blades, two red handle rings
 14    Strawberry      44 × 44 × 55           18      red cone with seeds, green calyx
 15    TennisBall      65 × 65 × 65           58      yellow-green sphere, white seam
 16    TomatoSoupCan   66 × 66 × 101          349     cylinder, red top / white bottom, medallion
=====  ==============  =====================  ======  ===========================================

Stand-ins are bounding-box centred, vertex-coloured (uint8 RGBA), in metres.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh

from clutterkit.synth.bodies import hull_vertices

# ----------------------------------------------------------------------------- object table


@dataclass(frozen=True)
class ObjectSpec:
    """One YCB object of Table 4.1: category ``id``, ``name`` (the thesis's spelling), YCB
    folder name, bounding box ``size_mm`` (x, y, z) of the stand-in, ``mass_g``, and its
    dominant ``colour`` (RGB uint8: the flat colour of a real mesh without a texture)."""

    id: int
    name: str
    ycb_folder: str
    size_mm: tuple[float, float, float]
    mass_g: float
    colour: tuple[int, int, int]

    @property
    def pybullet_folder(self) -> str:
        """Folder name in the PyBullet layout (``pybullet-object-models``): ``Ycb<Name>``."""
        return f"Ycb{self.name}"


OBJECTS: tuple[ObjectSpec, ...] = (
    ObjectSpec(1, "Banana", "011_banana", (190.0, 60.0, 36.0), 66.0, (232, 200, 45)),
    ObjectSpec(2, "ChipsCan", "001_chips_can", (75.0, 75.0, 250.0), 205.0, (200, 30, 35)),
    ObjectSpec(3, "CrackerBox", "003_cracker_box", (60.0, 158.0, 210.0), 411.0, (205, 30, 30)),
    ObjectSpec(4, "FoamBrick", "061_foam_brick", (75.0, 50.0, 50.0), 28.0, (215, 65, 45)),
    ObjectSpec(5, "GelatinBox", "009_gelatin_box", (85.0, 73.0, 28.0), 97.0, (190, 25, 45)),
    ObjectSpec(6, "Hammer", "048_hammer", (330.0, 130.0, 32.0), 665.0, (150, 125, 90)),
    ObjectSpec(7, "MasterChefCan", "002_master_chef_can", (102.0, 102.0, 139.0), 414.0, (35, 75, 165)),
    ObjectSpec(8, "MediumClamp", "050_medium_clamp", (90.0, 115.0, 27.0), 59.0, (240, 125, 25)),
    ObjectSpec(9, "MustardBottle", "006_mustard_bottle", (50.0, 85.0, 175.0), 603.0, (245, 205, 30)),
    ObjectSpec(10, "Pear", "016_pear", (66.0, 66.0, 100.0), 49.0, (185, 195, 70)),
    ObjectSpec(11, "PottedMeatCan", "010_potted_meat_can", (97.0, 50.0, 82.0), 370.0, (35, 65, 160)),
    ObjectSpec(12, "PowerDrill", "035_power_drill", (185.0, 187.0, 57.0), 895.0, (235, 185, 25)),
    ObjectSpec(13, "Scissors", "037_scissors", (200.0, 87.0, 14.0), 82.0, (205, 30, 40)),
    ObjectSpec(14, "Strawberry", "012_strawberry", (44.0, 44.0, 55.0), 18.0, (205, 25, 35)),
    ObjectSpec(15, "TennisBall", "056_tennis_ball", (65.0, 65.0, 65.0), 58.0, (205, 225, 55)),
    ObjectSpec(16, "TomatoSoupCan", "005_tomato_soup_can", (66.0, 66.0, 101.0), 349.0, (200, 30, 35)),
)
OBJECT_NAMES = tuple(o.name for o in OBJECTS)
BY_NAME = {o.name: o for o in OBJECTS}
BACKGROUND_ID = 17  # stuff category: every pixel no object covers
SCENES = ("single", "isolated", "packed", "piled", "cluttered")


def categories() -> list[dict]:
    """COCO categories: the 16 objects (ids 1–16, things) and background (17, stuff)."""
    cats = [{"id": o.id, "name": o.name, "supercategory": "ycb", "isthing": 1} for o in OBJECTS]
    cats.append({"id": BACKGROUND_ID, "name": "background", "supercategory": "background",
                 "isthing": 0})
    return cats


# ----------------------------------------------------------------------------- stand-in meshes
# Pieces are built in millimetres in the object frame, coloured per vertex, and assembled
# into one vertex-coloured trimesh in metres. Each piece is convex or nearly so and doubles
# as a collision part for pybullet.

RGB = tuple[int, int, int]


@dataclass
class _Piece:
    vertices: np.ndarray  # (V, 3) mm
    faces: np.ndarray  # (F, 3)
    colour: Callable[[np.ndarray], np.ndarray] | RGB  # (V, 3) mm → (V, 3) uint8, or one colour
    convex: bool = True  # usable as a collision part as it is


def _revolve(radius: Sequence[float], z: Sequence[float], sections: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Closed solid of revolution about z of the profile (radius, z), ends on the axis."""
    mesh = trimesh.creation.revolve(np.column_stack([radius, z]), sections=sections)
    trimesh.repair.fix_normals(mesh)
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)


def _can_profile(radius: float, height: float, bevel: float = 1.5, rings: int = 24):
    """Profile of a cylinder with bevelled rims, ``rings`` z samples on the side."""
    side = np.linspace(-height / 2 + bevel, height / 2 - bevel, rings)
    r = [0.0, radius - bevel, *([radius] * rings), radius - bevel, 0.0]
    z = [-height / 2, -height / 2, *side, height / 2, height / 2]
    return r, z


def _box(extents: Sequence[float], edge: float = 6.0, centre: Sequence[float] = (0, 0, 0)):
    """Box with flat faces (vertices not shared across faces), edges ≤ ``edge`` mm."""
    box = trimesh.creation.box(extents=extents)
    v = box.vertices[box.faces].reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    v, f = trimesh.remesh.subdivide_to_size(v, f, max_edge=edge)
    return np.asarray(v, float) + np.asarray(centre, float), np.asarray(f, np.int64)


def _cylinder_x(radius: float, length: float, centre: Sequence[float], sections: int = 32):
    """Cylinder along x (bevelled), centred at ``centre`` (mm)."""
    r, z = _can_profile(radius, length, bevel=min(1.0, radius / 4), rings=6)
    v, f = _revolve(r, z, sections)
    v = v[:, [2, 1, 0]] * [1, 1, 1]  # z-axis → x-axis (swap x and z: mirror, so flip faces)
    return v + np.asarray(centre, float), f[:, ::-1].copy()


def _hash01(v: np.ndarray, salt: float = 0.0) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) per vertex position (for speckles)."""
    h = np.sin(v[:, 0] * 12.9898 + v[:, 1] * 78.233 + v[:, 2] * 37.719 + salt) * 43758.5453
    return h - np.floor(h)


def _paint(v: np.ndarray, base: RGB, *rules: tuple[np.ndarray, RGB]) -> np.ndarray:
    """Colour (V, 3) uint8: ``base`` then each (bool mask, colour) rule in order."""
    out = np.tile(np.array(base, np.uint8), (len(v), 1))
    for mask, colour in rules:
        out[mask] = colour
    return out


def _theta(v: np.ndarray) -> np.ndarray:
    return np.arctan2(v[:, 1], v[:, 0])


def _can(radius: float, height: float, label: Callable[[np.ndarray], np.ndarray]) -> _Piece:
    r, z = _can_profile(radius, height)
    v, f = _revolve(r, z, 64)
    return _Piece(v, f, label)


def _banana() -> list[_Piece]:
    t = np.linspace(0.0, 1.0, 40)
    radius = 18.0 * np.clip(np.sin(np.pi * t) ** 0.6, 0.12, None)
    radius[0] = radius[-1] = 0.0
    v, f = _revolve(radius, t * 200.0 - 100.0, 24)
    # bend the straight body along a circular arc in the x-y plane
    bend_radius, s = 170.0, v[:, 2]
    angle = s / bend_radius
    r = bend_radius + v[:, 0]
    bent = np.column_stack([r * np.sin(angle), bend_radius - r * np.cos(angle), v[:, 1]])

    def colour(p):
        tip = np.abs(s) > 88
        return _paint(p, (232, 200, 45), (np.abs(s) > 75, (170, 170, 50)), (tip, (90, 60, 25)),
                      (_hash01(p) > 0.97, (150, 110, 40)))

    pieces = [_Piece(bent, f, colour, convex=False)]
    return pieces


def _chips_can() -> list[_Piece]:
    def label(v):
        th, z = _theta(v), v[:, 2]
        face = (np.abs(th) < 0.55) & (z > -40) & (z < 50)
        return _paint(v, (200, 30, 35), (face, (250, 225, 150)),
                      (face & (np.abs(z - 5) < 12) & (np.abs(th) < 0.25), (120, 60, 30)),
                      ((z > 70) & (z < 95) & (np.abs(th) < 0.9), (250, 250, 250)),
                      (z > 123, (200, 200, 205)), (z < -123, (150, 150, 155)))
    return [_can(37.5, 250.0, label)]


def _cracker_box() -> list[_Piece]:
    v, f = _box((60, 158, 210))

    def colour(p):
        front = np.abs(p[:, 0]) > 29.9
        return _paint(p, (205, 30, 30), (front & (p[:, 2] > -40) & (p[:, 2] < 0), (250, 210, 40)),
                      (front & (np.abs(p[:, 1]) < 55) & (p[:, 2] > 40) & (p[:, 2] < 90), (250, 250, 245)),
                      (front & (np.abs(p[:, 1]) < 60) & (p[:, 2] < -55) & (p[:, 2] > -95), (215, 160, 80)),
                      (front & (np.abs(p[:, 1]) < 40) & (p[:, 2] > 55) & (p[:, 2] < 75), (30, 60, 150)))
    return [_Piece(v, f, colour)]


def _foam_brick() -> list[_Piece]:
    v, f = _box((75, 50, 50), edge=3.0)
    return [_Piece(v, f, lambda p: _paint(p, (215, 65, 45), (_hash01(p) > 0.8, (180, 45, 35)),
                                           (_hash01(p, 3.0) > 0.93, (240, 110, 80))))]


def _gelatin_box() -> list[_Piece]:
    v, f = _box((85, 73, 28), edge=4.0)

    def colour(p):
        top = p[:, 2] > 13.9
        return _paint(p, (190, 25, 45), (top & (np.abs(p[:, 1]) < 10), (250, 250, 250)),
                      (top & (np.abs(p[:, 0] + 15) < 18) & (p[:, 1] > 15) & (p[:, 1] < 30), (30, 70, 170)),
                      (top & (np.abs(p[:, 0] - 20) < 12) & (p[:, 1] < -14) & (p[:, 1] > -32), (250, 140, 160)))
    return [_Piece(v, f, colour)]


def _hammer() -> list[_Piece]:
    handle_v, handle_f = _cylinder_x(14.0, 300.0, (-15.0, 0.0, 0.0))
    head_v, head_f = _box((32, 100, 32), edge=6.0, centre=(150.0, 15.0, 0.0))
    claw_v, claw_f = _box((24, 30, 20), edge=6.0, centre=(150.0, -50.0, 0.0))
    handle = _Piece(handle_v, handle_f, lambda p: _paint(
        p, (200, 160, 60), (p[:, 0] < -60, (25, 25, 25)), (p[:, 0] > 120, (120, 120, 120))))
    return [handle, _Piece(head_v, head_f, (140, 140, 150)), _Piece(claw_v, claw_f, (110, 110, 118))]


def _master_chef_can() -> list[_Piece]:
    def label(v):
        th, z = _theta(v), v[:, 2]
        return _paint(v, (35, 75, 165), ((np.abs(z) > 45) & (np.abs(z) < 55), (210, 175, 80)),
                      ((np.abs(th) < 0.5) & (np.abs(z) < 25), (240, 240, 235)),
                      ((np.abs(th) < 0.3) & (np.abs(z) < 12), (200, 40, 40)),
                      (np.abs(z) > 66, (205, 180, 110)))
    return [_can(51.0, 139.0, label)]


def _medium_clamp() -> list[_Piece]:
    bar_v, bar_f = _box((22, 115, 27), edge=5.0, centre=(-34.0, 0.0, 0.0))
    jaw1_v, jaw1_f = _box((68, 18, 27), edge=5.0, centre=(11.0, 48.5, 0.0))
    jaw2_v, jaw2_f = _box((68, 18, 27), edge=5.0, centre=(11.0, -48.5, 0.0))
    screw_v, screw_f = _cylinder_x(5.0, 40.0, (20.0, 0.0, 0.0), sections=16)

    def jaw(p):
        return _paint(p, (240, 125, 25), (p[:, 0] > 30, (30, 30, 30)))
    return [_Piece(bar_v, bar_f, (240, 125, 25)), _Piece(jaw1_v, jaw1_f, jaw),
            _Piece(jaw2_v, jaw2_f, jaw), _Piece(screw_v, screw_f, (150, 150, 155))]


def _mustard_bottle() -> list[_Piece]:
    z = [0, 0, 2, 10, 60, 110, 125, 138, 145, 146, 160, 168, 175, 175]
    r = [0, 40, 42.5, 42.5, 42.5, 42.5, 40, 30, 14, 12, 11, 6, 2, 0]
    v, f = _revolve(r, np.array(z, float) - 87.5, 48)
    v[:, 0] *= 50.0 / 85.0  # oval cross-section: 50 × 85 mm

    def colour(p):
        z = p[:, 2]
        return _paint(p, (245, 205, 30), ((z > -60) & (z < 10) & (p[:, 0] > 5), (250, 245, 230)),
                      ((z > -45) & (z < -5) & (p[:, 0] > 12) & (np.abs(p[:, 1]) < 22), (205, 35, 35)),
                      (z > 57, (215, 40, 40)))
    return [_Piece(v, f, colour)]


def _pear() -> list[_Piece]:
    t = np.linspace(0, 1, 36)
    z = t * 92.0
    r = 33.0 * np.sin(np.pi * np.clip(t * 1.25, 0, 1)) ** 0.7 * (1 - 0.45 * np.clip((t - 0.35) / 0.65, 0, 1))
    r = np.where(t > 0.8, r * np.clip(np.cos((t - 0.8) / 0.2 * np.pi / 2), 0, 1) ** 0.5, r)
    r[0] = r[-1] = 0.0
    body_v, body_f = _revolve(r, z - 50.0, 40)
    stem_r, stem_z = _can_profile(2.0, 12.0, bevel=0.5, rings=3)
    stem_v, stem_f = _revolve(stem_r, np.array(stem_z) + 44.0, 8)
    body = _Piece(body_v, body_f, lambda p: _paint(
        p, (185, 195, 70), (p[:, 2] > 15, (160, 185, 60)), (_hash01(p) > 0.92, (140, 120, 50))))
    return [body, _Piece(stem_v, stem_f, (100, 70, 35))]


def _potted_meat_can() -> list[_Piece]:
    v, f = _box((97, 50, 82), edge=4.0)

    def colour(p):
        front = np.abs(p[:, 1]) > 24.9
        return _paint(p, (35, 65, 160), (front & (np.abs(p[:, 2]) < 14), (250, 205, 40)),
                      (front & (np.abs(p[:, 2] - 25) < 8) & (np.abs(p[:, 0]) < 30), (250, 250, 250)),
                      (p[:, 2] > 40.9, (190, 190, 195)), (p[:, 2] < -40.9, (170, 170, 175)))
    return [_Piece(v, f, colour)]


def _power_drill() -> list[_Piece]:
    barrel_v, barrel_f = _cylinder_x(28.5, 150.0, (-17.5, 65.0, 0.0))
    chuck_v, chuck_f = _cylinder_x(16.0, 35.0, (75.0, 65.0, 0.0), sections=24)
    grip_v, grip_f = _box((42, 100, 40), edge=6.0, centre=(-30.0, -10.0, 0.0))
    battery_v, battery_f = _box((100, 34, 57), edge=6.0, centre=(-35.0, -76.0, 0.0))
    barrel = _Piece(barrel_v, barrel_f, lambda p: _paint(
        p, (245, 190, 20), (p[:, 0] < -70, (30, 30, 30)), (np.abs(p[:, 2]) > 20, (40, 40, 40))))
    return [barrel, _Piece(chuck_v, chuck_f, (60, 60, 65)), _Piece(grip_v, grip_f, (30, 30, 30)),
            _Piece(battery_v, battery_f, lambda p: _paint(p, (35, 35, 35), (p[:, 1] < -85, (245, 190, 20))))]


def _scissors() -> list[_Piece]:
    blade1_v, blade1_f = _box((115, 9, 4), edge=5.0, centre=(42.0, 3.0, -3.0))
    blade2_v, blade2_f = _box((115, 9, 4), edge=5.0, centre=(42.0, -3.0, 3.0))
    pieces = [_Piece(blade1_v, blade1_f, (190, 190, 200)), _Piece(blade2_v, blade2_f, (180, 180, 190))]
    for sign in (-1.0, 1.0):
        ring = trimesh.creation.torus(major_radius=19.0, minor_radius=6.0, major_sections=24,
                                      minor_sections=10)
        ring.apply_scale([1.0, 1.15, 1.0])
        ring.apply_translation([-50.0, sign * 22.5, 0.0])
        pieces.append(_Piece(np.asarray(ring.vertices, float), np.asarray(ring.faces), (205, 30, 40),
                             convex=False))
    return pieces


def _strawberry() -> list[_Piece]:
    t = np.linspace(0, 1, 28)
    r = 22.0 * np.sin(np.pi / 2 * t) ** 0.8 * (1 - 0.2 * np.clip((t - 0.8) / 0.2, 0, 1))
    r[0] = 0.0
    r = np.append(r, 0.0)
    z = np.append(t * 46.0, 46.0)
    body_v, body_f = _revolve(r, z - 27.5, 32)
    calyx_r, calyx_z = [0, 14, 10, 2, 0], [18.5, 19.5, 22.5, 26.5, 27.5]
    calyx_v, calyx_f = _revolve(calyx_r, calyx_z, 10)
    body = _Piece(body_v, body_f, lambda p: _paint(p, (205, 25, 35), (_hash01(p) > 0.9, (240, 210, 90))))
    return [body, _Piece(calyx_v, calyx_f, (60, 150, 50))]


def _tennis_ball() -> list[_Piece]:
    ball = trimesh.creation.icosphere(subdivisions=4, radius=32.5)

    def colour(p):
        n = p / np.linalg.norm(p, axis=1, keepdims=True)
        lat, lon = np.arcsin(np.clip(n[:, 2], -1, 1)), np.arctan2(n[:, 1], n[:, 0])
        seam = np.abs(lat - 0.6 * np.cos(2 * lon)) < 0.07
        return _paint(p, (205, 225, 55), (seam, (245, 245, 240)))
    return [_Piece(np.asarray(ball.vertices, float), np.asarray(ball.faces), colour)]


def _tomato_soup_can() -> list[_Piece]:
    def label(v):
        th, z = _theta(v), v[:, 2]
        return _paint(v, (235, 235, 230), (z > 2, (200, 30, 35)),
                      ((np.abs(th) < 0.35) & (np.abs(z + 18) < 10), (215, 175, 70)),
                      ((np.abs(th) < 0.6) & (z > 15) & (z < 30), (250, 250, 250)),
                      (np.abs(z) > 48, (195, 195, 200)))
    return [_can(33.0, 101.0, label)]


STAND_IN_BUILDERS: dict[str, Callable[[], list[_Piece]]] = {
    "Banana": _banana, "ChipsCan": _chips_can, "CrackerBox": _cracker_box,
    "FoamBrick": _foam_brick, "GelatinBox": _gelatin_box, "Hammer": _hammer,
    "MasterChefCan": _master_chef_can, "MediumClamp": _medium_clamp,
    "MustardBottle": _mustard_bottle, "Pear": _pear, "PottedMeatCan": _potted_meat_can,
    "PowerDrill": _power_drill, "Scissors": _scissors, "Strawberry": _strawberry,
    "TennisBall": _tennis_ball, "TomatoSoupCan": _tomato_soup_can,
}


@dataclass
class ObjectModel:
    """A renderable, simulable object: ``spec`` (its Table 4.1 row), ``mesh`` (trimesh in
    metres, vertex-coloured or textured, in its own frame: z up, resting on its base for the
    real PyBullet models), ``collision_parts`` (convex vertex sets, metres, same frame),
    ``source`` ("stand-in" or the visual mesh file), ``mass_kg``, ``friction`` and
    ``rolling_friction`` (None: the config's), and ``provenance``: what was used (layout,
    visual mesh, texture, collision, mass and friction source), for the manifest and card."""

    spec: ObjectSpec
    mesh: trimesh.Trimesh
    collision_parts: list[np.ndarray]
    source: str
    mass_kg: float = 0.0
    friction: float | None = None
    rolling_friction: float | None = None
    provenance: dict = field(default_factory=dict)


def stand_in(name: str) -> ObjectModel:
    """The built-in stand-in of object ``name``: bounding box exactly ``size_mm``, centred.

    Pieces are scaled per axis to the documented bounding box and centred on it; the mesh is
    vertex-coloured (uint8 RGBA per vertex).
    """
    spec = BY_NAME[name]
    pieces = STAND_IN_BUILDERS[name]()
    everything = np.concatenate([p.vertices for p in pieces])
    lo, hi = everything.min(0), everything.max(0)
    scale = np.asarray(spec.size_mm) / (hi - lo)
    centre = (lo + hi) / 2
    verts, faces, colours, parts = [], [], [], []
    offset = 0
    for piece in pieces:
        v = (piece.vertices - centre) * scale
        if callable(piece.colour):
            c = piece.colour(v)
        else:
            c = np.tile(np.array(piece.colour, np.uint8), (len(v), 1))
        verts.append(v / 1000.0)
        faces.append(piece.faces + offset)
        colours.append(c)
        offset += len(v)
        if piece.convex:
            parts.append(v / 1000.0)
        else:  # split non-convex pieces along their longest axis into convex-ish slabs
            parts.extend(_slabs(v / 1000.0, 4))
    rgba = np.concatenate([np.concatenate(colours), np.full((offset, 1), 255, np.uint8)], axis=1)
    mesh = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=rgba)
    return ObjectModel(spec, mesh, [hull_vertices(p) for p in parts], "stand-in",
                       mass_kg=spec.mass_g / 1000.0, provenance=stand_in_provenance(spec))


def stand_in_provenance(spec: ObjectSpec) -> dict:
    """The provenance record of a stand-in (see :class:`ObjectModel`)."""
    return {"layout": "stand-in", "visual": "procedural stand-in", "texture": "vertex colours",
            "collision": "convex pieces of the stand-in", "mass_kg": spec.mass_g / 1000.0}


def _slabs(vertices: np.ndarray, count: int) -> list[np.ndarray]:
    """Split a vertex cloud into ``count`` overlapping slabs along its longest axis."""
    axis = int(np.argmax(np.ptp(vertices, axis=0)))
    edges = np.linspace(vertices[:, axis].min(), vertices[:, axis].max(), count + 1)
    pad = 0.02 * (edges[-1] - edges[0])
    slabs = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        inside = vertices[(vertices[:, axis] >= a - pad) & (vertices[:, axis] <= b + pad)]
        if len(inside) >= 4:
            slabs.append(inside)
    return slabs


