"""The mechanism measure: a shadowed policy acts as its lead, and counts, per shadow, exactly the
steps at which the shadow would have acted otherwise."""

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from envs.config import CameraConfig, EnvConfig, HumanConfig, SceneConfig
from envs.env import FORWARD, LEFT, RIGHT, SocialNavEnv
from envs.policy import Policy, static_fn
from envs.rollout import run_episodes
from experiments.mechanism import differing_steps, shadowed
from experiments.methods import method_registry

SMALL = EnvConfig(scene=SceneConfig(size_m=6.4, geodesic_min_m=1.5, geodesic_max_m=6.0, furniture=2),
                  camera=CameraConfig(width=16, height=12),
                  humans=HumanConfig(fixed_count=2, min_humans=0, max_humans=2), max_steps=40)


def _constant(a):
    return Policy(static_fn(lambda p, o, s: jnp.int32(0), a), static_fn(lambda p, ps, o, s: (ps, jnp.int32(a)), a),
                  reads_depth=False)


def test_shadows_count_the_steps_they_would_act_otherwise_and_leave_the_run_alone():
    """A* leading, shadowed by itself and by always-forward: the run is A*'s (its recorded actions
    are not all forward), the self-shadow never differs, and the forward shadow differs exactly at
    the recorded steps whose action was not forward."""
    env = SocialNavEnv(SMALL)
    astar = method_registry()["astar"](env)
    keys = jax.random.split(jax.random.PRNGKey(5), 4)
    both = run_episodes(env, shadowed(astar, [astar, _constant(FORWARD)]), keys, slots=2, record=True)
    acts = both["actions"]
    taken = acts >= 0
    assert np.all(taken.sum(1) == both["steps"])
    np.testing.assert_array_equal(both["summary_differs_0"], 0)  # itself: never differs
    want = ((acts != FORWARD) & taken).sum(1)
    assert want.sum() > 0  # the run is the lead's, not the forward shadow's
    np.testing.assert_array_equal(both["summary_differs_1"], want)
    share = differing_steps(both, 2)
    assert share[0]["pooled"] == 0.0
    assert share[1]["pooled"] == want.sum() / both["steps"].sum()
    np.testing.assert_allclose(share[1]["mean"], np.mean(want / both["steps"]))


@flax.struct.dataclass
class _S:
    last: jax.Array


def test_a_shadow_remembers_the_action_taken_not_its_own():
    """SocialNav-Map's bump logic reads its previous action: a shadow is told the lead's."""
    lead = _constant(LEFT)
    mine = Policy(static_fn(lambda p, o, s: _S(last=jnp.int32(-1))),
                  static_fn(lambda p, ps, o, s: (ps.replace(last=jnp.int32(RIGHT)), jnp.int32(RIGHT))))
    pol = shadowed(lead, [mine])
    ps = pol.init(pol.params, None, None)
    ps, a = pol.act(pol.params, ps, None, None)
    assert int(a) == LEFT and int(ps[0][1].last) == LEFT and int(ps[1][0]) == 1
