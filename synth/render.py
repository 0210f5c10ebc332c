"""Offscreen RGB-D rendering and visibility (pyrender, EGL).

The one home of visibility/depth order for every generator (cucumbers, YCB); the camera
model (:class:`~clutterkit.camera.PinholeCamera`, projection, ``look_at``) is
:mod:`clutterkit.camera`'s, imported here. Nothing here is domain-specific.

Usage (one renderer per worker process, created in the generator's ``setup()``)::

    camera = PinholeCamera(640, 480, fx=615.0, fy=615.0)     # cx, cy default (W-1)/2, (H-1)/2
    renderer = SceneRenderer(camera.width, camera.height, camera.intrinsics())
    result = renderer.render([RenderObject(mesh, pose), ...], cam_to_world,
                             [Light("directional", direction=(0, 0, -1))],
                             scenery=[RenderObject(box_mesh, np.eye(4))])
    result.color          # (H, W, 3) uint8 RGB
    result.depth          # (H, W) float32 metres along the optical axis, 0 = no hit
    result.instance_ids   # (H, W) int32, 0 = background/scenery, k + 1 = objects[k]
    result.amodal[k]      # (H, W) bool, objects[k] rendered alone (full silhouette)
    result.occluded_by(), result.depth_ranks(), result.visible_fractions()

Conventions: :mod:`clutterkit.camera`'s (``K`` 3×3 pixels, OpenCV pixel centres, poses 4×4
metres, ``cam_to_world`` in the OpenCV camera frame); the pose is converted to pyrender's
OpenGL frame internally. ``scenery`` objects (a box, a table, distractors) render and occlude but get id
0 and no amodal mask.

Visibility. Every object is rendered alone (flat, single-sampled at pixel centres, on a
viewport cropped to its projection): that gives its amodal mask and its own depth. A pixel
belongs to the nearest object whose own silhouette covers it, unless scenery is nearer there
(judged against the single-sampled depth of the whole scene). So every visible pixel of an
object is exactly its nearest surface, visible ⊆ amodal, an unoccluded object has visible ==
amodal, and silhouette edges need no repair. (The lit colour pass is multisampled: its depth
at an edge may come from either surface, so it is not used for masks or depth.)

Cost. One lit colour pass (what a bare pyrender render costs), one flat pass of the whole
scene (depth at pixel centres) and, per object, a flat pass of that object alone on its
crop, so the amodal masks cost little even for 50 objects.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import pyrender  # noqa: E402
import trimesh  # noqa: E402

from clutterkit.camera import intrinsic_values, project, world_to_camera  # noqa: E402

# OpenCV camera frame (x right, y down, z forward) → OpenGL camera frame (y up, z backward).
CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])
WHITE = np.array([255, 255, 255], dtype=np.uint8)


# The EGL contexts of this process by (pid, width, height). pyrender's OffscreenRenderer
# .delete() (also run by its __del__) calls eglTerminate on the process-wide EGL display,
# which kills every other context in the process; so contexts are pooled per process and
# size, shared by SceneRenderers, and left to the process exit. The pid keeps a forked
# worker from using its parent's context.
_CONTEXTS: dict[tuple[int, int, int], pyrender.OffscreenRenderer] = {}


def offscreen_renderer(width: int, height: int) -> pyrender.OffscreenRenderer:
    """This process's pooled pyrender offscreen renderer of ``width``×``height`` pixels."""
    key = (os.getpid(), int(width), int(height))
    if key not in _CONTEXTS:
        _CONTEXTS[key] = pyrender.OffscreenRenderer(int(width), int(height))
    return _CONTEXTS[key]


@dataclass
class RenderObject:
    """A mesh placed in the world.

    ``mesh``: trimesh with vertex colours (``visual.kind == "vertex"``) or a texture
    (``TextureVisuals``), in metres, in its own frame. ``pose``: 4×4 object-to-world.
    ``cache_key``: when set, the converted pyrender mesh is kept (per renderer) and reused
    by later renders with the same key (for a fixed mesh library such as YCB); leave None
    for meshes made per scene. ``roughness``/``metallic``: PBR factors for vertex-coloured
    meshes (textured meshes keep their own material).
    """

    mesh: trimesh.Trimesh
    pose: np.ndarray
    cache_key: Hashable | None = None
    roughness: float = 0.6
    metallic: float = 0.0


