"""The training loop behind `python train.py <config>`: validate, build the mesh and sharded state, load
weights, resume, then step / log / checkpoint until num_train_steps."""

import json
import logging
import math
import pathlib
import time

import jax
import numpy as np
from flax import nnx

from pointmap_jax import progress
from pointmap_jax.data import normalize as norm
from pointmap_jax.data.augment import augment_batch
from pointmap_jax.data.dataset import DemoDataset
from pointmap_jax.data.loader import Loader
from pointmap_jax.data.stats import dataset_stats
from pointmap_jax.data.synthetic import SyntheticKitchen
from pointmap_jax.models import policies
from pointmap_jax.models.observation import Observation
from pointmap_jax.models.tokenizer import PaligemmaTokenizer, WordHashTokenizer
from pointmap_jax.training import sharding, tracking
from pointmap_jax.training.checkpoints import Checkpointer, build_assets, prepare_run_dir
from pointmap_jax.training.config import TrainConfig
from pointmap_jax.training.optimizer import make_optimizer
from pointmap_jax.training.train_step import TrainState, init_train_state, make_train_step
from pointmap_jax.training.weights import load_initial_weights

log = logging.getLogger(__name__)
# the most steps the host dispatches ahead of reading their metrics: bounds the batches waiting on the device
MAX_UNREAD_STEPS = 32


class TrainingError(RuntimeError):
    """A run stopped on purpose (non-finite loss or gradient); the last good checkpoint is kept."""


