"""The demonstration dataset's schema: RLDS-style steps of calibrated RGB-D episodes, and the checks every
step passes before it is written.

One record per step (RLDS's flattened form, so a training sample is one random-access read):

* `episode_id` int32, `step` int32, `is_first` / `is_last` / `is_terminal` bool;
* `observation/<camera>/rgb` uint8 [H, W, 3] (PNG), `observation/<camera>/depth` uint16 [H, W] millimetres
  along the optical axis (0 = invalid, the RealSense convention; zlib-compressed, lossless),
  `observation/<camera>/intrinsics` float32 [3, 3] (pixels, OpenCV), `observation/<camera>/cam_to_base`
  float32 [4, 4] (OpenCV camera -> robot base, metres) for the cameras `agentview_left`, `agentview_right`, `wrist`;
* `observation/ee_pos` [3] m and `observation/ee_quat` [4] (wxyz) of the end effector in the base frame,
  `observation/joint_pos` [7] rad, `observation/gripper` [1] (finger opening, m);
* `action` float32 [7] (the env's delta-EE action in [-1, 1], gripper last), `language_instruction` text;
* `sim/qpos` [nq], `sim/qvel` [nv] float32: the simulator state that, with the episode's scene parameters,
  re-renders the step from any camera pose (empty for real-robot data).

Per-episode metadata (task, seed, camera configuration and sampled poses, scene parameters) lives in the
dataset's `metadata.json` (see `dataset.py`).
"""

from collections.abc import Mapping

import numpy as np

from pointmap_jax import geometry as geo
from pointmap_jax.paths import flatten

CAMERAS = ("agentview_left", "agentview_right", "wrist")
ACTION_DIM = 7
STATE_DIM = 8  # ee_pos (3), ee axis-angle (3), gripper (1), pad (1): the kitchen policies' state vector
DEPTH_SCALE_M = 1e-3  # one depth unit = 1 mm
MAX_DEPTH_M = 65.535  # uint16 millimetres
ROTATION_ATOL = 1e-3


class StepError(ValueError):
    """A step that does not match the schema; the message names the episode, step and field."""


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """float depth in metres (0 = no surface) -> uint16 millimetres (0 = invalid), rounded to the nearest mm."""
    return np.round(np.asarray(depth_m, np.float64) / DEPTH_SCALE_M).astype(np.uint16)


def depth_to_m(depth_mm: np.ndarray) -> np.ndarray:
    """uint16 millimetres -> float32 metres; invalid (0) stays 0, which the geometry code treats as a hole."""
    return (np.asarray(depth_mm, np.float64) * DEPTH_SCALE_M).astype(np.float32)  # nearest float32 to the mm value


def kitchen_state(ee_pos: np.ndarray, ee_quat: np.ndarray, gripper: np.ndarray) -> np.ndarray:
    """The policy state [..., 8] float32: EE position (m, base frame), EE axis-angle (rad), gripper opening, 0."""
    rot = geo.quat_to_mat(np.asarray(ee_quat, np.float32))
    axis_angle = np.asarray(geo.mat_to_axis_angle(rot))
    pad = np.zeros((*np.shape(ee_pos)[:-1], 1), np.float32)
    return np.concatenate([ee_pos, axis_angle, gripper, pad], axis=-1).astype(np.float32)


def _fail(where: str, field: str, problem: str) -> None:
    raise StepError(f"{where}: field `{field}` {problem}")


def _check_array(where: str, field: str, x, shape: tuple, dtype) -> np.ndarray:
    if x is None:
        _fail(where, field, "is missing")
    x = np.asarray(x)
    if x.shape != shape:
        _fail(where, field, f"has shape {x.shape}, expected {shape}")
    if np.dtype(dtype).kind == "f":
        if x.dtype.kind not in "fiu":
            _fail(where, field, f"has dtype {x.dtype}, expected a float array")
        if not np.all(np.isfinite(x)):
            _fail(where, field, f"contains {int(np.sum(~np.isfinite(x)))} NaN/inf values")
    elif x.dtype != np.dtype(dtype):
        _fail(where, field, f"has dtype {x.dtype}, expected {np.dtype(dtype)}")
    return x