@dataclass
class Light:
    """A light in world coordinates.

    ``kind``: ``"directional"`` (parallel rays travelling along ``direction``), ``"point"``
    (at ``position``) or ``"spot"`` (at ``position``, pointing along ``direction``, cone
    half-angle ``spot_angle_deg``). ``color``: linear RGB in 0–1. ``intensity``: pyrender
    units (W/m² for directional, candela for point/spot).
    """

    kind: str = "directional"
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 3.0
    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    position: tuple[float, float, float] = (0.0, 0.0, 1.0)
    spot_angle_deg: float = 45.0


@dataclass
class RenderResult:
    """What :meth:`SceneRenderer.render` returns (all arrays H×W, image pixels).

    ``color`` uint8 (H, W, 3) RGB; ``depth`` float32 metres along the optical axis (z of the
    OpenCV camera frame) of the nearest surface at each pixel centre, 0 where nothing was
    hit; ``instance_ids`` int32, 0 = background or scenery, k + 1 = ``objects[k]`` (see the
    module doc, Visibility); ``amodal`` one bool mask per object, the object rendered alone
    (⊇ its visible mask); ``amodal_depth`` per object float32 (H, W) depth of the object
    alone (0 outside its silhouette).
    """

    color: np.ndarray
    depth: np.ndarray
    instance_ids: np.ndarray
    amodal: list[np.ndarray]
    amodal_depth: list[np.ndarray]

    @property
    def num_objects(self) -> int:
        return len(self.amodal)

    def visible(self, k: int) -> np.ndarray:
        """Bool (H, W) visible mask of ``objects[k]``."""
        return self.instance_ids == k + 1

    def visible_fractions(self) -> list[float]:
        """Visible pixels / amodal pixels per object (0.0 for an object outside the view)."""
        counts = np.bincount(self.instance_ids.ravel(), minlength=self.num_objects + 1)
        return [float(counts[k + 1]) / max(int(a.sum()), 1) if a.any() else 0.0
                for k, a in enumerate(self.amodal)]

    def occluded_by(self, min_pixels: int = 3, tolerance_m: float = 0.002) -> list[list[int]]:
        """Per object, the indices of the objects seen in front of it.

        Object j occludes object i when at least ``min_pixels`` pixels of i's amodal mask
        show j, and i alone would be more than ``tolerance_m`` farther there (so touching
        silhouettes do not count). Scenery is not listed.
        """
        result = []
        for k, amodal in enumerate(self.amodal):
            hidden = amodal & (self.instance_ids != k + 1) & (self.instance_ids != 0)
            hidden &= self.amodal_depth[k] > self.depth + tolerance_m
            counts = np.bincount(self.instance_ids[hidden], minlength=self.num_objects + 1)
            result.append([j - 1 for j in np.nonzero(counts >= min_pixels)[0] if j != 0])
        return result

    def depth_ranks(self) -> list[int]:
        """Rank of each object by the median depth of its visible pixels (0 = nearest).

        Objects without a visible pixel rank after all visible ones, by the median depth of
        their amodal mask, and objects outside the view last, by index.
        """
        keys = []
        for k in range(self.num_objects):
            vis = self.visible(k)
            if vis.any():
                keys.append((0, float(np.median(self.depth[vis])), k))
            elif self.amodal[k].any():
                keys.append((1, float(np.median(self.amodal_depth[k][self.amodal[k]])), k))
            else:
                keys.append((2, 0.0, k))
        order = sorted(range(self.num_objects), key=lambda k: keys[k])
        ranks = [0] * self.num_objects
        for rank, k in enumerate(order):
            ranks[k] = rank
        return ranks


