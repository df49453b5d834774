"""Test harness: CPU JAX with 8 fake devices, the persistent compilation cache, `slow` / `gpu` markers.

The environment is set before JAX is imported anywhere. Set POINTMAP_TEST_GPU=1 to keep JAX's default
platform (on the GPU machine) so that `gpu`-marked tests run there.
"""

import os
import pathlib

_REPO = pathlib.Path(__file__).resolve().parents[1]

if os.environ.get("POINTMAP_TEST_GPU") != "1":
    os.environ["JAX_PLATFORMS"] = "cpu"
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count=8".strip()
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_REPO / ".cache" / "jax"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import pytest  # noqa: E402

# Fixtures shared with the rest of the project (../shared next to the checkout; CI lays it out the same way).
SHARED = pathlib.Path(os.environ.get("POINTMAP_SHARED", _REPO.parent / "shared"))
OPENPI_FIXTURES = SHARED / "fixtures" / "openpi"
# Menagerie's franka_emika_panda/ for the `panda="menagerie"` tests (read through the mujoco-menagerie package).
os.environ.setdefault("MENAGERIE_ROOT", str(SHARED / "menagerie"))


def _has_gpu() -> bool:
    try:
        return any(d.platform == "gpu" for d in jax.devices())
    except RuntimeError:
        return False


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    # xdist (--dist loadgroup): a module's tests run in one worker, so its module fixtures are built once; modules
    # that declare the same XDIST_GROUP share a worker too, and with it the kitchens and programs they compile
    # (rollout._env, collect._env and their jitted functions are cached per process: a second compile is free)
    for item in items:
        group = getattr(item.module, "XDIST_GROUP", None) or item.nodeid.split("::")[0]
        item.add_marker(pytest.mark.xdist_group(group))
    if _has_gpu():
        return
    skip_gpu = pytest.mark.skip(reason="needs a GPU (run with POINTMAP_TEST_GPU=1 on the GPU machine)")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip_gpu)


@pytest.fixture(scope="session")
def openpi_fixtures() -> pathlib.Path:
    if not OPENPI_FIXTURES.is_dir():
        message = f"openpi fixtures not found at {OPENPI_FIXTURES} (set POINTMAP_SHARED)"
        if os.environ.get("CI"):
            pytest.fail(message)  # CI always has ../shared: a missing fixture there is an error, not a skip
        pytest.skip(message)
    return OPENPI_FIXTURES


@pytest.fixture(scope="session")
def menagerie_root() -> pathlib.Path:
    root = pathlib.Path(os.environ["MENAGERIE_ROOT"])
    if not (root / "franka_emika_panda" / "mjx_panda.xml").is_file():
        message = f"Menagerie's franka_emika_panda/ not found under MENAGERIE_ROOT={root}"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return root


@pytest.fixture(scope="session")
def debug_checkpoint(tmp_path_factory) -> pathlib.Path:
    """A 1-step `debug_pointmap` checkpoint (32 x 32 cameras), shared by the serving and evaluation tests."""
    import dataclasses

    import configs
    from pointmap_jax.training.train_loop import train

    base = configs.get_config("debug_pointmap")
    config = dataclasses.replace(
        base, exp_name="shared", num_train_steps=1, data=dataclasses.replace(base.data, image_size=32),
        checkpoint=dataclasses.replace(base.checkpoint, base_dir=str(tmp_path_factory.mktemp("ckpt"))),
        logging=dataclasses.replace(base.logging, save_camera_views=False),
    )  # fmt: skip
    train(config)
    return config.run_dir / "1"
