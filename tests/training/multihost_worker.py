"""Worker for test_multihost: one process of a `jax.distributed` run of the debug config on CPU.

python -m tests.training.multihost_worker PROCESS_ID NUM_PROCESSES PORT DEVICES_PER_PROCESS OUT_JSON
"""

import dataclasses
import json
import os
import sys
import tempfile


def main() -> None:
    process_id, num_processes, port, local_devices, out = sys.argv[1:6]
    os.environ["JAX_PLATFORMS"] = "cpu"
    os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={local_devices}"
    import jax

    if int(num_processes) > 1:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(f"127.0.0.1:{port}", num_processes=int(num_processes), process_id=int(process_id))
    import configs
    from pointmap_jax.training.config import CheckpointConfig, ShardingConfig
    from pointmap_jax.training.train_loop import train

    config = configs.get_config("debug")
    config = dataclasses.replace(
        config,
        exp_name="mh",
        num_train_steps=3,
        data=dataclasses.replace(config.data, image_size=32),
        sharding=ShardingConfig(fsdp_devices=2, min_size_mbytes=0.0),
        checkpoint=CheckpointConfig(enabled=False, base_dir=tempfile.mkdtemp()),
        logging=dataclasses.replace(config.logging, save_camera_views=False),
    )
    records = train(config)
    if jax.process_index() == 0:
        with open(out, "w") as f:
            json.dump({"losses": [r["loss"] for r in records], "devices": jax.device_count()}, f)


if __name__ == "__main__":
    main()
