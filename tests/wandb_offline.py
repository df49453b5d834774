"""Reads a wandb offline run (`run-<id>.wandb`) back, independently of the wandb SDK's writer.

The file is wandb's transaction log: a 7-byte header (":W&B", magic 0xBEE1, version 0), then LevelDB-log
framing in 32 KiB blocks (each chunk: crc32c [4], length [2, little endian], type [1]: 1 full, 2 first,
3 middle, 4 last; a block tail shorter than a chunk header is zero padding) around serialised
`wandb_internal_pb2.Record` protobufs.
"""

import json
import pathlib
import time

BLOCK = 32 * 1024
HEADER = 7


def records(path: str | pathlib.Path, wait_s: float = 60.0) -> list:
    """The records of a finished run. wandb's service process writes the file after `run.finish()` returns (seen
    once in CI: the log read back right after finish held no run record yet), so this waits up to `wait_s` for
    the closing `exit` record."""
    deadline = time.monotonic() + wait_s
    while True:
        out = _parse(path)
        if (out and out[-1].WhichOneof("record_type") == "exit") or time.monotonic() > deadline:
            return out
        time.sleep(0.2)


def _parse(path: str | pathlib.Path) -> list:
    from wandb.proto import wandb_internal_pb2 as pb

    raw = pathlib.Path(path).read_bytes()
    assert raw[:4] == b":W&B", f"{path} is not a wandb transaction log"
    out, pos, pending = [], HEADER, b""
    while pos + 7 <= len(raw):
        left = BLOCK - pos % BLOCK
        if left < 7:  # block tail padding
            pos += left
            continue
        length, kind = int.from_bytes(raw[pos + 4 : pos + 6], "little"), raw[pos + 6]
        payload = raw[pos + 7 : pos + 7 + length]
        pos += 7 + length
        if kind == 0 and length == 0:
            continue
        pending = payload if kind in (1, 2) else pending + payload
        if kind in (1, 4):
            record = pb.Record()
            record.ParseFromString(pending)
            out.append(record)
            pending = b""
    return out


def run_files(run_dir: str | pathlib.Path) -> list[pathlib.Path]:
    """The offline runs written under `run_dir` (one per process that ran; a resumed run adds one), oldest first."""
    return sorted(pathlib.Path(run_dir).glob("wandb/offline-run-*/run-*.wandb"))


def _items(items) -> dict:
    """Items (a `key`, or a `nested_key` path for values logged as dicts) -> a nested dict of decoded values."""
    out = {}
    for item in items:
        path = [item.key] if item.key else list(item.nested_key)
        node = out
        for part in path[:-1]:
            node = node.setdefault(part, {})
        node[path[-1]] = json.loads(item.value_json)
    return out


def history(path) -> list[dict]:
    """The run's logged rows: {key: decoded value, "_step": step}."""
    return [_items(r.history.item) for r in records(path) if r.WhichOneof("record_type") == "history"]


def run_ids(path) -> set[str]:
    return {r.run.run_id for r in records(path) if r.WhichOneof("record_type") == "run"}


def config(path) -> dict:
    """The run's config: the run record's, then any later config updates."""
    values = {}
    for record in records(path):
        kind = record.WhichOneof("record_type")
        if kind == "run":
            values.update(_items(record.run.config.update))
        elif kind == "config":
            values.update(_items(record.config.update))
    return {k: v["value"] if isinstance(v, dict) and set(v) == {"value"} else v for k, v in values.items()}


def summary(path) -> dict:
    values = {}
    for record in records(path):
        if record.WhichOneof("record_type") == "summary":
            values.update(_items(record.summary.update))
    return values
