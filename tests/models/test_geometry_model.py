"""Geometry inputs inside the model: the pointmap tower, fusion variants and the paper's ablations."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from pointmap_jax.models import flops, openpi_io
from pointmap_jax.models import params as P
from pointmap_jax.models.geometry_encoders import GeometryConfig
from pointmap_jax.models.observation import IMAGE_KEYS, Observation, observation_from_cameras
from pointmap_jax.models.pi0 import Pi0, Pi0Config
from tests.geometry import reference as ref
from tests.models.random_weights import random_model, randomize

TINY = Pi0Config.from_variants(
    paligemma_variant="dummy", action_expert_variant="dummy", siglip_variant="dummy/14", pi05=True,
    action_dim=8, action_horizon=10, max_token_len=32, vocab_size=1024, dtype="float32", remat_policy=None,
)  # fmt: skip
H = W = 224
K = ref.intrinsics(150.0, (W - 1) / 2, (H - 1) / 2)
CAM_A = ref.look_at([0.0, 0.5, 1.6], [0.6, 0.0, 0.92])
CAM_B = ref.look_at([0.1, -0.45, 1.5], [0.6, 0.05, 0.95])
SPHERE_C, SPHERE_R, PLANE_Z = np.array([0.6, 0.05, 1.0]), 0.08, 0.92
EE = np.array([0.45, 0.02, 1.1])


def _scene_obs(batch: int, rng: np.random.Generator, cams=(CAM_A, CAM_B, CAM_A), ks=None) -> Observation:
    ks = ks if ks is not None else [np.broadcast_to(K, (batch, 3, 3))] * 3

    def render(k, cam):
        return np.stack([ref.render_depth(k[b], cam, H, W, PLANE_Z, SPHERE_C, SPHERE_R) for b in range(batch)])

    depth = {slot: jnp.asarray(render(k, c), jnp.float32) for slot, c, k in zip(IMAGE_KEYS, cams, ks, strict=True)}
    return Observation(
        images={k: jnp.asarray(rng.uniform(-1, 1, (batch, H, W, 3)), jnp.float32) for k in IMAGE_KEYS},
        image_masks={k: jnp.asarray([True] * batch) for k in IMAGE_KEYS},
        state=jnp.asarray(rng.uniform(-1, 1, (batch, 8)), jnp.float32),
        tokenized_prompt=jnp.asarray(rng.integers(3, 1024, (batch, 32)), jnp.int32),
        tokenized_prompt_mask=jnp.asarray(np.arange(32)[None].repeat(batch, 0) < 20),
        depth=depth,
        intrinsics={k: jnp.asarray(kk, jnp.float32) for k, kk in zip(IMAGE_KEYS, ks, strict=True)},
        cam_to_base={k: jnp.asarray(np.broadcast_to(c, (batch, 4, 4)), jnp.float32)
                     for k, c in zip(IMAGE_KEYS, cams, strict=True)},
        ee_pos=jnp.asarray(np.broadcast_to(EE, (batch, 3)), jnp.float32),
    )  # fmt: skip


def test_pointmap_tower_is_rgb_copy_after_openpi_load(openpi_fixtures):
    params = openpi_io.load_openpi_params(openpi_fixtures / "tiny_pi05_seed0" / "checkpoint")
    config = openpi_io.infer_config(params, action_horizon=10, max_token_len=32, geometry=GeometryConfig("pointmap"))
    model = random_model(config)
    openpi_io.load_into_model(model, params, allow_missing=config.geometry.new_params_regex())
    copied = model.init_geometry_from_rgb()
    rgb = {p: P.param_value(v) for p, v in P.iter_params(model.PaliGemma.img)}
    tower = {p: P.param_value(v) for p, v in P.iter_params(model.PointmapTower)}
    assert sorted(copied) == sorted(rgb) == sorted(tower)  # mirrors PaliGemma/img/... leaf for leaf
    flat = openpi_io.flatten(params)
    for path in rgb:
        np.testing.assert_array_equal(np.asarray(tower[path]), flat[f"PaliGemma/img/{path}"])
    assert all(p.startswith("PointmapTower/") for p in openpi_io.model_params(model) if p not in flat)


def test_zero_pointmap_tower_reproduces_rgb_only_outputs(openpi_fixtures):
    params = openpi_io.load_openpi_params(openpi_fixtures / "tiny_pi05_seed0" / "checkpoint")
    base = openpi_io.infer_config(params, action_horizon=10, max_token_len=32, dtype="float32", remat_policy=None)
    rgb_model = random_model(base)
    openpi_io.load_into_model(rgb_model, params)
    pm_model = random_model(dataclasses.replace(base, geometry=GeometryConfig("pointmap")))
    openpi_io.load_into_model(pm_model, params, allow_missing="PointmapTower/.*")
    randomize(pm_model.PointmapTower, 1)
    head = pm_model.PointmapTower.head
    P.set_param_value(head.kernel, jnp.zeros_like(P.param_value(head.kernel)))
    P.set_param_value(head.bias, jnp.zeros_like(P.param_value(head.bias)))
    obs = _scene_obs(2, np.random.default_rng(0))
    noise = jnp.asarray(np.random.default_rng(1).normal(size=(2, 10, 8)), jnp.float32)

    def outputs(model):
        return jax.jit(lambda o, n: (model.embed_prefix(o)[0], model.sample_actions(None, o, noise=n)))(obs, noise)

    for got, want in zip(outputs(pm_model), outputs(rgb_model), strict=True):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


# The base-frame pointmap (the paper's frame ablation) is the EE-frame model without the EE subtraction: its
# channels are checked in test_two_viewpoints_give_the_same_pointmap_channels[base], and the tower, fusion and
# gradients it trains through are pointmap-ee-add's, so it is not compiled again here.
PAPER_VARIANTS = [
    GeometryConfig("pointmap", frame="ee", fusion="add"),
    GeometryConfig("pointmap", frame="ee", fusion="concat"),
    GeometryConfig("pointmap", frame="ee", fusion="add", init="scratch"),
    GeometryConfig("plucker", fusion="add"),
    GeometryConfig("plucker_depth", fusion="add"),
    GeometryConfig("depth", fusion="add"),
    GeometryConfig("pointcloud", frame="ee", fusion="concat", num_points=256),
]


@pytest.mark.parametrize("geometry", PAPER_VARIANTS, ids=lambda g: f"{g.kind}-{g.frame}-{g.fusion}-{g.init}")
def test_variant_trains_samples_and_gets_gradients_everywhere(geometry):
    config = dataclasses.replace(TINY, geometry=geometry)
    model = random_model(config, 0)
    graphdef, params = nnx.split(model, nnx.Param)
    obs = _scene_obs(2, np.random.default_rng(2))
    actions = jnp.asarray(np.random.default_rng(3).normal(size=(2, 10, 8)), jnp.float32)

    @jax.jit
    def run(params, obs, actions):
        def loss(p):
            return jnp.mean(nnx.merge(graphdef, p).compute_loss(jax.random.key(0), obs, actions))

        value, grads = jax.value_and_grad(loss)(params)
        return value, grads, nnx.merge(graphdef, params).sample_actions(jax.random.key(1), obs)

    loss, grads, sampled = run(params, obs, actions)
    assert np.isfinite(float(loss)) and sampled.shape == (2, 10, 8) and np.isfinite(np.asarray(sampled)).all()
    flat = {jax.tree_util.keystr(k): np.asarray(v) for k, v in jax.tree_util.tree_flatten_with_path(grads)[0]}
    dead = [k for k, g in flat.items() if not np.any(g)]
    # The LLM expert's final norm only shapes prefix outputs, which flow matching never reads (as in openpi).
    assert dead == ["['PaliGemma']['llm']['final_norm']['scale'].value"], f"no gradient reaches {dead}"
    assert any(geometry.tower_name in k for k in flat)
    # the prefix grows only with concat fusion, and the FLOP formula knows by how much
    tokens = jax.eval_shape(lambda o: model.embed_prefix(o)[0], obs)
    assert tokens.shape[1] == flops.prefix_len(config)


@pytest.mark.parametrize("frame", ["ee", "base"])
def test_two_viewpoints_give_the_same_pointmap_channels(frame):
    """Scene points seen by camera A are put exactly on a pixel of camera B (via its principal point); the
    model's own geometry inputs (after preprocessing and normalisation) must agree there."""
    depth_a = ref.render_depth(K, CAM_A, H, W, PLANE_Z, SPHERE_C, SPHERE_R)
    p_a = ref.unproject(depth_a, K) @ CAM_A[:3, :3].T + CAM_A[:3, 3]
    on_sphere = np.argwhere(np.abs(np.linalg.norm(p_a - SPHERE_C, axis=-1) - SPHERE_R) < 1e-9)
    picks = [(60, 40), (112, 112), (150, 190), tuple(on_sphere[len(on_sphere) // 2])]
    target = (100, 120)
    base_to_b = np.linalg.inv(CAM_B)
    ks_b = []
    for i, j in picks:
        pc = base_to_b[:3, :3] @ p_a[i, j] + base_to_b[:3, 3]
        ks_b.append(ref.intrinsics(K[0, 0], target[1] - K[0, 0] * pc[0] / pc[2], target[0] - K[1, 1] * pc[1] / pc[2]))
    n = len(picks)
    obs = _scene_obs(n, np.random.default_rng(4), ks=[np.broadcast_to(K, (n, 3, 3)), np.stack(ks_b),
                                                       np.broadcast_to(K, (n, 3, 3))])  # fmt: skip
    model = nnx.eval_shape(lambda: Pi0(dataclasses.replace(TINY, geometry=GeometryConfig("pointmap", frame=frame)),
                                       rngs=nnx.Rngs(0)))  # fmt: skip
    inputs = jax.jit(model.geometry_inputs)(obs)
    chan_a, valid_a = (np.asarray(x) for x in inputs["base_0_rgb"])
    chan_b, valid_b = (np.asarray(x) for x in inputs["left_wrist_0_rgb"])
    for b, (i, j) in enumerate(picks):
        assert valid_a[b, i, j] and valid_b[b, target[0], target[1]]
        np.testing.assert_allclose(chan_b[b, target[0], target[1]], chan_a[b, i, j], atol=2e-6)
    expect = p_a[picks[1]] - (EE if frame == "ee" else 0)
    np.testing.assert_allclose(chan_a[1, 112, 112], np.clip(expect, -1, 1), atol=2e-6)


def test_geometry_inputs_zero_invalid_pixels_and_broken_calibration():
    model = nnx.eval_shape(lambda: Pi0(dataclasses.replace(TINY, geometry=GeometryConfig("plucker_depth")),
                                       rngs=nnx.Rngs(0)))  # fmt: skip
    obs = _scene_obs(2, np.random.default_rng(5))
    depth = obs.depth["base_0_rgb"].at[:, :50].set(jnp.nan)
    cams = obs.cam_to_base["left_wrist_0_rgb"].at[1, 0, 0].set(jnp.inf)
    obs = dataclasses.replace(obs, depth={**obs.depth, "base_0_rgb": depth},
                              cam_to_base={**obs.cam_to_base, "left_wrist_0_rgb": cams})  # fmt: skip
    inputs = model.geometry_inputs(obs)
    chans, valid = (np.asarray(x) for x in inputs["base_0_rgb"])
    assert np.isfinite(chans).all() and not valid[:, :50].any() and (chans[:, :50, :, 6] == 0).all()
    chans_b, valid_b = (np.asarray(x) for x in inputs["left_wrist_0_rgb"])
    assert np.isfinite(chans_b).all() and (chans_b[1] == 0).all() and not valid_b[1].any() and valid_b[0].any()


def test_missing_geometry_fields_are_named():
    model = nnx.eval_shape(lambda: Pi0(dataclasses.replace(TINY, geometry=GeometryConfig("pointmap")),
                                       rngs=nnx.Rngs(0)))  # fmt: skip
    obs = _scene_obs(1, np.random.default_rng(6))
    with pytest.raises(ValueError, match=r"Observation.depth .*right_wrist_0_rgb"):
        model.geometry_inputs(
            dataclasses.replace(
                obs, depth={"base_0_rgb": obs.depth["base_0_rgb"], "left_wrist_0_rgb": obs.depth["left_wrist_0_rgb"]}
            )
        )
    with pytest.raises(ValueError, match="ee_pos"):
        model.geometry_inputs(dataclasses.replace(obs, ee_pos=None))
    with pytest.raises(ValueError, match="fusion='concat'"):
        GeometryConfig("pointcloud", fusion="add")


def test_observation_from_cameras_maps_slots_and_rejects_unknown_names():
    rgb = np.full((2, 32, 32, 3), 255, np.uint8)
    cam = {"rgb": rgb, "depth": np.ones((2, 32, 32)), "intrinsics": np.broadcast_to(np.eye(3), (2, 3, 3)),
           "cam_to_base": np.broadcast_to(np.eye(4), (2, 4, 4))}  # fmt: skip
    slots = {"base_0_rgb": "agentview_left", "left_wrist_0_rgb": "wrist", "right_wrist_0_rgb": "agentview_right"}
    obs = observation_from_cameras({"agentview_left": cam, "wrist": cam}, slots, state=np.zeros((2, 8)))
    assert (
        np.asarray(obs.image_masks["base_0_rgb"]).all() and not np.asarray(obs.image_masks["right_wrist_0_rgb"]).any()
    )
    assert (np.asarray(obs.images["base_0_rgb"]) == 1.0).all() and (
        np.asarray(obs.images["right_wrist_0_rgb"]) == -1
    ).all()
    assert (np.asarray(obs.depth["right_wrist_0_rgb"]) == 0).all()
    with pytest.raises(ValueError, match=r"\['frontview'\] are not mapped"):
        observation_from_cameras({"agentview_left": cam, "frontview": cam}, slots, state=np.zeros((2, 8)))
