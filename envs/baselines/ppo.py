"""PPO: a learned reactive policy (brax PPO), its observation, reward and training environment.

Observation (``features``), float32[D]:
  - depth from a low-resolution camera on the robot (``PPOConfig.depth_w`` x ``depth_h`` pixels,
    the simulator camera's field of view, height and range), rendered from the simulator state
    with the simulator's own ray caster, metres / max range, no return = 1;
  - the goal in the robot frame: distance / 10 m, cos and sin of its bearing;
  - whether the last forward step was blocked;
  - ``proximity``: the ``n_near`` nearest observed humans' positions in the robot frame (m / 5,
    clipped to +-1) and a presence flag each (in the spirit of Proximity-Aware).
The policy renders its own low-resolution depth (not a pooling of the 80 x 60 image) so that
training, on an environment that renders only that camera, sees exactly what evaluation sees.

Actions: brax 0.14.2's PPO offers only continuous distributions ('normal', 'tanh_normal'; no
categorical), so the network has four outputs and the action is their argmax (0 stop, 1
forward, 2 left, 3 right); evaluation uses the distribution's mode.

Reward per step: geodesic progress toward the goal (m) + ``success_bonus`` on a successful stop
- ``collision_penalty`` on a human collision - ``psc_penalty`` while a human is within
``psc_m`` - ``stop_penalty`` for a stop away from the goal - ``bump_penalty`` for a blocked
forward step - ``step_cost``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from envs.policy import Policy, static_fn
from sncore.fields import check_range
from envs.env import SocialNavEnv
from envs.geometry import wrap_angle
from envs.raycast import render_depth

with contextlib.redirect_stdout(io.StringIO()):  # brax -> mujoco.mjx prints "Failed to import warp"
    from brax.envs.base import Env, State

__all__ = [
    "DEFAULT_PARAMS",
    "PPOConfig",
    "PPOEnv",
    "features",
    "load_params",
    "make",
    "flat_params",
    "make_networks",
    "params_template",
]

DEFAULT_PARAMS = os.path.join(os.path.dirname(__file__), "..", "data", "ppo")


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Observation, network and reward of the PPO baseline (saved with its params)."""

    proximity: bool = False
    depth_w: int = 20  # low-resolution camera, same field of view as the simulator's
    depth_h: int = 15
    n_near: int = 3
    hidden: tuple = (64, 64)
    success_bonus: float = 5.0
    collision_penalty: float = 5.0
    stop_penalty: float = 1.0  # a stop away from the goal (else stopping at once is an easy optimum)
    psc_penalty: float = 0.05
    bump_penalty: float = 0.02
    step_cost: float = 0.01

    def __post_init__(self):
        check_range("ppo.depth_w", self.depth_w, 2, 160)
        check_range("ppo.depth_h", self.depth_h, 1, 120)
        check_range("ppo.n_near", self.n_near, 1, 16)
        if not self.hidden or any((not isinstance(h, int)) or h < 1 or h > 1024 for h in self.hidden):
            raise ValueError(f"ppo.hidden must be 1-8 layer widths in [1, 1024]; got {self.hidden!r}")
        for f in ("success_bonus", "collision_penalty", "stop_penalty", "psc_penalty", "bump_penalty", "step_cost"):
            check_range(f"ppo.{f}", getattr(self, f), 0.0, 100.0)

    @property
    def obs_size(self) -> int:
        return self.depth_w * self.depth_h + 4 + (3 * self.n_near if self.proximity else 0)

    def camera(self, cam):
        return dataclasses.replace(cam, width=self.depth_w, height=self.depth_h, tilt_deg=0.0,
                                   noise_std_m=cam.noise_std_m)

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_json(cls, d: dict) -> PPOConfig:
        d = dict(d)
        d["hidden"] = tuple(d["hidden"])
        return cls(**d)


