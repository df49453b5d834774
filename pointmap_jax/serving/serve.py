"""Websocket policy server speaking openpi's protocol (drop-in for `openpi-client`).

    python -m pointmap_jax.serving.serve --checkpoint RUN/STEP [--port 8000] [--tokenizer PATH]

Wire format (openpi's): binary msgpack frames with numpy arrays as {"__ndarray__": True, "data", "dtype",
"shape"}. On connect the server sends the policy metadata (observation schema + `example_observation`);
then each binary frame is an observation and each reply the policy output plus `server_timing`. A
malformed request (undecodable msgpack, wrong keys, shapes, dtypes, non-finite calibration) gets a text
frame naming the problem and the connection stays open; an internal error gets the traceback as a text
frame and the connection is closed with code 1011, as openpi does. `GET /healthz` answers 200 "OK".
"""

import argparse
import asyncio
import http
import logging
import threading
import time
import traceback

import msgpack
import numpy as np
import websockets.asyncio.server as ws_server
from websockets.exceptions import ConnectionClosed

from pointmap_jax import runtime
from pointmap_jax.models.attention import ATTENTION
from pointmap_jax.serving.policy import ObservationError, Policy

log = logging.getLogger(__name__)


# -- openpi's msgpack-numpy wire format ---------------------------------------------------------------------
def _pack_default(obj):
    if isinstance(obj, np.ndarray | np.generic) and obj.dtype.kind in ("V", "O", "c"):
        raise ValueError(f"unsupported dtype {obj.dtype}")
    if isinstance(obj, np.ndarray):
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str, b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def _unpack_hook(obj):
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def packb(obj) -> bytes:
    return msgpack.packb(obj, default=_pack_default)


def unpackb(data: bytes):
    return msgpack.unpackb(data, object_hook=_unpack_hook)


class PolicyServer:
    def __init__(self, policy: Policy, host: str = "0.0.0.0", port: int = 8000, max_message_mb: float = 512) -> None:
        self.policy, self.host, self.port = policy, host, port
        self.max_size = int(max_message_mb * 2**20)
        self._lock = threading.Lock()  # one inference at a time on the accelerator

    @staticmethod
    def _health(connection, request):
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        return None

    def _infer(self, obs):
        with self._lock:
            return self.policy.infer(obs)

    async def _handler(self, websocket) -> None:
        log.info("connection from %s", websocket.remote_address)
        await websocket.send(packb(self.policy.metadata))
        prev_total_ms = None
        loop = asyncio.get_running_loop()
        while True:
            try:
                message = await websocket.recv()
            except ConnectionClosed:
                return
            start = time.perf_counter()
            try:
                if isinstance(message, str):
                    raise ObservationError("expected a binary msgpack frame, got a text frame")
                try:
                    obs = unpackb(message)
                except Exception as err:  # any decoding failure is the client's
                    raise ObservationError(f"could not decode the msgpack frame: {type(err).__name__}: {err}") from None
                decoded = time.perf_counter()
                result = await loop.run_in_executor(None, self._infer, obs)
                infer_done = time.perf_counter()
                result["server_timing"] = {
                    "decode_ms": 1e3 * (decoded - start),
                    "infer_ms": 1e3 * (infer_done - decoded),
                }
                if prev_total_ms is not None:
                    result["server_timing"]["prev_total_ms"] = prev_total_ms
                reply = packb(result)
                await websocket.send(reply)
                prev_total_ms = 1e3 * (time.perf_counter() - start)
            except ObservationError as err:
                await websocket.send(f"invalid observation: {err}")
            except ConnectionClosed:
                return
            except Exception:
                await websocket.send(traceback.format_exc())
                await websocket.close(code=1011, reason="internal server error")
                return

    async def serve_async(self, ready: threading.Event | None = None, stop: asyncio.Event | None = None) -> None:
        async with ws_server.serve(
            self._handler, self.host, self.port, compression=None, max_size=self.max_size,
            process_request=self._health,
        ) as server:  # fmt: skip
            self.port = server.sockets[0].getsockname()[1]
            log.info("serving on %s:%d", self.host, self.port)
            if ready is not None:
                ready.set()
            await (stop.wait() if stop is not None else asyncio.Future())

    def serve_forever(self) -> None:
        asyncio.run(self.serve_async())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="checkpoint step directory (holds params/ and assets/)")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--host", default="0.0.0.0")
    parser.add_argument("--tokenizer", default=None, help="PaliGemma SentencePiece model, to accept 'prompt' strings")
    parser.add_argument("--num-steps", type=int, default=10)
    parser.add_argument("--attention", default=None, choices=ATTENTION,
                        help="attention kernel (pi0 / pi0.5; default: the model's own, einsum)")  # fmt: skip
    args = parser.parse_args(argv)
    runtime.setup()
    policy = Policy.from_checkpoint(
        args.checkpoint, num_steps=args.num_steps, tokenizer=args.tokenizer, attention=args.attention
    )
    PolicyServer(policy, args.host, args.port).serve_forever()


if __name__ == "__main__":
    main()
