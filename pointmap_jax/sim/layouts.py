"""Kitchen layouts that vary, as RoboCasa's do: module widths and fixture positions along the counter run drawn
from RoboCasa's ranges (docs/simulator.md, "Layouts"), a fixed set generated once from a constant seed so that
an index names the same kitchen everywhere (datasets record it; a stored episode re-renders from it).

Every layout has the same fixtures in the same order (drawer stack, sink, cooktop with the microwave above it,
then the single- and the double-door upper cabinet with the coffee machine under the latter), so every layout
compiles to a model of the same structure and one compiled env serves them all: what differs are positions and
sizes (`env.KitchenEnv.model`). What a layout draws (metres):

* the drawer stack's width from RoboCasa's drawer widths {0.425, 0.5, 0.6, 0.7} (its drawer and handle bar grow
  with it, and the drawer tasks' robot, standing beside the drawer, with them);
* the base modules between the stack and the sink and between the sink and the cooktop from RoboCasa's base
  cabinet module widths {0.35, 0.45, 0.5, 0.65};
* the upper cabinets' door widths (single 0.45-0.55, double 0.8-1.0) and the gaps beside them (0-0.2);
* the coffee machine's place under the double cabinet (+-0.1).

The last `len(UNSEEN_LAYOUTS)` layouts are held out for evaluation, as the held-out palettes and object instances
are (`layouts="unseen"`); training draws from the others (`layouts="seen"`). `layouts="fixed"` is the one
default `KitchenLayout`.
"""

import dataclasses

import numpy as np

from pointmap_jax.sim.fixtures import COOKTOP_HALF_Y, MICROWAVE, SINK_HALF_Y
from pointmap_jax.sim.kitchen import KitchenLayout

NUM_LAYOUTS = 12
UNSEEN_LAYOUTS = (10, 11)
SEEN_LAYOUTS = tuple(i for i in range(NUM_LAYOUTS) if i not in UNSEEN_LAYOUTS)
LAYOUTS = ("fixed", "seen", "unseen")
_SEED = 20261221
DRAWER_WIDTHS_M = (0.425, 0.5, 0.6, 0.7)
BASE_MODULE_WIDTHS_M = (0.35, 0.45, 0.5, 0.65)
_RUN_START_M = -2.40  # the drawer stack's right edge may come no nearer the run's end (y_min -2.45)
_PARKING_Y_M = 1.95  # the upper cabinets and the coffee machine end before the objects' parking zone (y > 2.05)


def _draw(rng: np.random.Generator) -> KitchenLayout:
    drawer_width = float(rng.choice(DRAWER_WIDTHS_M))
    drawer_y = _RUN_START_M + 0.02 + drawer_width / 2
    sink_y = drawer_y + drawer_width / 2 + 0.02 + float(rng.choice(BASE_MODULE_WIDTHS_M)) + SINK_HALF_Y + 0.02
    cooktop_y = sink_y + SINK_HALF_Y + 0.02 + float(rng.choice(BASE_MODULE_WIDTHS_M)) + COOKTOP_HALF_Y
    single_width = float(rng.uniform(0.45, 0.55))
    double_width = float(rng.uniform(0.8, 1.0))
    single_y = cooktop_y + MICROWAVE["width"] / 2 + float(rng.uniform(0.0, 0.2)) + single_width / 2
    double_y = single_y + single_width / 2 + float(rng.uniform(0.0, 0.2)) + double_width / 2
    return dataclasses.replace(
        KitchenLayout(), drawer_y=round(drawer_y, 4), drawer_width=drawer_width, sink_y=round(sink_y, 4),
        cooktop_y=round(cooktop_y, 4), single_cabinet_y=round(single_y, 4), single_cabinet_width=round(single_width, 4),
        double_cabinet_y=round(double_y, 4), double_cabinet_width=round(double_width, 4),
        coffee_y=round(double_y + float(rng.uniform(-0.1, 0.1)), 4),
    )  # fmt: skip


def varied_layouts() -> tuple[KitchenLayout, ...]:
    """The NUM_LAYOUTS varied layouts, always the same (drawn from a constant seed; draws whose upper row would
    reach the parking zone are drawn again)."""
    rng = np.random.default_rng(_SEED)
    out = []
    while len(out) < NUM_LAYOUTS:
        layout = _draw(rng)
        if layout.double_cabinet_y + layout.double_cabinet_width / 2 <= _PARKING_Y_M:
            out.append(layout)
    return tuple(out)


def layout_set(layouts: str) -> tuple[tuple[KitchenLayout, ...], tuple[int, ...]]:
    """(every layout an env of option `layouts` holds, the indices its episodes draw from)."""
    if layouts not in LAYOUTS:
        raise ValueError(f"layouts must be one of {LAYOUTS}, got {layouts!r}.")
    if layouts == "fixed":
        return (KitchenLayout(),), (0,)
    return varied_layouts(), SEEN_LAYOUTS if layouts == "seen" else UNSEEN_LAYOUTS