def features(pcfg: PPOConfig, env: SocialNavEnv, sim, humans_valid, humans_xy=None):
    """float32[pcfg.obs_size]: the PPO observation of one simulator state (see the module doc).
    ``humans_valid``: bool[N], the humans the robot observes (the simulator's obs mask);
    ``humans_xy``: float32[N, 2] (m), where it observes them (the observation tier's; None: the
    simulator's own positions, the oracle tier's)."""
    cfg = env.cfg
    cam = pcfg.camera(cfg.camera)
    ep, hs = sim.ep, sim.humans
    depth = render_depth(cam, ep.heights, env.res, sim.pose, hs.xy, ep.human_valid & hs.present,
                         cfg.humans.radius_m, cfg.humans.height_m, key=jax.random.fold_in(sim.key, 7))
    d = jnp.where(depth > 0, depth / cam.max_depth_m, 1.0).ravel()
    rel = ep.goal - sim.pose[:2]
    dist = jnp.linalg.norm(rel)
    bearing = wrap_angle(jnp.arctan2(rel[1], rel[0]) - sim.pose[2])
    parts = [d, jnp.array([dist / 10.0, jnp.cos(bearing), jnp.sin(bearing), sim.blocked.astype(jnp.float32)])]
    if pcfg.proximity:
        c, s = jnp.cos(sim.pose[2]), jnp.sin(sim.pose[2])
        r = (hs.xy if humans_xy is None else humans_xy) - sim.pose[None, :2]
        local = jnp.stack([c * r[:, 0] + s * r[:, 1], -s * r[:, 0] + c * r[:, 1]], -1)  # forward, left
        dh = jnp.where(humans_valid, jnp.linalg.norm(r, axis=-1), jnp.inf)
        k = min(pcfg.n_near, dh.shape[0])
        neg, idx = jax.lax.top_k(-dh, k)
        ok = jnp.isfinite(neg)
        near = jnp.where(ok[:, None], jnp.clip(local[idx] / 5.0, -1.0, 1.0), 0.0)
        blk = jnp.concatenate([near, ok[:, None].astype(jnp.float32)], -1).ravel()
        parts.append(jnp.pad(blk, (0, 3 * (pcfg.n_near - k))))
    return jnp.concatenate(parts).astype(jnp.float32)


def _geodesic_m(env, sim):
    """Geodesic distance (m) from the robot's cell to the goal on the episode's field; the
    straight-line distance where the cell is off the field (next to a wall)."""
    H, W = sim.ep.goal_field.shape
    c = jnp.clip(jnp.round(sim.pose[0] / env.res).astype(jnp.int32), 0, W - 1)
    r = jnp.clip(jnp.round(sim.pose[1] / env.res).astype(jnp.int32), 0, H - 1)
    g = sim.ep.goal_field[r, c] * env.res
    return jnp.where(g < 5e4, g, jnp.linalg.norm(sim.ep.goal - sim.pose[:2]))


class PPOEnv(Env):
    """The simulator as a brax ``Env`` with flat observations, four-output actions (argmax) and
    the shaped reward, for ``brax.training.agents.ppo``. Renders only the policy's camera.

    ``state.metrics``: per-step ``success``, ``collision`` (1 on the step an episode ends so),
    ``progress_m``, ``psc`` (1 while a human is within psc_m); summed by brax's evaluator.
    """

    def __init__(self, env: SocialNavEnv, pcfg: PPOConfig):
        self.env = env
        self.pcfg = pcfg

    @property
    def observation_size(self) -> int:
        return self.pcfg.obs_size

    @property
    def action_size(self) -> int:
        return 4

    @property
    def backend(self) -> str:
        return "jax"

    def _obs(self, sim):
        valid = sim.ep.human_valid & sim.humans.present
        if self.env.cfg.observe == "fov":
            valid = valid & self.env.visible(sim)
        return features(self.pcfg, self.env, sim, valid)

    def reset(self, rng) -> State:
        sim = self.env.reset(rng).pipeline_state
        z = jnp.float32(0.0)
        metrics = {"success": z, "collision": z, "progress_m": z, "psc": z}
        return State(pipeline_state=sim, obs=self._obs(sim), reward=z, done=z, metrics=metrics, info={})

    def step(self, state: State, action) -> State:
        sim = state.pipeline_state
        a = jnp.argmax(jnp.asarray(action).reshape(-1)[:4]).astype(jnp.int32)
        new = self.env.sim_step(sim, a)
        p = self.pcfg
        progress = _geodesic_m(self.env, sim) - _geodesic_m(self.env, new)
        success = self.env.success(new).astype(jnp.float32)
        collision = new.collided.astype(jnp.float32)
        dmin = self.env.human_distance(new.pose[:2], new.humans, new.ep)
        intr = (dmin < self.env.cfg.psc_m).astype(jnp.float32)
        wrong_stop = (new.stopped & ~sim.done).astype(jnp.float32) * (1.0 - success)
        reward = (progress + p.success_bonus * success - p.collision_penalty * collision - p.stop_penalty * wrong_stop
                  - p.psc_penalty * intr - p.bump_penalty * new.blocked.astype(jnp.float32) - p.step_cost)
        metrics = dict(state.metrics, success=success, collision=collision, progress_m=progress, psc=intr)
        return state.replace(pipeline_state=new, obs=self._obs(new), reward=reward.astype(jnp.float32),
                             done=new.done.astype(jnp.float32), metrics=metrics)