def validate(config: TrainConfig) -> None:
    """Every check that can fail before compilation, with a message that says what to do."""
    devices = jax.device_count()
    if config.batch_size % devices:
        raise ValueError(
            f"batch_size={config.batch_size} is not divisible by the {devices} devices; use a multiple of {devices} "
            "(or fewer devices)."
        )
    if (config.batch_size // jax.process_count()) % config.accum_steps:
        raise ValueError(f"batch_size per process must be divisible by accum_steps={config.accum_steps}.")
    if config.batch_size // config.accum_steps % devices:
        raise ValueError(f"each microbatch (batch_size / accum_steps) must be divisible by the {devices} devices.")
    if config.resume and config.overwrite:
        raise ValueError("--resume and --overwrite are mutually exclusive.")
    _ = config.run_dir  # requires exp_name
    data = config.data
    if data.kind == "rlds":
        if not data.path:
            raise ValueError("data.kind='rlds' needs --data.path (a dataset written by the kitchen demo collector).")
        if not pathlib.Path(data.path).exists() and data.collect is None:
            raise FileNotFoundError(
                f"Dataset not found at {data.path!r}. Produce it with `python -m pointmap_jax.sim.collect --tasks all "
                f"--episodes-per-task 50 --camera-jitter low --out {data.path}` (the paper's H50 set), or import real "
                "data with `python -m pointmap_jax.data.import_rgbd`."
            )
        if data.tokenizer is not None and not pathlib.Path(data.tokenizer).is_file():
            raise FileNotFoundError(f"Tokenizer {data.tokenizer} not found (PaliGemma's paligemma_tokenizer.model).")
    if not 0.0 <= data.rerender_online <= 1.0:
        raise ValueError(f"data.rerender_online is a probability in [0, 1], got {data.rerender_online}.")
    if data.rerender_online and data.kind != "rlds":
        raise ValueError("data.rerender_online re-renders stored simulator states: it needs data.kind='rlds' "
                         "(kitchen demos from the collector); set it to 0 for synthetic data.")  # fmt: skip
    if data.norm_stats is not None and not pathlib.Path(data.norm_stats).is_file():
        raise FileNotFoundError(
            f"Normalisation stats {data.norm_stats} not found; compute them with "
            f"`python -m pointmap_jax.data.stats --config {config.name}`."
        )
    if config.weights.kind != "none" and (not config.weights.path or not pathlib.Path(config.weights.path).exists()):
        raise FileNotFoundError(
            f"Initial weights {config.weights.path!r} ({config.weights.kind}) not found; download or copy them "
            "there, or pass --weights.kind none"
            + (f" --freeze none (this config freezes {config.freeze!r}, which from random weights would stay random)."
               if config.freeze != "none" else ".")
        )  # fmt: skip


def make_dataset(config: TrainConfig):
    """The dataset and its normalisation stats (computed from the data when no stats file is configured)."""
    model, data = config.model, config.data
    if data.kind == "rlds":
        if not pathlib.Path(data.path).exists():
            from pointmap_jax.sim.collect import collect

            recipe = data.collect
            log.info("dataset %s missing: collecting %s", data.path, recipe)
            collect(list(recipe.tasks), recipe.episodes_per_task, recipe.camera_jitter, data.path,
                    image_size=recipe.image_size, seed=recipe.seed, rerender_views=recipe.rerender_views,
                    layouts=recipe.layouts, spawn_deviation_m=recipe.spawn_deviation_m)  # fmt: skip
        dataset = DemoDataset(data.path, horizon=model.action_horizon)
        state, actions = dataset.index["state"], dataset.index["action"]
    else:
        dataset = SyntheticKitchen(
            data.num_examples, image_size=data.image_size, horizon=model.action_horizon,
            prompt_len=model.max_token_len, seed=data.seed,
        )  # fmt: skip
        samples = [dataset[i] for i in range(len(dataset))]
        state, actions = np.stack([s["state"] for s in samples]), np.concatenate([s["actions"] for s in samples])
    if data.norm_stats is not None:
        stats = norm.load_norm_stats(data.norm_stats)
    else:
        stats = dataset_stats(state, actions)
    for problem in norm.check_stats(stats):
        log.warning("norm stats: %s", problem)
    if data.kind == "rlds":
        if data.tokenizer is not None:
            tokenizer = PaligemmaTokenizer(data.tokenizer, model.max_token_len)
        else:
            tokenizer = WordHashTokenizer(model.max_token_len, vocab_size=model.vocab_size)

        def tokenize(prompt: str, raw_state: np.ndarray):
            # pi0.5 reads the normalised, discretised state in its prompt: exactly what serving.Policy sends
            normed = (
                norm.normalize(raw_state, stats["state"], quantile=model.pi05) if model.discrete_state_input else None
            )
            return tokenizer.tokenize(prompt, normed)

        dataset.tokenize = tokenize
    return dataset, stats


def _online_rerender(config: TrainConfig, dataset):
    """The loader's viewpoint augmentation (`data.rerender_online`), or None."""
    if not config.data.rerender_online:
        return None
    from pointmap_jax.sim.rerender import OnlineRerender  # the simulator is imported only when it renders

    return OnlineRerender(
        dataset.episodes, probability=config.data.rerender_online, jitter=config.data.rerender_jitter,
        seed=config.seed,
    )  # fmt: skip


def _camera_views_png(batch: dict, model: policies.Model, path: pathlib.Path) -> None:
    """First batch's camera views (up to 4 examples): RGB row, and the pointmap as a colour image."""
    from PIL import Image

    slots = model.config.image_keys
    rows = [np.concatenate([batch[f"image/{k}"][i] for k in slots], axis=1) for i in range(min(4, len(batch["state"])))]
    if model.config.geometry.kind == "pointmap":
        obs = Observation.from_dict({k: v for k, v in batch.items() if k != "actions"})
        inputs = model.geometry_inputs(jax.tree.map(lambda x: x[:4], obs))
        size = rows[0].shape[0]
        for i in range(len(rows)):
            colour = [
                np.asarray(jax.image.resize((inputs[k][0][i] + 1) * 127.5, (size, size, 3), "nearest")).astype(np.uint8)
                for k in slots
            ]
            rows[i] = np.concatenate([rows[i], np.concatenate(colour, axis=1)], axis=0)
    Image.fromarray(np.concatenate(rows, axis=0)).save(path)


def read_metrics(infos: list[dict]) -> list[dict]:
    """The metrics of a window of steps, copied to the host in one transfer (it waits for the newest step)."""
    return jax.device_get(infos)


def train(config: TrainConfig, *, deadline: float | None = None) -> list[dict]:
    """Runs the configured training; returns the logged metric records.

    deadline: a `time.monotonic()` time by which the run must have returned: when the next step would end past
    it, the loop saves a checkpoint of the steps done and returns early (resume with `config.resume=True`)."""
    validate(config)
    run_dir = config.run_dir
    is_main = jax.process_index() == 0
    resume = prepare_run_dir(run_dir, resume=config.resume, overwrite=config.overwrite) if is_main else config.resume
    tracker = tracking.start(run_dir, enabled=config.wandb and is_main, name=config.exp_name or config.name,
                             config=config, project=config.logging.wandb_project, entity=config.logging.wandb_entity,
                             mode=config.logging.wandb_mode, resume=resume)  # fmt: skip
    try:
        return _train(config, run_dir, resume, tracker, deadline)
    finally:
        tracker.finish()


def _train(config: TrainConfig, run_dir: pathlib.Path, resume: bool, tracker: tracking.Tracker,
           deadline: float | None) -> list[dict]:  # fmt: skip
    is_main = jax.process_index() == 0
    mesh = sharding.make_mesh(config.sharding)
    dataset, stats = make_dataset(config)
    loader = Loader(
        dataset, global_batch=config.batch_size, seed=config.seed, process_index=jax.process_index(),
        process_count=jax.process_count(), camera_slots=config.data.camera_slots, stats=stats,
        quantile=config.model.pi05, action_dim=config.model.action_dim,
        action_frame_camera=config.data.action_frame_camera if config.data.action_frame == "camera" else None,
        cameras_off=config.data.cameras_off, augment_samples=_online_rerender(config, dataset),
    )  # fmt: skip

    with jax.set_mesh(mesh):
        model = policies.make_model(config.model, rngs=nnx.Rngs(config.seed))
        weight_summary = load_initial_weights(model, config.weights)
        graphdef, params = nnx.split(model, nnx.Param)
        del model
        param_shardings = sharding.tree_shardings(params, mesh, config.sharding)
        # Donated here and below: the state takes over the parameters' buffers instead of copying them. A copy
        # would hold the weights twice while the state is built (13 GB more for pi0.5 in float32) and leave the
        # freed originals as holes between the state's buffers, where the step's large activations don't fit.
        params = jax.device_put(params, param_shardings, donate=True)
        trainable = config.trainable()
        tx = make_optimizer(config.optimizer, config.schedule, trainable, params)
        abstract = jax.eval_shape(lambda p: init_train_state(p, tx, config.ema_decay is not None), params)
        state_shardings = sharding.tree_shardings(abstract, mesh, config.sharding)
        state = jax.jit(
            lambda p: init_train_state(p, tx, config.ema_decay is not None), out_shardings=state_shardings,
            donate_argnums=0,
        )(params)  # fmt: skip
        del params

        checkpointer = Checkpointer(run_dir, config.checkpoint)
        start = 0
        if resume:
            target = jax.tree.map(
                lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s), abstract, state_shardings
            )
            state, _ = checkpointer.restore(target)
            start = int(state.step)
            log.info("resumed from step %d of %s", start, run_dir)

        step_fn = make_train_step(graphdef, tx, ema_decay=config.ema_decay, accum_steps=config.accum_steps)

        def jitted_step(state: TrainState, batch: dict, rng: jax.Array):
            if config.data.augment:  # a key per step, independent of the step's noise and time samples
                batch = augment_batch(jax.random.fold_in(jax.random.fold_in(rng, 0xA06), state.step), batch)
            obs = Observation.from_dict({k: v for k, v in batch.items() if k != "actions"})
            return step_fn(state, obs, batch["actions"], rng)

        batch_sh, repl = sharding.batch_sharding(mesh), sharding.replicated(mesh)
        train_step = jax.jit(
            jitted_step, in_shardings=(state_shardings, batch_sh, repl), out_shardings=(state_shardings, repl),
            donate_argnums=0,
        )  # fmt: skip
        rng = jax.random.key(config.seed)
        schedule = config.schedule.create()
        # analytic FLOPs (MFU) where the family counts them (pi0 / pi0.5); otherwise step times and throughput only
        count_flops = policies.family(config.model).train_step_flops
        step_flops = count_flops(config.model, config.batch_size) if count_flops else None
        assets = build_assets(config, stats, weight_summary)
        metrics_path = run_dir / "metrics.jsonl"
        records: list[dict] = []
        last_log = time.perf_counter()
        pbar = progress.bar(range(start, config.num_train_steps), initial=start, total=config.num_train_steps,
                            enabled=is_main, desc=config.name)  # fmt: skip
        # grain reads the next batches on host threads while the device runs this step: batches are pure
        # functions of the step, so prefetching changes no result, and the loop waits only on a slower loader.
        batches = loader.iterate(start, config.num_train_steps, num_threads=config.data.loader_threads)

        def finish(step: int, info: dict) -> None:
            """Host work for a finished step, its metrics already on the host: the non-finite check and, at the
            log interval, the metrics record."""
            nonlocal last_log
            loss, grad_norm = float(info["loss"]), float(info["grad_norm"])
            if not (math.isfinite(loss) and math.isfinite(grad_norm)):
                checkpointer.close()
                raise TrainingError(  # steps counted from 1, as the logs and the checkpoints count them
                    f"Non-finite {'loss' if not math.isfinite(loss) else 'gradient norm'} at step {step + 1} "
                    f"(loss {loss}, grad norm {grad_norm}); stopped. The last good checkpoint in {run_dir} is "
                    f"step {checkpointer.latest_step()}. Check the norm stats (near-constant dims) and the LR."
                )
            done = step + 1
            if done % config.logging.log_interval == 0 or done == config.num_train_steps:
                now = time.perf_counter()
                steps_timed = done - (records[-1]["step"] if records else start)
                dt = (now - last_log) / max(steps_timed, 1)
                last_log = now
                record = {
                    "step": done, "loss": loss, "grad_norm": grad_norm, "param_norm": float(info["param_norm"]),
                    "learning_rate": float(schedule(step)), "seconds_per_step": dt,
                    "samples_per_s": config.batch_size / dt,
                }  # fmt: skip
                if step_flops is not None:
                    record["tflops_per_device"] = step_flops / dt / jax.device_count() / 1e12
                    record["mfu"] = step_flops / dt / jax.device_count() / (config.peak_tflops_per_device * 1e12)
                records.append(record)
                if is_main:
                    with metrics_path.open("a") as f:
                        f.write(json.dumps(record) + "\n")
                    tracker.log(record, step=done)
                    pbar.set_postfix(loss=f"{loss:.4f}", lr=f"{record['learning_rate']:.2e}")
                    if not pbar.interactive:  # a log file: one plain line per logged step
                        log.info("step %d/%d loss %.4f grad_norm %.3g lr %.2e %.3f s/step %.1f samples/s",
                                 done, config.num_train_steps, loss, grad_norm, record["learning_rate"], dt,
                                 record["samples_per_s"])  # fmt: skip

        # The host never waits for a step it does not need: the steps' metrics stay on the device, queued in
        # `pending`, and are read in one transfer only at a log interval, before a checkpoint (so a saved state
        # is always finite), at the end, and after MAX_UNREAD_STEPS (which bounds how far the host runs ahead,
        # and so how many batches wait on the device); the non-finite check names the first bad step read.
        # `seconds_per_step` is the device's pace between two reads (a read waits for the newest step); the
        # deadline check uses it, reading every step until the second step has given a pace without compilation.
        pending: list[tuple[int, dict]] = []
        seconds_per_step, last_read, last_read_step = None, time.monotonic(), start

        def read_pending() -> None:
            nonlocal seconds_per_step, last_read, last_read_step
            infos = read_metrics([info for _, info in pending])
            now = time.monotonic()
            seconds_per_step = (now - last_read) / (pending[-1][0] + 1 - last_read_step)
            last_read, last_read_step = now, pending[-1][0] + 1
            for (step, _), info in zip(pending, infos, strict=True):
                finish(step, info)
            pending.clear()

        for step in pbar:
            local = next(batches)
            if step == start and is_main and config.logging.save_camera_views:
                _camera_views_png(local, nnx.merge(graphdef, state.params), run_dir / "camera_views.png")
                tracker.image("camera_views", run_dir / "camera_views.png", step=step)
            state, info = train_step(state, sharding.put_batch(local, mesh), rng)
            pending.append((step, info))
            done = step + 1
            last = done == config.num_train_steps
            if deadline is not None and done - start <= 2:
                read_pending()
            out_of_time = (
                deadline is not None and not last
                and time.monotonic() + (len(pending) + 1) * seconds_per_step > deadline
            )  # fmt: skip
            save = config.checkpoint.enabled and (done % config.checkpoint.save_interval == 0 or last or out_of_time)
            log_due = done % config.logging.log_interval == 0 or len(pending) >= MAX_UNREAD_STEPS
            if pending and (save or out_of_time or last or log_due):  # empty when the deadline's reads took it
                read_pending()
            if save:
                checkpointer.save(done, state, assets)
            if out_of_time:
                log.info("stopping at step %d of %d: the deadline is near (resume to continue)", done,
                         config.num_train_steps)  # fmt: skip
                break
        checkpointer.close()
    return records
