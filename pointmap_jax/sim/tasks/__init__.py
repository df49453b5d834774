"""Task registry: `TASKS[name]` -> Task (RoboCasa's instruction, initial-state sampler, success check, horizon).

One file per task family; each registers its tasks here on import.
"""

import dataclasses
from collections.abc import Callable

import jax

# init(key, model_handles, qpos) -> qpos with the task's fixture state; success(model_handles, data) -> bool.
InitFn = Callable[[jax.Array, dict, jax.Array], jax.Array]
SuccessFn = Callable[[dict, object], jax.Array]


@dataclasses.dataclass(frozen=True)
class Task:
    name: str
    family: str
    instruction: str
    horizon: int
    init: InitFn
    success: SuccessFn


TASKS: dict[str, Task] = {}


def register(task: Task) -> Task:
    if task.name in TASKS:
        raise ValueError(f"task {task.name!r} registered twice")
    TASKS[task.name] = task
    return task


from pointmap_jax.sim.tasks import drawers  # noqa: E402,F401  (registers the drawer tasks)
