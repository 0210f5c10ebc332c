"""SceneRenderer: pixel convention, depth, ids, amodal masks, occlusion bookkeeping."""

import numpy as np
import pytest
import trimesh

from clutterkit.camera import PinholeCamera, look_at
from clutterkit.synth.render import Light, RenderObject, SceneRenderer, colored_mesh

K = PinholeCamera(96, 72, fx=100.0, fy=100.0).intrinsics()


@pytest.fixture(scope="module")
def renderer():
    r = SceneRenderer(96, 72, K)
    yield r
    r.close()


def plate(size_xy, rgb):
    return colored_mesh(trimesh.creation.box((size_xy[0], size_xy[1], 0.0005)), rgb)


def at(x, y, z):
    pose = np.eye(4)
    pose[:3, 3] = [x, y, z]
    return pose


def test_projection_follows_opencv_pixel_centres(renderer):
    # camera at the origin looking along +z (OpenCV frame = world frame)
    obj = RenderObject(plate((0.2, 0.1), (200, 50, 50)), at(0.103, 0.053, 1.0))
    res = renderer.render([obj], np.eye(4), [Light(direction=(0, 0, 1))])
    ys, xs = np.nonzero(res.amodal[0])
    # the plate spans u ∈ [47.5 + 0.3, 67.5 + 0.3], v ∈ [35.5 + 0.3, 45.5 + 0.3]
    assert abs(xs.min() - 48) <= 1 and abs(xs.max() - 67) <= 1
    assert abs(ys.min() - 36) <= 1 and abs(ys.max() - 45) <= 1
    assert abs(float(np.median(res.depth[res.visible(0)])) - 1.0) < 1e-3
    assert res.color[res.visible(0)].mean(0)[0] > res.color[res.visible(0)].mean(0)[1]


def test_ids_amodal_and_occlusion(renderer):
    back = RenderObject(plate((0.2, 0.1), (200, 50, 50)), at(0.0, 0.0, 1.0))
    front = RenderObject(plate((0.08, 0.08), (50, 200, 50)), at(0.05, 0.0, 0.9))
    aside = RenderObject(plate((0.05, 0.05), (50, 50, 200)), at(-0.3, -0.2, 1.0))
    cam = look_at((0, 0, 0), (0, 0, 1), up=(0, -1, 0))
    res = renderer.render([back, front, aside], cam, [Light(direction=(0, 0, 1))],
                          background=np.full((72, 96, 3), 77, np.uint8))
    assert set(np.unique(res.instance_ids)) == {0, 1, 2, 3}
    for k in range(3):
        vis = res.visible(k)
        assert not (vis & ~res.amodal[k]).any()  # visible ⊆ amodal
    assert res.occluded_by() == [[1], [], []]
    fractions = res.visible_fractions()
    assert fractions[0] == pytest.approx(res.visible(0).sum() / res.amodal[0].sum())
    assert 0.4 < fractions[0] < 0.95 and fractions[1] == pytest.approx(1.0, abs=0.02)
    assert res.depth_ranks()[1] == 0
    assert (res.color[0, 0] == 77).all() and np.median(res.color[res.instance_ids == 0]) == 77


def test_visibility_is_exact_at_silhouette_edges(renderer):
    # a sphere in front of a tilted plate, and a scenery bar in front of both
    sphere = colored_mesh(trimesh.creation.icosphere(subdivisions=3, radius=0.06), (50, 200, 50))
    tilt = at(0.0, 0.0, 1.0)
    tilt[:3, :3] = trimesh.transformations.rotation_matrix(0.5, [1, 1, 0])[:3, :3]
    back = RenderObject(plate((0.3, 0.2), (200, 50, 50)), tilt)
    front = RenderObject(sphere, at(0.02, 0.01, 0.85))
    bar = RenderObject(plate((0.02, 0.5), (90, 90, 90)), at(-0.06, 0.0, 0.7))
    res = renderer.render([back, front], np.eye(4), [Light(direction=(0, 0, 1))], scenery=[bar])
    union = res.amodal[0] | res.amodal[1]
    bar_alone = renderer.render([bar], np.eye(4), [Light(direction=(0, 0, 1))]).amodal[0]
    # every pixel some object covers belongs to one of them, unless the bar is in front
    assert np.array_equal(res.instance_ids > 0, union & ~bar_alone)
    for k in range(2):
        vis = res.visible(k)
        assert vis.sum() > 50
        assert not (vis & ~res.amodal[k]).any()
        # a visible pixel's depth is the object's own surface there, edges included
        assert np.array_equal(res.depth[vis], res.amodal_depth[k][vis])
    both = res.amodal[0] & res.amodal[1] & ~bar_alone
    nearer = np.where(res.amodal_depth[1] < res.amodal_depth[0], 2, 1)
    assert both.sum() > 50 and np.array_equal(res.instance_ids[both], nearer[both])
    assert res.occluded_by() == [[1], []]
    # the sphere's silhouette edge: a one-pixel ring where it meets the plate
    ring = res.amodal[1] & ~np.pad(res.amodal[1], 1)[2:, 1:-1] & ~bar_alone
    assert ring.any() and (res.instance_ids[ring] == 2).all()


def test_one_pinhole_camera_with_opencv_pixel_centres():
    assert np.array_equal(K, [[100.0, 0, 47.5], [0, 100.0, 35.5], [0, 0, 1]])  # (W-1)/2, (H-1)/2
    assert PinholeCamera(96, 72, cx=40.0, cy=30.0).intrinsics()[:2, 2].tolist() == [40.0, 30.0]
    from clutterkit.synth.cucumbers import CameraConfig as CucumberCamera
    from clutterkit.synth.ycb_config import CameraConfig as YcbCamera

    for camera in (CucumberCamera(), YcbCamera()):  # both generators use this one camera
        assert isinstance(camera, PinholeCamera)
        assert np.array_equal(camera.intrinsics(), PinholeCamera().intrinsics())
        assert camera.intrinsics()[0, 2] == (camera.width - 1) / 2


def test_lights_reach_the_shader_in_the_order_given(renderer):
    """pyrender hands a scene's lights to the shader in set order; ours follow the list, so
    the lights are summed in one order on every run (by memory address, a YCB image differed
    by one level in a few pixels from run to run)."""
    kinds = ["point", "directional", "spot", "directional", "point", "directional", "point"]
    lights = [Light(kind, intensity=1.0 + k, direction=(0.1 * k, 0, 1), position=(0, 0, -0.5))
              for k, kind in enumerate(kinds)]
    for _ in range(5):
        scene, _, _ = renderer._scene([], [], np.eye(4), lights, 0.3, (0, 0, 0))
        for nodes in (scene.directional_light_nodes, scene.point_light_nodes, scene.light_nodes):
            given = [n.light.intensity for n in nodes]
            assert given == sorted(given)
