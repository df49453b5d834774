"""The websocket server against the real `openpi-client`, malformed input, and concurrency."""

import asyncio
import threading
import urllib.request
from concurrent.futures import ThreadPoolExecutor

import jax
import numpy as np
import pytest
import websockets.sync.client
from openpi_client import msgpack_numpy
from openpi_client.websocket_client_policy import WebsocketClientPolicy

from pointmap_jax.serving.policy import ObservationError, Policy
from pointmap_jax.serving.serve import PolicyServer, packb, unpackb


@pytest.fixture(scope="module")
def policy(debug_checkpoint):
    return Policy.from_checkpoint(debug_checkpoint)


@pytest.fixture(scope="module")
def server(policy):
    srv = PolicyServer(policy, host="127.0.0.1", port=0, max_message_mb=64)
    ready, loop = threading.Event(), asyncio.new_event_loop()
    stop = asyncio.Event()
    thread = threading.Thread(target=lambda: loop.run_until_complete(srv.serve_async(ready, stop)), daemon=True)
    thread.start()
    assert ready.wait(60)
    yield srv
    loop.call_soon_threadsafe(stop.set)
    thread.join(10)


def _observation(policy, seed=0):
    obs = policy.example_observation()
    rng = np.random.default_rng(seed)
    for cam in obs["cameras"].values():
        cam["rgb"] = rng.integers(0, 255, cam["rgb"].shape, dtype=np.uint8)
        cam["depth"] = rng.integers(300, 2500, cam["depth"].shape).astype(np.uint16)
    obs["noise"] = rng.normal(size=(policy.config.action_horizon, policy.config.action_dim)).astype(np.float32)
    return obs


def test_openpi_client_gets_metadata_and_matching_actions(server, policy):
    client = WebsocketClientPolicy(host="127.0.0.1", port=server.port)
    meta = client.get_server_metadata()
    assert meta["action_horizon"] == 10 and meta["action_dim"] == 7 and meta["geometry"]["kind"] == "pointmap"
    assert set(meta["example_observation"]["cameras"]) == {"agentview_left", "agentview_right", "wrist"}
    # the example is valid as sent back
    assert client.infer(meta["example_observation"])["actions"].shape == (10, 7)
    obs = _observation(policy)
    reply = client.infer(obs)
    expected = policy.infer(obs)
    assert reply["actions"].shape == (10, 7) and reply["actions"].dtype == np.float32
    np.testing.assert_array_equal(reply["actions"], expected["actions"])
    assert {"transforms_ms", "model_ms"} <= set(reply["policy_timing"])
    assert {"decode_ms", "infer_ms"} <= set(reply["server_timing"])


def test_wire_format_is_openpi_msgpack_numpy(policy):
    obs = _observation(policy)
    ours, theirs = packb(obs), msgpack_numpy.Packer().pack(obs)
    assert ours == theirs
    back = unpackb(theirs)
    np.testing.assert_array_equal(back["cameras"]["wrist"]["depth"], obs["cameras"]["wrist"]["depth"])


def test_bad_requests_get_errors_then_the_connection_still_serves(server, policy):
    with websockets.sync.client.connect(f"ws://127.0.0.1:{server.port}", max_size=None, compression=None) as ws:
        unpackb(ws.recv())  # metadata
        ws.send(b"\xc1\x00 not msgpack")
        assert "could not decode" in ws.recv()
        obs = _observation(policy)
        del obs["cameras"]["wrist"]
        ws.send(packb(obs))
        assert "missing ['wrist']" in ws.recv()
        obs = _observation(policy)
        obs["cameras"]["agentview_left"]["cam_to_base"] = np.full((4, 4), np.nan, np.float32)
        ws.send(packb(obs))
        assert "agentview_left" in (msg := ws.recv()) and "NaN" in msg
        obs = _observation(policy)
        obs["cameras"]["wrist"]["depth"] = obs["cameras"]["wrist"]["depth"].astype(np.int64)
        ws.send(packb(obs))
        assert "['wrist']['depth']" in ws.recv()
        huge = _observation(policy)
        huge["extra"] = np.zeros(40 * 2**20, np.uint8)  # a 40 MB frame
        ws.send(packb(huge))
        assert "unexpected observation keys ['extra']" in ws.recv()
        ws.send(packb(_observation(policy)))
        reply = unpackb(ws.recv())
        np.testing.assert_array_equal(reply["actions"], policy.infer(_observation(policy))["actions"])


