"""Microwave button tasks (RoboCasa `kitchen_microwave.py`): TurnOnMicrowave / TurnOffMicrowave.

The microwave's running state is the `microwave_on` flag (RoboCasa's Python attribute), updated once per
control step by `tasks.update_flags`. TurnOn starts off with the door closed and succeeds when the microwave is
on and the gripper is more than 0.15 m from the start button; TurnOff starts on and needs it off and the
gripper 0.15 m from the stop button. Horizon 500. The experts press the button with the closed fingertips
pointing at the microwave's front panel, then back off.
"""

import jax.numpy as jnp

from pointmap_jax.sim.tasks import BUTTON_FAR_M, FLAGS, Task, flags_with, gripper_distance, register
from pointmap_jax.sim.tasks.waypoints import CLOSE, v, waypoints

ON = FLAGS.index("microwave_on")


def _init(on: bool):
    return lambda key, h, qpos: (qpos, jnp.int32(0), flags_with(microwave_on=on))


def _far(h, data, button: int):
    return gripper_distance(h, data, button) > BUTTON_FAR_M


def _press_front(button, depth=0.012):
    """Press a button on a front (-x facing) panel with the closed fingertips pointing at it, then back off."""
    before = button + v(-0.08, 0, 0.0)
    return waypoints(
        (before + v(-0.05, 0, -0.10), CLOSE, 0.0, 0.03, 60),
        (before, CLOSE, 0.0, 0.01, 60),
        (button + v(depth, 0, 0), CLOSE, 0.0, 0.004, 30),
        (before + v(-0.15, 0, -0.05), CLOSE, 0.0, 0.02, 60),
        pitch=1.0,
    )


def _microwave_on(h, data, variant):
    return _press_front(data.geom_xpos[h.buttons.microwave_start])


def _microwave_off(h, data, variant):
    return _press_front(data.geom_xpos[h.buttons.microwave_stop])


register(Task(
    name="TurnOnMicrowave", category="Turn objects", family="kitchen",
    instructions=("press the start button on the microwave",), anchors=("microwave",), horizon=500,
    init=_init(False),
    success=lambda h, data, variant, flags: flags[ON] & _far(h, data, h.buttons.microwave_start),
    expert=_microwave_on,
))  # fmt: skip
register(Task(
    name="TurnOffMicrowave", category="Turn objects", family="kitchen",
    instructions=("press the stop button on the microwave",), anchors=("microwave",), horizon=500,
    init=_init(True),
    success=lambda h, data, variant, flags: ~flags[ON] & _far(h, data, h.buttons.microwave_stop),
    expert=_microwave_off,
))  # fmt: skip
