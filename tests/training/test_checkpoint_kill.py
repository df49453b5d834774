"""A process killed while an (async) checkpoint save is in flight leaves the previous step loadable."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

from pointmap_jax.training.checkpoints import Checkpointer
from pointmap_jax.training.config import CheckpointConfig
from pointmap_jax.training.train_step import TrainState

_WORKER = r"""
import os, signal, sys
os.environ["JAX_PLATFORMS"] = "cpu"
import jax.numpy as jnp
from pointmap_jax.training.checkpoints import Checkpointer
from pointmap_jax.training.config import CheckpointConfig
from pointmap_jax.training.train_step import TrainState

def state(step, fill):
    big = jnp.full((64, 1024, 1024), fill, jnp.float32)  # 256 MB: the async write takes a while
    return TrainState(step=jnp.int32(step), params={"w": big}, opt_state={"m": jnp.full((4,), fill)})

ck = Checkpointer(sys.argv[1], CheckpointConfig(max_to_keep=3, keep_period=None, async_save=True))
ck.save(1, state(1, 1.0), {"note": "one"})
ck.wait()
ck.save(2, state(2, 2.0), {"note": "two"})
os.kill(os.getpid(), signal.SIGKILL)  # dies while step 2 is being written
"""


def test_kill_during_save_keeps_previous_checkpoint(tmp_path):
    run = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-c", _WORKER, str(run)], capture_output=True, text=True)
    assert proc.returncode == -9, proc.stderr[-2000:]
    ck = Checkpointer(run, CheckpointConfig(max_to_keep=3, keep_period=None))
    assert ck.latest_step() == 1
    abstract = TrainState(
        step=jax.ShapeDtypeStruct((), jnp.int32),
        params={"w": jax.ShapeDtypeStruct((64, 1024, 1024), jnp.float32)},
        opt_state={"m": jax.ShapeDtypeStruct((4,), jnp.float32)},
    )
    state, assets = ck.restore(abstract)
    assert int(state.step) == 1 and assets["note"] == "one"
    assert float(state.params["w"][0, 0, 0]) == 1.0 and np.all(np.asarray(state.opt_state["m"]) == 1.0)
    ck.close()
