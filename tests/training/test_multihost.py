"""Multi-host through jax.distributed: 2 processes x 2 CPU devices == 1 process x 4 devices."""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(tmp_path, processes: int, local_devices: int) -> dict:
    out, port = tmp_path / f"p{processes}.json", _free_port()
    # No persistent compilation cache: a cache hit in one process and a compile in the other deadlocks the run.
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tests.training.multihost_worker",
                str(i),
                str(processes),
                str(port),
                str(local_devices),
                str(out),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
        )
        for i in range(processes)
    ]
    try:
        logs = [p.communicate(timeout=600)[0] for p in procs]
    finally:
        for p in procs:  # never leave a hung worker behind
            p.kill()
    for p, log in zip(procs, logs, strict=True):
        assert p.returncode == 0, log[-3000:]
    return json.loads(out.read_text())


@pytest.mark.slow
def test_two_processes_match_one_process(tmp_path):
    multi = _run(tmp_path, processes=2, local_devices=2)
    single = _run(tmp_path, processes=1, local_devices=4)
    assert multi["devices"] == single["devices"] == 4
    np.testing.assert_allclose(multi["losses"], single["losses"], rtol=1e-5)
