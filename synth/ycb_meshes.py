"""Real YCB meshes: the PyBullet layout (``model.urdf`` per object) and the official layout.

``objects.root`` names a folder holding, per object, either

- the **PyBullet layout** of ``eleramp/pybullet-object-models`` (the thesis's simulation,
  seed 001 §3.1): ``Ycb<Name>/model.urdf`` with mass, friction, the visual and collision
  meshes and their origins and scales; the collision mesh is a V-HACD decomposition (one
  OBJ group per convex piece), the visual mesh an OBJ with a texture; or
- the **official YCB layout**: ``<id>_<name>/google_16k/textured.obj`` (else ``tsdf/`` or
  ``poisson/``) with its texture; mass from Table 4.1, collision = the mesh's convex hull.

Per object the loader falls back from the visual mesh to the collision mesh, and from the
texture to the object's flat colour (:attr:`ObjectSpec.colour`), and records what it used in
:attr:`ObjectModel.provenance` (the manifest and the card show it). Meshes are in metres in
the URDF link frame (z up, as the ``*_reoriented`` meshes stand); their origin is wherever
the model puts it (not the bounding-box centre). Bad files are :class:`UserError`\\ s naming
the file.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from clutterkit.errors import UserError
from clutterkit.synth.bodies import hull_vertices
from clutterkit.synth.ycb_objects import (
    BY_NAME,
    ObjectModel,
    ObjectSpec,
    stand_in,
    stand_in_provenance,
)

YCB_MESH_CANDIDATES = ("google_16k/textured.obj", "tsdf/textured.obj", "poisson/textured.obj")
URDF = "model.urdf"


@dataclass
class UrdfMesh:
    """A ``<visual>`` or ``<collision>`` mesh of a URDF link: ``path`` (resolved beside the
    URDF), per-axis ``scale`` and the 4×4 ``origin`` (mesh frame → link frame)."""

    path: Path
    scale: tuple[float, float, float]
    origin: np.ndarray

    def transform(self) -> np.ndarray:
        """4×4 mesh-file coordinates → link frame: ``origin`` after the per-axis scale."""
        return self.origin @ np.diag([*self.scale, 1.0])


@dataclass
class UrdfLink:
    """What the loader reads from a one-link ``model.urdf``: ``mass`` kg, ``friction``
    (lateral), ``rolling_friction`` (None when absent), ``visual`` and ``collision`` meshes
    (None when the URDF has none)."""

    mass: float
    friction: float | None
    rolling_friction: float | None
    visual: UrdfMesh | None
    collision: UrdfMesh | None


def _floats(text: str | None, count: int, default: float, where: str) -> list[float]:
    if text is None:
        return [default] * count
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        raise UserError(f"{where}: {text!r} is not {count} numbers") from None
    if len(values) == 1 and count == 3:
        values *= 3
    if len(values) != count or not np.isfinite(values).all():
        raise UserError(f"{where}: {text!r} is not {count} finite numbers")
    return values


def _origin(element: ET.Element | None, where: str) -> np.ndarray:
    """4×4 of a URDF ``<origin xyz rpy>`` (rpy: fixed-axis roll, pitch, yaw in radians)."""
    pose = np.eye(4)
    if element is None:
        return pose
    xyz = _floats(element.get("xyz"), 3, 0.0, f"{where} origin xyz")
    roll, pitch, yaw = _floats(element.get("rpy"), 3, 0.0, f"{where} origin rpy")
    pose[:3, :3] = trimesh.transformations.euler_matrix(roll, pitch, yaw, "sxyz")[:3, :3]
    pose[:3, 3] = xyz
    return pose


def _urdf_mesh(link: ET.Element, tag: str, urdf: Path) -> UrdfMesh | None:
    block = link.find(tag)
    mesh = block.find("geometry/mesh") if block is not None else None
    if mesh is None or not mesh.get("filename"):
        return None
    where = f"{urdf} <{tag}>"
    filename = mesh.get("filename").removeprefix("package://")
    return UrdfMesh(path=urdf.parent / filename,
                    scale=tuple(_floats(mesh.get("scale"), 3, 1.0, f"{where} scale")),
                    origin=_origin(block.find("origin"), where))


def read_urdf(path: str | Path) -> UrdfLink:
    """Read the first link of a URDF (mass, friction, visual and collision mesh)."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as err:
        raise UserError(f"{path}: cannot read the URDF ({err})") from None
    link = root.find("link")
    if link is None:
        raise UserError(f"{path}: no <link> element")

    def value(xpath: str) -> float | None:
        element = link.find(xpath)
        if element is None:
            return None
        number = _floats(element.get("value"), 1, np.nan, f"{path} <{xpath}>")[0]
        if not np.isfinite(number) or number < 0:
            raise UserError(f"{path} <{xpath}>: needs a value >= 0")
        return number

    mass = value("inertial/mass")
    if mass is None or mass <= 0:
        raise UserError(f"{path}: needs <inertial><mass value=...> > 0 (kilograms)")
    return UrdfLink(mass=mass, friction=value("contact/lateral_friction"),
                    rolling_friction=value("contact/rolling_friction"),
                    visual=_urdf_mesh(link, "visual", path),
                    collision=_urdf_mesh(link, "collision", path))


