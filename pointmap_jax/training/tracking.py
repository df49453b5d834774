"""Optional Weights & Biases tracking for `train.py --wandb` and `eval.py --wandb`.

Off by default: without the flag nothing imports wandb. With it, a training run logs its config, every
logged metric record (the same as `metrics.jsonl`) and the first batch's camera-view montage; the wandb run
id is kept in the run directory (`wandb_run_id`), so `--resume` continues the same wandb run. The mode
follows `WANDB_MODE` (e.g. `offline`: the run is written under the run directory's `wandb/` and can be
uploaded later with `wandb sync`), or `--logging.wandb-mode`. Install with `pip install wandb` (or the
project's `tracking` extra).
"""

import dataclasses
import os
import pathlib
import secrets
from collections.abc import Mapping

RUN_ID_FILE = "wandb_run_id"


class Tracker:
    """A wandb run, or nothing (`enabled=False`): every method is then a no-op."""

    def __init__(self, run=None):
        self._run = run

    @property
    def enabled(self) -> bool:
        return self._run is not None

    def log(self, record: Mapping, step: int) -> None:
        if self._run is not None:
            self._run.log({k: v for k, v in record.items() if k != "step"}, step=step)

    def image(self, name: str, path: str | pathlib.Path, step: int) -> None:
        if self._run is not None:
            import wandb

            self._run.log({name: wandb.Image(str(path))}, step=step)

    def table(self, name: str, columns: list[str], rows: list[list], step: int | None = None) -> None:
        if self._run is not None:
            import wandb

            self._run.log({name: wandb.Table(columns=columns, data=rows)}, step=step)

    def video(self, name: str, path: str | pathlib.Path, step: int | None = None) -> None:
        if self._run is not None:
            import wandb

            self._run.log({name: wandb.Video(str(path), format="mp4")}, step=step)

    def summary(self, values: Mapping) -> None:
        if self._run is not None:
            self._run.summary.update(dict(values))

    def finish(self) -> None:
        if self._run is not None:
            self._run.finish()
            self._run = None


def _wandb():
    try:
        import wandb
    except ImportError:
        raise SystemExit("--wandb needs the wandb package: pip install wandb (or pip install -e '.[tracking]')") \
            from None  # fmt: skip
    return wandb


def start(run_dir: pathlib.Path, *, enabled: bool, name: str, config, project: str, entity: str | None = None,
          mode: str | None = None, job_type: str = "train", resume: bool = False) -> Tracker:  # fmt: skip
    """Starts (or, with `resume` and a kept run id, continues) the wandb run of `run_dir`.

    config: a dataclass (or mapping) logged as the run's config; mode: "online" / "offline" / "disabled", or
    None for WANDB_MODE's (online when unset)."""
    if not enabled:
        return Tracker()
    wandb = _wandb()
    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    id_file = run_dir / RUN_ID_FILE
    run_id = id_file.read_text().strip() if resume and id_file.is_file() else secrets.token_hex(4)
    id_file.write_text(run_id + "\n")
    values = dataclasses.asdict(config) if dataclasses.is_dataclass(config) else dict(config)
    mode = mode or os.environ.get("WANDB_MODE") or "online"
    run = wandb.init(project=project, entity=entity, name=name, id=run_id, resume="allow", dir=str(run_dir),
                     config=values, job_type=job_type, mode=mode)  # fmt: skip
    return Tracker(run)
