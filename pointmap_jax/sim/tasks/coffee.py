"""Coffee tasks (RoboCasa `kitchen_coffee.py`). CoffeePressButton: the machine starts off; it latches on
(`coffee_on` flag) the first time a fingertip touches its start button; success needs it on and the gripper
at least 0.15 m from the button. Horizon 300.
"""

import jax.numpy as jnp

from pointmap_jax.sim.tasks import BUTTON_FAR_M, FLAGS, Task, gripper_distance, no_flags, register

ON = FLAGS.index("coffee_on")

register(Task(
    name="CoffeePressButton", category="Coffee", family="kitchen",
    instructions=("press the button on the coffee machine to serve coffee",), anchors=("coffee",), horizon=300,
    init=lambda key, h, qpos: (qpos, jnp.int32(0), no_flags()),
    success=lambda h, data, variant, flags: flags[ON]
    & (gripper_distance(h, data, h["geoms"]["coffee_start_button"]) >= BUTTON_FAR_M),
))  # fmt: skip
