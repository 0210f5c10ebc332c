"""The simulation world: place, drop, settle, push, gather, remove, poses, shape cache."""

import numpy as np
import pytest
import trimesh

from clutterkit.synth.physics import (
    RigidBody,
    SettleOptions,
    ShapeCache,
    World,
    drop_and_settle,
    make_box_container,
)


def box_body(size=(0.06, 0.04, 0.03), key=None, offset=(0.0, 0.0, 0.0)):
    """A box whose mesh frame is offset from its centre (so the COM offset is exercised)."""
    mesh = trimesh.creation.box(extents=size)
    mesh.apply_translation(offset)
    return RigidBody(mesh, mass=0.2, friction=0.6, shape_key=key)


def at(x, y, z, yaw=0.0):
    pose = np.eye(4)
    pose[:3, :3] = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])[:3, :3]
    pose[:3, 3] = [x, y, z]
    return pose


def test_place_and_read_back_the_mesh_frame_pose():
    with World() as world:
        world.add_container(make_box_container((0.4, 0.3), 0.0))
        pose = at(0.05, -0.02, 0.1, yaw=0.7)
        handle = world.place(box_body(offset=(0.02, 0.01, 0.0)), pose)
        assert world.bodies == [handle]
        assert np.allclose(world.pose(handle), pose, atol=1e-6)


def test_settle_stops_when_bodies_rest_and_reports_the_cap():
    opt = SettleOptions(max_settle_steps=2000)
    with World(opt) as world:
        world.add_container(make_box_container((0.4, 0.3), 0.0))
        handle = world.place(box_body(offset=(0.01, 0.0, 0.0)), at(0.0, 0.0, 0.05))
        settled, steps = world.settle()
        assert settled and steps < 2000 and steps % opt.check_every == 0
        # resting on the floor: the box centre 1.5 cm up, the mesh offset kept
        assert world.pose(handle)[2, 3] == pytest.approx(0.015, abs=0.002)
    with World(SettleOptions(max_settle_steps=20)) as world:
        world.add_container(make_box_container((0.4, 0.3), 0.0))
        world.place(box_body(), at(0.0, 0.0, 0.3))  # still falling after 20 steps
        assert world.settle() == (False, 20)


def test_push_moves_a_body_by_the_distance_along_the_direction():
    with World() as world:
        world.add_container(make_box_container((0.6, 0.6), 0.0))
        handle = world.place(box_body(), at(0.0, 0.0, 0.015))
        world.settle()
        before = world.pose(handle)
        moved = world.push(handle, direction=(3.0, 4.0), distance=0.05, speed=0.1)
        world.settle()
        after = world.pose(handle)
        assert moved == pytest.approx(0.05, abs=1e-3)
        shift = after[:2, 3] - before[:2, 3]
        assert np.allclose(shift, 0.05 * np.array([0.6, 0.8]), atol=4e-3)
        with pytest.raises(ValueError):
            world.push(handle, direction=(0.0, 0.0), distance=0.05)


def test_push_stops_at_a_wall():
    with World() as world:
        world.add_container(make_box_container((0.2, 0.2), 0.1))
        handle = world.place(box_body(), at(0.0, 0.0, 0.015))
        moved = world.push(handle, direction=(1.0, 0.0), distance=0.3, speed=0.2)
        # the inner wall is 0.1 m from the centre, the box 0.03 m half-long
        assert moved == pytest.approx(0.07, abs=0.01)


def test_gather_and_remove():
    with World() as world:
        world.add_container(make_box_container((0.6, 0.6), 0.0))
        a = world.place(box_body(), at(-0.2, 0.0, 0.015))
        b = world.place(box_body(), at(0.2, 0.05, 0.015))
        world.gather([a, b], centre=(0.0, 0.0), speed=0.25, steps=200)
        gap = np.linalg.norm(world.pose(a)[:2, 3] - world.pose(b)[:2, 3])
        assert gap < 0.12
        world.remove(a)
        assert world.bodies == [b] and len(world.poses()) == 1


def test_drop_is_deterministic_inside_the_box_and_the_cache_changes_nothing():
    box = make_box_container((0.3, 0.2), 0.1)
    opt = SettleOptions(max_settle_steps=1500, bodies_per_wave=2)

    def run(shapes, key):
        bodies = [box_body(key=key) for _ in range(4)]
        return drop_and_settle(bodies, box, np.random.default_rng(5), opt, shapes)

    first = run(None, None)
    cache = ShapeCache()
    cached = run(cache, "box")
    assert len(cache) == 1
    again = run(cache, "box")
    assert first.settled and all(first.inside)
    for a, b, c in zip(first.poses, cached.poses, again.poses, strict=True):
        assert np.array_equal(a, b) and np.array_equal(b, c)
        assert a[2, 3] < 0.1 and box.contains_xy(a[None, :3, 3])[0]


def u_shape_parts():
    """A U of three boxes (floor 10 × 4 × 1 cm, two 1-cm walls rising 4 cm above it) as
    convex vertex sets; the mesh spans z −0.5 to 4.5 cm."""
    floor = trimesh.creation.box(extents=(0.10, 0.04, 0.01))
    walls = []
    for x in (-0.045, 0.045):
        wall = trimesh.creation.box(extents=(0.01, 0.04, 0.04))
        wall.apply_translation((x, 0.0, 0.025))
        walls.append(wall)
    parts = [floor, *walls]
    return trimesh.util.concatenate(parts), [np.asarray(p.vertices) for p in parts]


@pytest.mark.parametrize("compound", [True, False])
def test_a_body_of_convex_pieces_stays_concave_as_one_compound_or_linked(compound):
    """Several pieces: one body with a compound shape (no links), or the older fixed links;
    either way a ball dropped into the U rests inside it, below the walls' tops."""
    mesh, parts = u_shape_parts()
    with World(SettleOptions(compound=compound)) as world:
        world.add_container(make_box_container((0.4, 0.3), 0.0))
        cup = world.place(RigidBody(mesh, collision_parts=parts, mass=0.3, shape_key="u"),
                          at(0.0, 0.0, 0.005))
        ball = world.place(RigidBody(trimesh.creation.icosphere(radius=0.012), mass=0.01),
                           at(0.0, 0.0, 0.08))
        world.settle()
        import pybullet

        assert (pybullet.getNumJoints(cup, physicsClientId=world.client) == 0) is compound
        # resting on the table: the U spans z 0-5 cm (Bullet's AABBs add a few mm of margin)
        bottom, top = world.z_range(cup)
        assert top == pytest.approx(0.05, abs=0.005)
        assert bottom == pytest.approx(0.0, abs=0.005)
        z = world.centre_of_mass(ball)[2]
        assert 0.01 + 0.012 - 0.003 < z < 0.05  # on the U's floor, between its walls


def test_a_resting_world_settles_after_the_fewest_checks_and_jitter_is_not_motion():
    opt = SettleOptions()
    with World(opt) as world:
        world.add_container(make_box_container((0.4, 0.3), 0.0))
        handle = world.place(box_body(), at(0.0, 0.0, 0.05))
        world.settle()
        assert world.settle() == (True, opt.check_every * opt.rest_checks)
        # a body rocking in place (speeds that reverse every check) moves nothing on the net
        state = world._base_state(handle)
        assert world._resting(state, state, 0.04)
        moved = (state[0] + [0.01, 0.0, 0.0], state[1])
        assert not world._resting(state, moved, 0.04)  # 1 cm in 40 ms: 0.25 m/s
