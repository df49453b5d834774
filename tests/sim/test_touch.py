"""The fingertip-touch test (oriented-box overlap) against MuJoCo's own signed geom distance."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from pointmap_jax.sim.tasks import boxes_overlap

XML = """<mujoco><worldbody>
  <body name="a" mocap="true"><geom name="a" type="box" size="0.03 0.02 0.01"/></body>
  <body name="b" mocap="true"><geom name="b" type="box" size="0.01 0.006 0.02"/></body>
</worldbody></mujoco>"""


def test_box_overlap_matches_mujoco_geom_distance():
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    overlap = jax.jit(boxes_overlap)
    agree, positives, evaluated = 0, 0, 0
    trials = 300
    for _ in range(trials):
        data.mocap_pos[0] = rng.uniform(-0.01, 0.01, 3)
        data.mocap_pos[1] = data.mocap_pos[0] + rng.uniform(-0.05, 0.05, 3)
        for i in range(2):
            q = rng.normal(size=4)
            data.mocap_quat[i] = q / np.linalg.norm(q)
        mujoco.mj_forward(model, data)
        distance = mujoco.mj_geomDistance(model, data, 0, 1, 0.2, None)
        if abs(distance) < 1e-4:  # touching within rounding: either answer is right
            continue
        ours = overlap(*(jnp.asarray(x, jnp.float32) for x in (
            data.geom_xpos[0], data.geom_xmat[0].reshape(3, 3), model.geom_size[0],
            data.geom_xpos[1], data.geom_xmat[1].reshape(3, 3), model.geom_size[1],
        )))  # fmt: skip
        evaluated += 1
        agree += bool(ours) == (distance < 0)
        positives += distance < 0
    assert agree == evaluated, f"{evaluated - agree} of {evaluated} disagree"
    assert evaluated > 250 and 30 < positives < evaluated - 30  # both outcomes exercised