def make_networks(pcfg: PPOConfig):
    """brax PPO networks: observations normalised by running statistics, an MLP policy with four
    Gaussian outputs ('normal'), a 128 x 128 value network."""
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks

    return ppo_networks.make_ppo_networks(
        pcfg.obs_size, 4, preprocess_observations_fn=running_statistics.normalize,
        policy_hidden_layer_sizes=tuple(pcfg.hidden), value_hidden_layer_sizes=(128, 128),
        distribution_type="normal")


def flat_params(tree) -> dict:
    """{leaf path: array} of a params pytree (the arrays of a ``params.npz``)."""
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {jax.tree_util.keystr(k): np.asarray(v) for k, v in leaves}


def params_template(pcfg: PPOConfig):
    """(networks, a (normalizer, policy) params pytree of the right shapes) for ``pcfg``."""
    from brax.training.acme import running_statistics, specs

    nets = make_networks(pcfg)
    norm = running_statistics.init_state(specs.Array((pcfg.obs_size,), jnp.dtype("float32")))
    pol = nets.policy_network.init(jax.random.PRNGKey(0))
    return nets, {"normalizer": norm, "policy": pol}


def load_params(path: str):
    """(PPOConfig, networks, (normalizer, policy) params) from a ``save_params`` folder."""
    cfg_file, npz = os.path.join(path, "config.json"), os.path.join(path, "params.npz")
    if not (os.path.isfile(cfg_file) and os.path.isfile(npz)):
        raise ValueError(f"--params {path!r}: expected config.json and params.npz from `snmap train-ppo`")
    with open(cfg_file) as f:
        pcfg = PPOConfig.from_json(json.load(f)["ppo"])
    nets, tmpl = params_template(pcfg)
    with np.load(npz) as z:
        stored = dict(z)
    leaves, treedef = jax.tree_util.tree_flatten_with_path(tmpl)
    vals = []
    for k, v in leaves:
        name = jax.tree_util.keystr(k)
        if name not in stored or stored[name].shape != np.shape(v):
            raise ValueError(f"--params {path!r}: {name} missing or of the wrong shape (config and params disagree)")
        vals.append(jnp.asarray(stored[name], jnp.asarray(v).dtype))
    p = jax.tree_util.tree_unflatten(treedef, vals)
    return pcfg, nets, (p["normalizer"], p["policy"])


def ppo_policy(env: SocialNavEnv, path: str, proximity: bool | None = None) -> Policy:
    """The trained policy in ``path`` as a simulator policy (deterministic: the mode's argmax)."""
    from brax.training.agents.ppo import networks as ppo_networks

    pcfg, nets, params = load_params(path)
    if proximity is not None and pcfg.proximity != proximity:
        kind = "ppo_proximity" if proximity else "ppo"
        raise ValueError(f"--params {path!r} holds a {'ppo_proximity' if pcfg.proximity else 'ppo'} "
                         f"policy; method {kind} needs the other kind")
    make_policy = ppo_networks.make_inference_fn(nets)

    def init(params, obs, sim):
        return jnp.int32(0)

    def act(params, pstate, obs, sim):
        x = features(pcfg, env, sim, obs["humans_valid"], obs["humans_xy"])
        out, _ = make_policy(params, deterministic=True)(x, jax.random.PRNGKey(0))
        return pstate, jnp.argmax(out[:4]).astype(jnp.int32)

    return Policy(static_fn(init, pcfg), static_fn(act, pcfg), params, reads_depth=False)


def default_path(proximity: bool) -> str:
    return os.path.normpath(os.path.join(DEFAULT_PARAMS, "ppo_proximity" if proximity else "ppo"))


def make(env, path: str | None = None) -> Policy:
    return ppo_policy(env, path or default_path(False), proximity=False)


def make_proximity(env, path: str | None = None) -> Policy:
    return ppo_policy(env, path or default_path(True), proximity=True)


def training_env(env: SocialNavEnv, pcfg: PPOConfig) -> PPOEnv:
    """A copy of ``env`` whose own camera is the policy's (so its ``observe`` is cheap) wrapped
    as a ``PPOEnv``."""
    cfg = dataclasses.replace(env.cfg, camera=pcfg.camera(env.cfg.camera))
    base = SocialNavEnv(cfg, None if env.fixed_heights is None or env.replay is not None else np.asarray(env.fixed_heights))
    return PPOEnv(base, pcfg)

