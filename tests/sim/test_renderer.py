"""The pure-JAX ray caster against MuJoCo's own OpenGL renderer (EGL), and the camera conventions."""

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from pointmap_jax import geometry as geo
from pointmap_jax.sim.renderer import RenderScene, hull_planes, render
from tests.sim.mujoco_reference import depth_and_geom_ids

COUNTER_TOP = 0.92
XML = f"""
<mujoco>
  <visual><map znear="0.002" zfar="50"/></visual>
  <asset>
    <!-- vertices only: MuJoCo renders their convex hull, which the ray caster traces as half-spaces -->
    <mesh name="gem" vertex="0.06 0 0  -0.05 0.02 0.01  0 0.07 -0.02  0.01 -0.06 0.03  0 0 0.08  0.02 0.01 -0.07
                             0.04 0.04 0.04  -0.03 -0.04 -0.03"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.1" rgba="0.5 0.5 0.5 1"/>
    <geom name="counter" type="box" pos="0.6 0 {COUNTER_TOP / 2}" size="0.3 0.6 {COUNTER_TOP / 2}"
          rgba="0.8 0.7 0.6 1"/>
    <geom name="ball" type="sphere" pos="0.5 0.2 1.0" size="0.06" rgba="1 0 0 1"/>
    <geom name="egg" type="ellipsoid" pos="0.7 -0.2 1.0" size="0.05 0.08 0.04" euler="0.3 0.2 0.5" rgba="0 1 0 1"/>
    <geom name="can" type="cylinder" pos="0.45 -0.05 1.0" size="0.04 0.08" euler="0 0.4 0" rgba="0 0 1 1"/>
    <geom name="pill" type="capsule" pos="0.75 0.25 0.97" size="0.03 0.07" euler="1.2 0 0.3" rgba="1 1 0 1"/>
    <geom name="gem" type="mesh" mesh="gem" pos="0.55 -0.3 1.05" euler="0.4 -0.3 0.9" rgba="1 0 1 1"/>
    <geom name="tile" type="plane" pos="0.2 -0.4 {COUNTER_TOP + 1e-3}" size="0.08 0.08 0.1" rgba="0 1 1 1"/>
    <body name="base" pos="0.1 -0.1 0.4" quat="0.9238795 0 0 0.3826834">
      <camera name="cam" pos="-0.4 0.5 1.2" xyaxes="-0.4 -0.9 0 0.5 -0.2 0.84" fovy="60"/>
      <camera name="side" pos="0.0 -0.9 0.9" xyaxes="1 0 0 0 0.5 0.86" fovy="45"/>
    </body>
  </worldbody>
</mujoco>"""
H, W = 96, 128


@pytest.fixture(scope="module")
def scene():
    os.environ.setdefault("MUJOCO_GL", "egl")
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.mark.parametrize("camera", ["cam", "side"])
def test_matches_mujoco_renderer(scene, camera):
    model, data = scene
    cam = model.camera(camera)
    ref_depth, ref_ids = depth_and_geom_ids(model, data, camera, H, W)
    rgb, depth, ids = jax.jit(render, static_argnums=(0, 6, 7))(
        RenderScene.from_model(model), data.geom_xpos, data.geom_xmat, data.cam_xpos[cam.id],
        data.cam_xmat[cam.id].reshape(3, 3), float(model.cam_fovy[cam.id]), H, W,
    )  # fmt: skip
    depth, ids = np.asarray(depth), np.asarray(ids)
    assert (ids == ref_ids).mean() >= 0.99
    both = (ids >= 0) & (ref_ids >= 0)
    err = np.abs(depth - ref_depth)[both]
    assert np.median(err) < 1e-4 and (err < 0.01).mean() >= 0.99
    assert len(np.unique(ids[ids >= 0])) >= 5  # the primitives are really in view
    assert (ref_ids == model.geom("gem").id).sum() > 20  # and so is the mesh
    assert rgb.shape == (H, W, 3) and rgb.dtype == jnp.uint8 and np.asarray(rgb)[ids >= 0].max() > 0


