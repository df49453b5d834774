"""Device mesh (data, fsdp), rule-based parameter sharding, batch sharding.

The batch axis of every input is sharded over all devices (both mesh axes). Parameters and optimizer
state follow ordered (regex, rule) pairs (big_vision / openpi style): "fsdp" shards an array's largest
axis divisible by the fsdp size when the array is at least 2-D and `min_size_mbytes` large, else replicates;
"replicate" replicates.
"""

import re
from collections.abc import Sequence

import jax
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from pointmap_jax.training.config import ShardingConfig
from pointmap_jax.training.optimizer import path_str

DATA_AXES = ("data", "fsdp")


def make_mesh(cfg: ShardingConfig, devices: Sequence[jax.Device] | None = None) -> jax.sharding.Mesh:
    devices = list(devices if devices is not None else jax.devices())
    n = len(devices)
    if cfg.fsdp_devices <= 0 or n % cfg.fsdp_devices:
        raise ValueError(f"sharding.fsdp_devices={cfg.fsdp_devices} must divide the device count {n}.")
    shape = (n // cfg.fsdp_devices, cfg.fsdp_devices)
    return jax.sharding.Mesh(
        np.asarray(devices).reshape(shape), DATA_AXES, axis_types=(jax.sharding.AxisType.Auto,) * 2
    )


def partition_spec(
    shape: tuple[int, ...], itemsize: int, rule: str, fsdp: int, min_size_mbytes: float
) -> PartitionSpec:
    if rule == "replicate" or fsdp == 1 or len(shape) < 2:
        return PartitionSpec()
    if rule != "fsdp":
        raise ValueError(f"unknown sharding rule {rule!r}; use 'fsdp' or 'replicate'.")
    if np.prod(shape) * itemsize < min_size_mbytes * 2**20:
        return PartitionSpec()
    for axis in sorted(range(len(shape)), key=lambda a: -shape[a]):
        if shape[axis] % fsdp == 0:
            spec = [None] * len(shape)
            spec[axis] = "fsdp"
            return PartitionSpec(*spec)
    return PartitionSpec()


def tree_shardings(tree, mesh: jax.sharding.Mesh, cfg: ShardingConfig):
    """NamedShardings for every leaf of `tree` (arrays or ShapeDtypeStructs), by the config's rules."""
    rules = [(re.compile(pattern), rule) for pattern, rule in cfg.rules]
    fsdp = mesh.shape["fsdp"]

    def leaf_sharding(keypath, leaf):
        path = path_str(keypath)
        rule = next((r for pattern, r in rules if pattern.search(path)), "replicate")
        shape = tuple(getattr(leaf, "shape", ()))
        itemsize = np.dtype(getattr(leaf, "dtype", np.float32)).itemsize
        return NamedSharding(mesh, partition_spec(shape, itemsize, rule, fsdp, cfg.min_size_mbytes))

    return jax.tree_util.tree_map_with_path(leaf_sharding, tree)


def batch_sharding(mesh: jax.sharding.Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec(DATA_AXES))


def replicated(mesh: jax.sharding.Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def put_batch(local_batch: dict[str, np.ndarray], mesh: jax.sharding.Mesh) -> dict[str, jax.Array]:
    """This process's share of the global batch -> global arrays sharded on the batch axis."""
    sharding = batch_sharding(mesh)
    return {k: jax.make_array_from_process_local_data(sharding, v) for k, v in local_batch.items()}