def test_frame_over_the_limit_closes_only_that_connection(server, policy):
    with websockets.sync.client.connect(f"ws://127.0.0.1:{server.port}", max_size=None) as ws:
        ws.recv()
        ws.send(b"\x00" * (65 * 2**20))
        with pytest.raises(websockets.exceptions.ConnectionClosed):
            ws.recv()
    client = WebsocketClientPolicy(host="127.0.0.1", port=server.port)
    assert client.infer(_observation(policy))["actions"].shape == (10, 7)


def test_eight_concurrent_clients_are_served(server, policy):
    def run(i):
        client = WebsocketClientPolicy(host="127.0.0.1", port=server.port)
        return client.infer(_observation(policy, seed=i))["actions"]

    with ThreadPoolExecutor(8) as pool:
        results = list(pool.map(run, range(8)))
    for i, actions in enumerate(results):
        np.testing.assert_array_equal(actions, policy.infer(_observation(policy, seed=i))["actions"])


def test_healthz(server):
    with urllib.request.urlopen(f"http://127.0.0.1:{server.port}/healthz", timeout=10) as resp:
        assert resp.status == 200 and resp.read() == b"OK\n"


def test_policy_validation_names_the_key(policy):
    obs = _observation(policy)
    obs["state"] = np.zeros(3, np.float32)
    with pytest.raises(ObservationError, match=r"observation\['state'\]"):
        policy.infer(obs)
    obs = _observation(policy)
    obs["cameras"]["wrist"]["rgb"] = obs["cameras"]["wrist"]["rgb"].astype(np.float32)
    with pytest.raises(ObservationError, match=r"\['wrist'\]\['rgb'\] must be uint8"):
        policy.infer(obs)
    obs = _observation(policy)
    del obs["ee_pos"]
    with pytest.raises(ObservationError, match="ee_pos"):
        policy.infer(obs)


def test_batched_inference_matches_single_calls(policy):
    """`infer_batch` (batched evaluation) gives each observation the actions `infer` gives it alone (same noise),
    up to float reassociation across the batch."""
    observations = [_observation(policy, seed) for seed in (1, 2, 3)]
    noise = np.stack([obs.pop("noise") for obs in observations])
    batched = policy.infer_batch(observations, noise)
    assert batched.shape == (3, 10, 7) and batched.dtype == np.float32
    for obs, n, got in zip(observations, noise, batched, strict=True):
        np.testing.assert_allclose(got, policy.infer({**obs, "noise": n})["actions"], atol=1e-4, rtol=1e-4)
    with pytest.raises(ObservationError, match="state"):
        policy.infer_batch([{**observations[0], "state": np.zeros(3)}])


def test_a_second_request_compiles_nothing(policy):
    """Serving latency holds from the second request on: a request with new values (images, depth, state, noise)
    of the same shapes lowers no program, neither the jitted sampler nor any op run eagerly around it."""
    lowered = []
    recording = False

    def on_event(event: str, duration: float, **_) -> None:
        if recording and event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
            lowered.append(duration)

    jax.monitoring.register_event_duration_secs_listener(on_event)
    try:
        policy.infer(_observation(policy, seed=4))
        recording = True
        actions = policy.infer(_observation(policy, seed=5))["actions"]
    finally:
        jax.monitoring.unregister_event_duration_listener(on_event)
    assert np.isfinite(actions).all()
    assert not lowered, f"the second request lowered {len(lowered)} programs"
