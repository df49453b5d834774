"""The blind control (`EvalConfig.ablate="images"`, `eval.py --ablate images`): the policy gets constant zero RGB
and depth from every camera while the scene runs as usual. A policy that reads only the robot state acts, and
scores, exactly as with its cameras; one that reads its images does not."""

import numpy as np

from pointmap_jax.eval import rollout

# The evaluation programs of tests/eval/test_eval.py (same tasks, image size, episodes, chunk): compiled once.
XDIST_GROUP = "kitchen_small"
CONFIG = dict(tasks=("CloseDrawer", "TurnOnMicrowave"), episodes=1, image_size=32, max_steps=50, execute_steps=25)
TARGET = np.asarray([0.55, -0.10, 0.35])  # base frame, m: a reachable point in front of the robot


class Spy:
    """A stub policy with the `infer` interface: 25 equal steps that take the hand to a target point (each
    action moves it by at most 0.05 m). `reads_images`: the target's height follows the mean brightness of the
    left camera's image. Every request it receives is kept."""

    def __init__(self, reads_images: bool):
        self.reads_images, self.requests = reads_images, []

    def infer(self, obs: dict) -> dict:
        self.requests.append(obs)
        target = TARGET.copy()
        if self.reads_images:
            target[2] += 0.3 * float(np.mean(obs["cameras"]["agentview_left"]["rgb"])) / 255.0
        step = np.clip((target - obs["ee_pos"]) / (0.05 * 25), -1.0, 1.0)
        return {"actions": np.tile(np.concatenate([step, np.zeros(3), [-1.0]]), (25, 1))}


def _run(reads_images: bool, ablate: str) -> tuple[list[dict], Spy]:
    spy = Spy(reads_images)
    episodes = rollout.evaluate(rollout.EvalConfig(**CONFIG, ablate=ablate), spy, progress=False)
    return episodes, spy


def _outcomes(episodes):
    return [(e["task"], e["seed"], e["success"], e["steps"]) for e in episodes]


def test_a_state_reader_is_unchanged_blind_and_an_image_reader_is_not():
    seen, seen_spy = _run(reads_images=False, ablate="none")
    blind, blind_spy = _run(reads_images=False, ablate="images")
    assert _outcomes(seen) == _outcomes(blind) and all(e["ablate"] == "images" for e in blind)
    assert len(seen_spy.requests) == len(blind_spy.requests) > len(seen)  # a second chunk too
    for a, b in zip(seen_spy.requests, blind_spy.requests, strict=True):
        # the scene ran exactly as with the cameras on: the same robot state at every request
        np.testing.assert_array_equal(a["state"], b["state"])
        for cam, view in b["cameras"].items():
            assert not view["rgb"].any() and not view["depth"].any(), cam  # blind: constant zeros
            assert a["cameras"][cam]["rgb"].any() and (a["cameras"][cam]["depth"] > 0).any(), cam
            np.testing.assert_array_equal(a["cameras"][cam]["cam_to_base"], view["cam_to_base"])  # calibration kept
            np.testing.assert_array_equal(a["cameras"][cam]["intrinsics"], view["intrinsics"])

    looking, looking_spy = _run(reads_images=True, ablate="none")
    _, blindfolded_spy = _run(reads_images=True, ablate="images")
    # one request per live env and chunk, in env order: the first chunk starts from the same resets, the second
    # from where each run's first chunk took the hand
    first = [np.stack([r["state"] for r in spy.requests[: len(looking)]]) for spy in (looking_spy, blindfolded_spy)]
    later = [np.stack([r["state"] for r in spy.requests[len(looking) :]]) for spy in (looking_spy, blindfolded_spy)]
    np.testing.assert_array_equal(*first)
    assert later[0].shape == later[1].shape and len(later[0]) == len(looking)
    # with its images the hand went elsewhere than blind: its target was higher by the image's mean brightness
    assert np.abs(later[0] - later[1]).max() > 0.02