def test_unprojected_depth_lands_on_the_counter_top(scene):
    """Rendered depth + intrinsics_from_fovy + mujoco_cam_to_base put counter-top pixels at its height."""
    model, data = scene
    cam, base = model.camera("cam"), model.body("base")
    _, depth, ids = render(RenderScene.from_model(model), data.geom_xpos, data.geom_xmat, data.cam_xpos[cam.id],
                           data.cam_xmat[cam.id].reshape(3, 3), float(model.cam_fovy[cam.id]), H, W)  # fmt: skip
    k = geo.intrinsics_from_fovy(float(model.cam_fovy[cam.id]), H, W)
    cam_to_base = geo.mujoco_cam_to_base(
        data.cam_xpos[cam.id], data.cam_xmat[cam.id], data.xpos[base.id], data.xmat[base.id]
    )
    points, valid = geo.pointmap(depth, jnp.asarray(k), cam_to_base, frame="base")
    world = np.asarray(geo.transform_points(geo.make_pose(jnp.asarray(data.xmat[base.id].reshape(3, 3)),
                                                          jnp.asarray(data.xpos[base.id])), points))  # fmt: skip
    top = (np.asarray(ids) == model.geom("counter").id) & np.asarray(valid)
    # the top face, not the counter's sides (whose points lie on the box's x / y boundary)
    top &= (np.abs(world[..., 0] - 0.6) < 0.29) & (np.abs(world[..., 1]) < 0.59)
    assert top.sum() > 200
    assert np.abs(world[top][:, 2] - COUNTER_TOP).max() < 2e-3
    # the same with MuJoCo's own depth image: the pinhole convention matches MuJoCo's renderer
    ref_depth, _ = depth_and_geom_ids(model, data, "cam", H, W)
    points, _ = geo.pointmap(jnp.asarray(ref_depth), jnp.asarray(k), cam_to_base, frame="base")
    world = np.asarray(geo.transform_points(geo.make_pose(jnp.asarray(data.xmat[base.id].reshape(3, 3)),
                                                          jnp.asarray(data.xpos[base.id])), points))  # fmt: skip
    assert np.abs(world[top][:, 2] - COUNTER_TOP).max() < 2e-3


def test_batched_render_of_arbitrary_poses(scene):
    """vmap over several camera poses of one state (viewpoint augmentation); each equals its single render."""
    model, data = scene
    cam = model.camera("cam")
    rs = RenderScene.from_model(model)
    rot = data.cam_xmat[cam.id].reshape(3, 3)
    poses = jnp.asarray(np.stack([data.cam_xpos[cam.id] + off for off in ([0, 0, 0], [0.05, 0, 0], [0, -0.05, 0.02])]))
    # jitted: run op by op, the ray caster (and its vmap) costs hundreds of small compiles
    one = jax.jit(lambda p: render(rs, data.geom_xpos, data.geom_xmat, p, rot, 60.0, 32, 40))
    batched = jax.jit(jax.vmap(one))(poses)
    for i in range(3):
        single = one(poses[i])
        np.testing.assert_array_equal(np.asarray(batched[1][i]), np.asarray(single[1]))
    assert not np.array_equal(np.asarray(batched[1][0]), np.asarray(batched[1][1]))


def test_unsupported_visible_geoms_are_named():
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><asset><hfield name="h" nrow="2" ncol="2" size="1 1 0.1 0.1"/></asset>'
        '<worldbody><geom type="hfield" hfield="h"/></worldbody></mujoco>'
    )
    with pytest.raises(ValueError, match="mjGEOM_HFIELD"):
        RenderScene.from_model(model)


def test_reduced_hull_contains_the_mesh():
    """A hull with more faces than the budget keeps its largest faces plus its bounding box: every vertex stays
    inside, the set is bounded by the box, and with budget to spare the planes are the hull's own."""
    rng = np.random.default_rng(0)
    points = rng.normal(size=(300, 3)) * np.array([0.05, 0.02, 0.08])
    planes = hull_planes(points, max_planes=16)
    assert planes.shape == (16, 4)
    np.testing.assert_allclose(np.linalg.norm(planes[:, :3], axis=1), 1.0, atol=1e-6)
    assert (points @ planes[:, :3].T <= planes[:, 3] + 1e-6).all()
    for axis in range(3):  # the bounding box's six planes are among them
        for sign, bound in ((1.0, points[:, axis].max()), (-1.0, -points[:, axis].min())):
            normal = np.eye(3)[axis] * sign
            assert np.any(np.all(np.isclose(planes, [*normal, bound], atol=1e-6), axis=1))
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    exact = hull_planes(cube, max_planes=8)  # 6 faces (12 coplanar triangles merged) and padding
    assert len({tuple(p) for p in exact}) == 6 and np.allclose(np.abs(exact[:, 3]), 1.0)
