"""Activation sharding constraints: inside `jax.set_mesh(mesh)` with the training mesh (data, fsdp), keep
activations sharded on their batch axis across all devices; a no-op without such a mesh (CPU tests,
single-device inference) or when the batch does not divide the device count."""

import jax
from jax.sharding import PartitionSpec

BATCH_AXES = ("data", "fsdp")


def constrain_batch(x: jax.Array) -> jax.Array:
    mesh = jax.sharding.get_abstract_mesh()
    if mesh.empty or not set(BATCH_AXES) <= set(mesh.axis_names):
        return x
    if x.shape[0] % (mesh.shape["data"] * mesh.shape["fsdp"]):
        return x
    return jax.lax.with_sharding_constraint(x, PartitionSpec(BATCH_AXES))