def _load_mesh(path: Path, name: str) -> trimesh.Trimesh:
    """One mesh from ``path`` (all groups concatenated), checked: faces, finite, 1 mm–1 m."""
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as err:  # trimesh raises many kinds on malformed files
        raise UserError(f"{path}: cannot read the mesh of {name} ({type(err).__name__}: "
                        f"{err})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise UserError(f"{path}: the mesh of {name} has no faces")
    if not np.isfinite(mesh.vertices).all():
        raise UserError(f"{path}: the mesh of {name} has non-finite vertices")
    size = float(np.max(mesh.extents))
    if not 1e-3 <= size <= 1.0:
        raise UserError(f"{path}: {name} is {size:g} units across; YCB meshes are in metres "
                        "(1 mm … 1 m expected)")
    return mesh


def _convex_pieces(path: Path, name: str, transform: np.ndarray) -> list[np.ndarray]:
    """Vertex arrays (link frame, metres) of the convex pieces of an OBJ (one per group)."""
    try:
        loaded = trimesh.load(str(path), process=False, split_object=True, group_material=False)
    except Exception as err:
        raise UserError(f"{path}: cannot read the collision mesh of {name} "
                        f"({type(err).__name__}: {err})") from None
    meshes = list(loaded.geometry.values()) if isinstance(loaded, trimesh.Scene) else [loaded]
    pieces = [trimesh.transform_points(np.asarray(m.vertices, float), transform)
              for m in meshes if len(m.vertices) >= 4]
    if not pieces:
        raise UserError(f"{path}: the collision mesh of {name} has no piece with 4 vertices")
    return pieces


def _has_texture(mesh: trimesh.Trimesh) -> bool:
    material = getattr(mesh.visual, "material", None)
    return (mesh.visual.kind == "texture" and getattr(mesh.visual, "uv", None) is not None
            and getattr(material, "image", None) is not None)


def _flat(mesh: trimesh.Trimesh, rgb: Sequence[int]) -> trimesh.Trimesh:
    out = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    colours = np.tile(np.array([*rgb, 255], np.uint8), (len(out.vertices), 1))
    out.visual = trimesh.visual.ColorVisuals(out, vertex_colors=colours)
    return out


def texture_of(obj: Path) -> Path | None:
    """The texture image an OBJ's material names (``mtllib`` → ``map_Kd``), when both the
    material file and the image exist; None otherwise."""
    try:
        with open(obj, encoding="utf-8", errors="replace") as handle:
            libraries = []
            for line in handle:
                if line.startswith("mtllib"):
                    libraries.append(line.split(None, 1)[1].strip())
                elif line.startswith(("v ", "f ")):
                    break
    except OSError:
        return None
    for library in libraries:
        mtl = obj.parent / library
        if not mtl.is_file():
            continue
        for line in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
            if line.strip().startswith("map_Kd"):
                image = obj.parent / line.split(None, 1)[1].strip()
                if image.is_file():
                    return image
    return None


@dataclass
class PybulletPlan:
    """Which files a PyBullet-layout object uses (decided from the folder, nothing loaded):
    the parsed ``urdf``, the ``visual`` mesh (the collision mesh when the visual one is
    absent), the ``collision`` mesh (None: hull of the visual mesh), the ``texture`` image
    (None: flat colour) and the ``provenance`` record."""

    urdf: UrdfLink
    visual: UrdfMesh
    collision: UrdfMesh | None
    texture: Path | None
    provenance: dict


def plan_pybullet_model(folder: Path, spec: ObjectSpec) -> PybulletPlan:
    """Decide visual mesh, collision mesh and texture of ``spec`` in ``folder`` (module doc)."""
    urdf = read_urdf(folder / URDF)
    present = [m for m in (urdf.visual, urdf.collision) if m is not None]
    visual = urdf.visual if urdf.visual is not None and urdf.visual.path.is_file() else None
    collision = urdf.collision if urdf.collision is not None and urdf.collision.path.is_file() \
        else None
    if visual is None and collision is None:
        names = ", ".join(m.path.name for m in present) or "no mesh"
        raise UserError(f"{folder}: no mesh for {spec.name} (the URDF names {names}; none is "
                        "there)")
    provenance = {"layout": "pybullet", "urdf": str(folder / URDF), "mass_kg": urdf.mass,
                  "friction": urdf.friction, "rolling_friction": urdf.rolling_friction}
    if visual is not None:
        provenance["visual"] = visual.path.name
    else:
        wanted = urdf.visual.path.name if urdf.visual is not None else "none in the URDF"
        provenance["visual"] = f"{collision.path.name} (visual mesh {wanted} absent)"
    provenance["collision"] = (collision.path.name if collision is not None
                               else "convex hull of the visual mesh (collision mesh absent)")
    texture = texture_of(visual.path) if visual is not None else None
    if texture is not None:
        provenance["texture"] = texture.name
    else:
        images = sorted(p.name for p in folder.glob("*.png"))
        why = ("no texture image" if not images else
               f"{', '.join(images)} unusable without the visual mesh's UVs")
        provenance["texture"] = f"flat colour {_hex(spec.colour)} ({why})"
    return PybulletPlan(urdf, visual or collision, collision, texture, provenance)


def load_pybullet_model(folder: Path, spec: ObjectSpec) -> ObjectModel:
    """Object ``spec`` from a PyBullet-layout folder ``Ycb<Name>/`` (module doc)."""
    plan = plan_pybullet_model(folder, spec)
    provenance = dict(plan.provenance)
    visual = _load_mesh(plan.visual.path, spec.name)
    visual.apply_transform(plan.visual.transform())
    if plan.collision is not None:
        parts = _convex_pieces(plan.collision.path, spec.name, plan.collision.transform())
        provenance["collision"] += f" ({len(parts)} convex pieces)"
    else:
        parts = [np.asarray(visual.vertices, float)]
    if plan.texture is None or not _has_texture(visual):
        if plan.texture is not None:  # named and present, but unreadable
            provenance["texture"] = f"flat colour {_hex(spec.colour)} ({plan.texture.name} " \
                                    "could not be read)"
        visual = _flat(visual, spec.colour)
    urdf = plan.urdf
    return ObjectModel(spec, visual, [hull_vertices(p) for p in parts], str(plan.visual.path),
                       mass_kg=urdf.mass, friction=urdf.friction,
                       rolling_friction=urdf.rolling_friction, provenance=provenance)


def _hex(rgb: Sequence[int]) -> str:
    return "#" + "".join(f"{int(c):02x}" for c in rgb)


def find_ycb_folder(root: Path, spec: ObjectSpec) -> Path | None:
    """The official-layout folder of ``spec`` under ``root``: ``<id>_<name>`` exactly, else
    any ``*_<name>``."""
    exact = root / spec.ycb_folder
    if exact.is_dir():
        return exact
    suffix = spec.ycb_folder.split("_", 1)[1]
    matches = sorted(p for p in root.iterdir() if p.is_dir() and p.name.split("_", 1)[-1] == suffix)
    return matches[0] if matches else None


def _official_mesh(folder: Path, spec: ObjectSpec) -> Path:
    for rel in YCB_MESH_CANDIDATES:
        if (folder / rel).is_file():
            return folder / rel
    raise UserError(f"{folder}: no mesh for {spec.name} (looked for "
                    f"{', '.join(YCB_MESH_CANDIDATES)})")


def _official_provenance(folder: Path, path: Path, spec: ObjectSpec, textured: bool) -> dict:
    return {"layout": "ycb", "visual": str(path.relative_to(folder)),
            "texture": "texture of " + path.name if textured
            else f"flat colour {_hex(spec.colour)} (no texture image)",
            "collision": "convex hull of the visual mesh", "mass_kg": spec.mass_g / 1000.0}


def load_official_model(folder: Path, spec: ObjectSpec) -> ObjectModel:
    """Object ``spec`` from an official-layout folder (module doc)."""
    path = _official_mesh(folder, spec)
    mesh = _load_mesh(path, spec.name)
    textured = _has_texture(mesh)
    if not textured:
        mesh = _flat(mesh, spec.colour)
    return ObjectModel(spec, mesh, [hull_vertices(np.asarray(mesh.vertices, float))], str(path),
                       mass_kg=spec.mass_g / 1000.0,
                       provenance=_official_provenance(folder, path, spec, textured))


def locate(root: str | Path, name: str) -> tuple[str, Path]:
    """Which layout holds object ``name`` under ``root``: ``("pybullet", Ycb<Name>/)`` or
    ``("ycb", <id>_<name>/)``; a :class:`UserError` saying what was expected otherwise."""
    root = Path(root)
    spec = BY_NAME[name]
    if not root.is_dir():
        raise UserError(f"objects.root {root}: no such folder (give the folder holding the YCB "
                        "object folders, Ycb<Name>/model.urdf or 011_banana/google_16k/, or "
                        "leave objects.root empty for the built-in stand-ins)")
    if (root / spec.pybullet_folder / URDF).is_file():
        return "pybullet", root / spec.pybullet_folder
    folder = find_ycb_folder(root, spec)
    if folder is None:
        raise UserError(f"objects.root {root}: no folder for {name} (expected "
                        f"{spec.pybullet_folder}/{URDF} or {spec.ycb_folder}/"
                        f"{YCB_MESH_CANDIDATES[0]}); add it or drop {name} from objects.names")
    return "ycb", folder


def load_ycb_model(root: str | Path, name: str) -> ObjectModel:
    """Object ``name`` from ``root`` in either layout (module doc)."""
    layout, folder = locate(root, name)
    spec = BY_NAME[name]
    if layout == "pybullet":
        return load_pybullet_model(folder, spec)
    return load_official_model(folder, spec)


def describe_models(names: Sequence[str], root: str | Path | None) -> dict[str, dict]:
    """Per object, the provenance record of what :func:`load_models` uses (layout, visual
    mesh, texture, collision, mass, friction), decided from the files without loading a mesh:
    cheap, so it checks ``objects.root`` at the door and feeds the manifest."""
    records = {}
    for name in names:
        spec = BY_NAME[name]
        if not root:
            records[name] = stand_in_provenance(spec)
            continue
        layout, folder = locate(root, name)
        if layout == "pybullet":
            records[name] = plan_pybullet_model(folder, spec).provenance
        else:
            path = _official_mesh(folder, spec)
            texture = texture_of(path)
            records[name] = _official_provenance(folder, path, spec, texture is not None)
    return records


def load_models(names: Sequence[str], root: str | Path | None) -> dict[str, ObjectModel]:
    """The models of ``names``: real YCB meshes from ``root`` when given, else stand-ins."""
    return {n: (load_ycb_model(root, n) if root else stand_in(n)) for n in names}
