"""Microwave button tasks (RoboCasa `kitchen_microwave.py`): TurnOnMicrowave / TurnOffMicrowave.

The microwave's running state is the `microwave_on` flag (RoboCasa's Python attribute), updated once per
control step by `tasks.update_flags`. TurnOn starts off with the door closed and succeeds when the microwave is
on and the gripper is more than 0.15 m from the start button; TurnOff starts on and needs it off and the
gripper 0.15 m from the stop button. Horizon 500.
"""

import jax.numpy as jnp

from pointmap_jax.sim.tasks import BUTTON_FAR_M, FLAGS, Task, flags_with, gripper_distance, register

ON = FLAGS.index("microwave_on")


def _init(on: bool):
    return lambda key, h, qpos: (qpos, jnp.int32(0), flags_with(microwave_on=on))


def _far(h, data, button):
    return gripper_distance(h, data, h["geoms"][button]) > BUTTON_FAR_M


register(Task(
    name="TurnOnMicrowave", category="Turn objects", family="kitchen",
    instructions=("press the start button on the microwave",), anchors=("microwave",), horizon=500,
    init=_init(False),
    success=lambda h, data, variant, flags: flags[ON] & _far(h, data, "microwave_start_button"),
))  # fmt: skip
register(Task(
    name="TurnOffMicrowave", category="Turn objects", family="kitchen",
    instructions=("press the stop button on the microwave",), anchors=("microwave",), horizon=500,
    init=_init(True),
    success=lambda h, data, variant, flags: ~flags[ON] & _far(h, data, "microwave_stop_button"),
))  # fmt: skip