def resolve_visibility(amodal: Sequence[np.ndarray], amodal_depth: Sequence[np.ndarray],
                       scene_depth: np.ndarray,
                       tolerance_m: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Instance ids and depth by a z-test over objects rendered alone (module doc).

    ``amodal[k]`` bool (H, W) and ``amodal_depth[k]`` float32 (H, W) metres: object k alone;
    ``scene_depth`` float32 (H, W): the whole scene (objects and scenery) single-sampled at
    pixel centres, 0 = nothing. Pixel p is object k's (id k + 1) when k's silhouette covers
    it, no other object's own depth there is smaller (ties: the lower index) and the scene is
    not nearer than k by more than ``tolerance_m`` (then scenery hides k). Returns ``ids``
    int32 (H, W) and ``depth`` float32 (H, W): the winning object's own depth on its pixels,
    ``scene_depth`` elsewhere. Work is done on each object's bounding box only.
    """
    ids = np.zeros(scene_depth.shape, np.int32)
    best = np.full(scene_depth.shape, np.inf, np.float32)
    for k, (mask, alone) in enumerate(zip(amodal, amodal_depth, strict=True)):
        rows, cols = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
        if not len(rows):
            continue
        box = np.s_[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
        scene = scene_depth[box]
        near = mask[box] & (alone[box] < best[box]) & (alone[box] > 0)
        near &= (scene <= 0) | (alone[box] <= scene + tolerance_m)
        best[box] = np.where(near, alone[box], best[box])
        ids[box] = np.where(near, k + 1, ids[box])
    depth = np.where(ids > 0, best, scene_depth).astype(np.float32)
    return ids, depth


@dataclass
class SceneRenderer:
    """One offscreen renderer per worker: ``width``×``height`` pixels, intrinsics ``K``.

    Create it in a generator's ``setup()`` (an EGL context cannot be pickled); renderers of
    one size share the process's pooled EGL context. ``znear`` /
    ``zfar`` bound the rendered depth in metres. ``mesh_cache_size``: how many pyrender
    meshes (by :attr:`RenderObject.cache_key`) are kept between renders.
    """

    width: int
    height: int
    K: np.ndarray
    znear: float = 0.02
    zfar: float = 20.0
    mesh_cache_size: int = 64
    _renderer: pyrender.OffscreenRenderer | None = field(default=None, init=False, repr=False)
    _cache: OrderedDict = field(default_factory=OrderedDict, init=False, repr=False)

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)

    # ------------------------------------------------------------------ helpers
    @property
    def renderer(self) -> pyrender.OffscreenRenderer:
        """The pooled offscreen renderer (see :func:`offscreen_renderer`)."""
        if self._renderer is None:
            self._renderer = offscreen_renderer(self.width, self.height)
        return self._renderer

    def close(self) -> None:
        """Drop this renderer's mesh cache and its handle on the pooled EGL context (the
        context itself lives until the process exits: deleting one would end them all)."""
        self._cache.clear()
        self._renderer = None

    def camera(self, x0: int = 0, y0: int = 0) -> pyrender.IntrinsicsCamera:
        """A pyrender camera of ``K`` whose image starts at pixel (x0, y0) (a crop)."""
        fx, fy, cx, cy = intrinsic_values(self.K)
        # pyrender puts pixel centres at +0.5 (pixel edges at integers); OpenCV at integers.
        return pyrender.IntrinsicsCamera(fx, fy, cx - x0 + 0.5, cy - y0 + 0.5, znear=self.znear,
                                         zfar=self.zfar)

    def pyrender_mesh(self, obj: RenderObject) -> pyrender.Mesh:
        """The pyrender mesh of ``obj`` (from the cache when ``obj.cache_key`` is set)."""
        if obj.cache_key is not None and obj.cache_key in self._cache:
            self._cache.move_to_end(obj.cache_key)
            return self._cache[obj.cache_key]
        mesh = pyrender.Mesh.from_trimesh(obj.mesh, smooth=True)
        if getattr(obj.mesh.visual, "kind", None) != "texture":
            # pyrender keeps vertex colours only with its own material: tune that one
            for primitive in mesh.primitives:
                primitive.material.metallicFactor = obj.metallic
                primitive.material.roughnessFactor = obj.roughness
                primitive.material.alphaMode = "OPAQUE"
        if obj.cache_key is not None:
            self._cache[obj.cache_key] = mesh
            while len(self._cache) > self.mesh_cache_size:
                self._cache.popitem(last=False)
        return mesh

    def project(self, points_world: np.ndarray, cam_to_world: np.ndarray) -> np.ndarray:
        """Project (N, 3) world points to (N, 3) ``[u, v, z]`` (pixels, pixels, metres)."""
        pc = world_to_camera(points_world, cam_to_world)
        return np.concatenate([project(pc, self.K), pc[:, 2:3]], axis=1)

    def _crop_box(self, obj: RenderObject, cam_to_world: np.ndarray) -> tuple[int, int, int, int] | None:
        """Pixel box ``(x0, y0, x1, y1)`` (x1, y1 exclusive) holding the object's projection,
        the full frame when part of it is behind the camera, None when it is off-screen."""
        verts = obj.mesh.vertices @ obj.pose[:3, :3].T + obj.pose[:3, 3]
        uvz = self.project(verts, cam_to_world)
        if (uvz[:, 2] <= self.znear).any():
            if (uvz[:, 2] <= self.znear).all():
                return None
            return 0, 0, self.width, self.height
        x0 = int(np.floor(uvz[:, 0].min())) - 2
        y0 = int(np.floor(uvz[:, 1].min())) - 2
        x1 = int(np.ceil(uvz[:, 0].max())) + 3
        y1 = int(np.ceil(uvz[:, 1].max())) + 3
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, self.width), min(y1, self.height)
        if x1 <= x0 or y1 <= y0:
            return None
        return x0, y0, x1, y1

    @staticmethod
    def _light_node(light: Light, order: int) -> pyrender.Node:
        color = np.asarray(light.color, dtype=np.float64)
        pose = np.eye(4)
        if light.kind in ("directional", "spot"):
            d = np.asarray(light.direction, dtype=np.float64)
            d = d / np.linalg.norm(d)
            z = -d  # pyrender lights shine along their node's -z axis
            helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
            x = np.cross(helper, z)
            x /= np.linalg.norm(x)
            pose[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
        if light.kind in ("point", "spot"):
            pose[:3, 3] = light.position
        if light.kind == "directional":
            pl = pyrender.DirectionalLight(color=color, intensity=light.intensity)
        elif light.kind == "point":
            pl = pyrender.PointLight(color=color, intensity=light.intensity)
        elif light.kind == "spot":
            pl = pyrender.SpotLight(color=color, intensity=light.intensity,
                                    outerConeAngle=np.radians(light.spot_angle_deg))
        else:
            raise ValueError(f"light kind {light.kind!r}: expected directional, point or spot")
        return _OrderedNode(order, light=pl, matrix=pose)

    # ------------------------------------------------------------------ rendering
    def render_bare(self, objects: Sequence[RenderObject], cam_to_world: np.ndarray,
                    lights: Sequence[Light], scenery: Sequence[RenderObject] = (),
                    ambient: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
        """Only the lit colour+depth pass (the reference the benchmark compares against)."""
        scene, _, _ = self._scene(objects, scenery, cam_to_world, lights, ambient, (0, 0, 0))
        color, depth = self.renderer.render(scene)
        return np.ascontiguousarray(color[..., :3]), depth.astype(np.float32)

    def _scene(self, objects, scenery, cam_to_world, lights, ambient, bg):
        scene = pyrender.Scene(bg_color=[*bg, 0.0], ambient_light=[ambient] * 3)
        object_nodes = [scene.add(self.pyrender_mesh(o), pose=np.asarray(o.pose, float))
                        for o in objects]
        scenery_nodes = [scene.add(self.pyrender_mesh(o), pose=np.asarray(o.pose, float))
                         for o in scenery]
        scene.add(self.camera(), pose=np.asarray(cam_to_world, float) @ CV_TO_GL)
        for order, light in enumerate(lights):
            scene.add_node(self._light_node(light, order))
        return scene, object_nodes, scenery_nodes

    def render(self, objects: Sequence[RenderObject], cam_to_world: np.ndarray,
               lights: Sequence[Light], background: np.ndarray | Sequence[float] | None = None,
               scenery: Sequence[RenderObject] = (), ambient: float = 0.3) -> RenderResult:
        """Render colour, depth, instance ids, amodal masks and each object's own depth.

        ``objects``: the instances (ids k + 1). ``cam_to_world``: 4×4, OpenCV camera frame.
        ``lights``: :class:`Light` list; ``ambient``: ambient light level 0–1.
        ``background``: None (black), an RGB triple in 0–1, or a uint8 (H, W, 3) image shown
        where nothing is hit (alpha-composited, so anti-aliased edges blend into it).
        ``scenery``: meshes that render and occlude but are not instances.
        Visibility and depth: see the module doc.
        """
        cam_to_world = np.asarray(cam_to_world, dtype=np.float64)
        image_bg = background is not None and np.ndim(background) == 3
        bg = (0.0, 0.0, 0.0) if background is None or image_bg else tuple(background)
        scene, object_nodes, scenery_nodes = self._scene(objects, scenery, cam_to_world,
                                                         lights, ambient, bg)
        r = self.renderer
        r.viewport_width, r.viewport_height = self.width, self.height
        flags = pyrender.RenderFlags.RGBA if image_bg else pyrender.RenderFlags.NONE
        color, _ = r.render(scene, flags=flags)
        if image_bg:
            bg_img = np.asarray(background)
            if bg_img.shape[:2] != (self.height, self.width):
                raise ValueError(f"background is {bg_img.shape[:2]}, renderer is "
                                 f"{(self.height, self.width)}")
            alpha = color[..., 3:4].astype(np.float32) / 255.0
            color = (color[..., :3] * alpha + bg_img[..., :3] * (1.0 - alpha) + 0.5)
            color = np.clip(color, 0, 255).astype(np.uint8)
        else:
            color = np.ascontiguousarray(color[..., :3])
        # Flat pass of the whole scene: depth sampled at pixel centres (no multisampling).
        black = np.zeros(3, np.uint8)
        every_node = {n: black for n in [*object_nodes, *scenery_nodes]}
        _, scene_depth = r.render(scene, flags=pyrender.RenderFlags.SEG, seg_node_map=every_node)
        masks, alone = self._amodal_pass(scene, objects, object_nodes, scenery_nodes,
                                         cam_to_world)
        ids, depth = resolve_visibility(masks, alone, scene_depth.astype(np.float32))
        return RenderResult(color=color, depth=depth, instance_ids=ids, amodal=masks,
                            amodal_depth=alone)

    def _amodal_pass(self, scene, objects, object_nodes, scenery_nodes, cam_to_world):
        """Render each object alone (flat segmentation + depth) on a viewport cropped to its
        projection."""
        r = self.renderer
        cam_node = scene.main_camera_node
        hidden_pose = np.eye(4)
        hidden_pose[:3, 3] = cam_to_world[:3, 3] - 10.0 * self.zfar * cam_to_world[:3, 2]
        meshes = [n.mesh for n in object_nodes] + [n.mesh for n in scenery_nodes]
        previous = [m.is_visible for m in meshes]
        for m in meshes:
            m.is_visible = False
        masks, depths = [], []
        try:
            for k, (obj, node) in enumerate(zip(objects, object_nodes, strict=True)):
                full = np.zeros((self.height, self.width), bool)
                full_depth = np.zeros((self.height, self.width), np.float32)
                box = self._crop_box(obj, cam_to_world)
                if box is not None:
                    x0, y0, x1, y1 = box
                    # nodes sharing this pyrender mesh are moved out of view meanwhile
                    twins = [n for j, n in enumerate(object_nodes)
                             if j != k and n.mesh is node.mesh]
                    for n in twins:
                        scene.set_pose(n, hidden_pose)
                    node.mesh.is_visible = True
                    cam_node.camera = self.camera(x0, y0)
                    r.viewport_width, r.viewport_height = x1 - x0, y1 - y0
                    # flat segmentation render: the same sampling as the instance-id pass
                    seg, crop = r.render(scene, flags=pyrender.RenderFlags.SEG,
                                         seg_node_map={node: WHITE})
                    node.mesh.is_visible = False
                    for n in twins:
                        scene.set_pose(n, np.asarray(objects[object_nodes.index(n)].pose, float))
                    full[y0:y1, x0:x1] = seg[..., 0] > 0
                    full_depth[y0:y1, x0:x1] = np.where(seg[..., 0] > 0, crop, 0.0)
                masks.append(full)
                depths.append(full_depth)
        finally:
            for m, vis in zip(meshes, previous, strict=True):
                m.is_visible = vis
            cam_node.camera = self.camera()
            r.viewport_width, r.viewport_height = self.width, self.height
        return masks, depths


class _OrderedNode(pyrender.Node):
    """A pyrender node whose hash is its position in our light list.

    pyrender keeps a scene's lights in sets and hands them to the shader in set order, which
    for plain nodes follows their memory addresses: the lights were summed in another order
    on every run, and a few pixels of an image came out one level apart. Equal hashes never
    meet: each scene's lights are numbered 0, 1, … (equality stays identity)."""

    def __init__(self, order: int, **kwargs):
        super().__init__(**kwargs)
        self._order = order

    def __hash__(self) -> int:
        return self._order


def colored_mesh(mesh: trimesh.Trimesh, rgb: Sequence[int] | np.ndarray) -> trimesh.Trimesh:
    """A copy of ``mesh`` with every vertex coloured ``rgb`` (uint8 triple, or (V, 3/4))."""
    out = mesh.copy()
    colors = np.asarray(rgb, dtype=np.uint8)
    if colors.ndim == 1:
        colors = np.tile(colors[:3], (len(out.vertices), 1))
    if colors.shape[1] == 3:
        colors = np.concatenate([colors, np.full((len(colors), 1), 255, np.uint8)], axis=1)
    out.visual = trimesh.visual.ColorVisuals(out, vertex_colors=colors)
    return out