def _validate(
    step: Mapping, *, where: str, lead: tuple, image_size: tuple[int, int], action_bound: float | None
) -> None:
    """The checks of `validate_step` on a step, or on a whole episode at once (`lead` = (T,): every array has a
    leading time axis)."""
    h, w = image_size
    obs = step.get("observation")
    if not isinstance(obs, Mapping):
        _fail(where, "observation", "is missing")
    for cam in CAMERAS:
        c = obs.get(cam)
        if not isinstance(c, Mapping):
            _fail(where, f"observation/{cam}", "is missing (every step needs all three cameras)")
        _check_array(where, f"observation/{cam}/rgb", c.get("rgb"), (*lead, h, w, 3), np.uint8)
        _check_array(where, f"observation/{cam}/depth", c.get("depth"), (*lead, h, w), np.uint16)
        k = _check_array(where, f"observation/{cam}/intrinsics", c.get("intrinsics"), (*lead, 3, 3), np.float32)
        pose = _check_array(where, f"observation/{cam}/cam_to_base", c.get("cam_to_base"), (*lead, 4, 4), np.float32)
        try:
            geo.validate_calibration(k, pose, atol=ROTATION_ATOL)
        except ValueError as e:
            raise StepError(f"{where}: camera {cam}: {e}") from None
    _check_array(where, "observation/ee_pos", obs.get("ee_pos"), (*lead, 3), np.float32)
    quat = _check_array(where, "observation/ee_quat", obs.get("ee_quat"), (*lead, 4), np.float32)
    norm = np.linalg.norm(np.asarray(quat, np.float64), axis=-1)
    if np.any(np.abs(norm - 1.0) > ROTATION_ATOL):
        worst = float(norm.flat[np.argmax(np.abs(norm - 1.0))])
        _fail(where, "observation/ee_quat", f"has norm {worst:.4f}, expected a unit quaternion (wxyz)")
    _check_array(where, "observation/joint_pos", obs.get("joint_pos"), (*lead, 7), np.float32)
    _check_array(where, "observation/gripper", obs.get("gripper"), (*lead, 1), np.float32)
    action = _check_array(where, "action", step.get("action"), (*lead, ACTION_DIM), np.float32)
    if action_bound is not None and np.any(np.abs(action) > action_bound + 1e-6):
        _fail(where, "action", f"leaves [-{action_bound:g}, {action_bound:g}] (max |a| = {np.abs(action).max():.3f})")
    if not isinstance(step.get("language_instruction"), str) or not step["language_instruction"]:
        _fail(where, "language_instruction", "must be a non-empty string")
    sim = step.get("sim", {})
    for field in ("qpos", "qvel"):  # [nq] / [nv] of the episode's simulator; empty for real-robot data
        x = sim.get(field, np.zeros((*lead, 0), np.float32))
        _check_array(where, f"sim/{field}", x, (*lead, np.shape(x)[-1] if np.ndim(x) else 1), np.float32)


def validate_step(
    step: Mapping, *, episode: int, t: int, image_size: tuple[int, int], action_bound: float | None = 1.0
) -> None:
    """Raises StepError naming episode `episode`, step `t` and the field unless `step` (a nested dict in the
    record layout above, depth already uint16 mm) matches the schema: shapes and dtypes, finite values,
    pinhole intrinsics, rigid cam_to_base with an orthonormal rotation, a unit EE quaternion, depth within
    uint16 millimetres, actions in [-action_bound, action_bound] (None: any finite action, e.g. a
    real robot's own action space), a 1-D finite simulator state."""
    _validate(step, where=f"episode {episode}, step {t}", lead=(), image_size=image_size, action_bound=action_bound)


def validate_episode(
    episode: Mapping, *, episode_id: int, image_size: tuple[int, int], action_bound: float | None = 1.0
) -> None:
    """`validate_step` on every step of an episode (arrays with a leading time axis T, one
    `language_instruction`), vectorised over T; a failure is reported for the first bad step, by name."""
    steps = np.shape(episode.get("action"))[:1]
    if steps in ((), (0,)):
        raise StepError(f"episode {episode_id}: has no steps (`action` has shape {np.shape(episode.get('action'))})")
    for key, value in flatten({k: v for k, v in episode.items() if k != "language_instruction"}).items():
        if np.shape(value)[:1] != steps:
            raise StepError(f"episode {episode_id}: field `{key}` has {np.shape(value)[:1]} steps, not {steps[0]}")
    try:
        _validate(episode, where=f"episode {episode_id}", lead=steps, image_size=image_size, action_bound=action_bound)
    except StepError:
        for t in range(steps[0]):  # locate the first bad step: its own check raises, naming it
            step = _at_step(episode, t)
            validate_step(step, episode=episode_id, t=t, image_size=image_size, action_bound=action_bound)
        raise


def _at_step(tree: Mapping, t: int) -> dict:
    """Step t of an episode tree (arrays [T, ...] -> [...]; strings, e.g. the instruction, kept)."""
    return {k: _at_step(v, t) if isinstance(v, Mapping) else v if isinstance(v, str) else np.asarray(v)[t]
            for k, v in tree.items()}  # fmt: skip


def check_depth_m(depth_m: np.ndarray, *, where: str) -> None:
    """Float depth (metres) that is about to be quantised: finite, non-negative, representable in uint16 mm."""
    depth_m = np.asarray(depth_m)
    if not np.all(np.isfinite(depth_m)):
        raise StepError(f"{where}: depth contains NaN/inf; mark holes with 0 (invalid) instead")
    if depth_m.min(initial=0.0) < 0:
        raise StepError(f"{where}: depth has negative values (min {depth_m.min():.3f} m)")
    if depth_m.max(initial=0.0) > MAX_DEPTH_M:
        raise StepError(f"{where}: depth exceeds {MAX_DEPTH_M} m (max {depth_m.max():.1f} m); is it in millimetres?")
