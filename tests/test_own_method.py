"""A method of one's own (docs/own_method.md): the example module's rules on hand-built
observations, and the example through the command line beside A*, on the same episodes."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.env import SocialNavEnv
from envs.config import preset
from examples import beeline
from experiments.cli import main
from sncore.actions import FORWARD, LEFT, RIGHT, STOP

ENV = SocialNavEnv(preset("fast_crowd"))
POL = beeline.make(ENV)
ACT = jax.jit(lambda p, st, obs: POL.act(p, st, obs, None))


def _obs(pose=(2.0, 2.0, 0.0), goal=(6.0, 2.0), depth=0.0, human=None, blocked=False):
    xy = np.zeros((2, 2), np.float32)
    valid = np.zeros(2, bool)
    if human is not None:
        xy[0], valid[0] = human, True
    return {"pose": jnp.asarray(pose, jnp.float32), "goal": jnp.asarray(goal, jnp.float32),
            "depth": jnp.full((6, 9), depth, jnp.float32), "humans_xy": jnp.asarray(xy),
            "humans_heading": jnp.zeros(2), "humans_valid": jnp.asarray(valid), "blocked": jnp.bool_(blocked)}


def _act(obs, state=0, params=None):
    st, a = ACT(POL.params if params is None else params, jnp.int32(state), obs)
    return int(a), int(st)


def test_the_example_heads_for_the_goal_and_turns_away_from_what_is_ahead():
    assert _act(_obs())[0] == FORWARD  # facing the goal, nothing ahead
    assert _act(_obs(goal=(2.0, 6.0)))[0] == LEFT  # the goal 90 degrees to the left
    assert _act(_obs(goal=(2.0, -2.0)))[0] == RIGHT  # to the right
    assert _act(_obs(depth=0.3))[0] == LEFT and _act(_obs(depth=2.0))[0] == FORWARD  # a wall 0.3 m ahead; 2 m
    assert _act(_obs(human=(2.8, 2.1)))[0] == LEFT  # a person 0.8 m ahead (clearance 1 m)
    assert _act(_obs(human=(3.5, 2.0)))[0] == FORWARD  # 1.5 m ahead: beyond the clearance
    assert _act(_obs(human=(2.5, 3.0)))[0] == FORWARD  # 1.1 m off, 63 degrees to the side: not ahead
    assert _act(_obs(human=(1.5, 2.0)))[0] == FORWARD  # behind
    assert _act(_obs(goal=(2.1, 2.0)))[0] == STOP  # 0.1 m from the goal (stop_m 0.18)
    # a blocked step: it keeps turning for escape_steps steps, then heads for the goal again
    a, st = _act(_obs(blocked=True))
    assert (a, st) == (LEFT, 4)
    for left in (3, 2, 1, 0):
        a, st = _act(_obs(), st)
        assert st == left and a == (LEFT if left else FORWARD)
    # a setting reaches the rule: a 1.5 m clearance turns away from the person at 1.2 m
    wide = beeline.make(ENV, clearance_m=1.5).params
    assert _act(_obs(human=(3.2, 2.0)))[0] == FORWARD and _act(_obs(human=(3.2, 2.0)), params=wide)[0] == LEFT
    # facing within half a turn step counts as facing
    half = math.radians(ENV.cfg.robot.turn_deg) / 2
    assert _act(_obs(pose=(2.0, 2.0, 0.9 * half)))[0] == FORWARD
    assert _act(_obs(pose=(2.0, 2.0, 1.1 * half)))[0] == RIGHT
    with pytest.raises(ValueError, match=r"^clearance_m must be in \[0.0, 10.0\]; got -1$"):
        beeline.make(ENV, clearance_m=-1)


@pytest.mark.slow
def test_the_example_through_the_command_line_beside_astar_on_the_same_episodes(tmp_path, capsys):
    """``snmap evaluate --methods examples.beeline:make,astar --set clearance_m=0.5``: the setting
    reaches the method (and not A*), its points carry its source's digest, a rerun loads them, and
    its per-episode numbers are those of the episode stepped by hand (render's loop), not the pool's."""
    from experiments.points import read_point
    from experiments.render import record_episode

    out = tmp_path / "own"
    argv = ["evaluate", "--methods", "examples.beeline:make,astar", "--preset", "fast_crowd", "--episodes", "3",
            "--batch", "4", "--paired-with", "astar", "--set", "clearance_m=0.5", "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["settings"]["examples.beeline:make"] == {"method": "examples.beeline:make",
                                                        "settings": {"clearance_m": 0.5}}
    assert doc["settings"]["astar"] == {"method": "astar"}
    assert doc["code"]["numerics"]["examples"].startswith("src:")
    assert set(doc["methods"]["examples.beeline:make"]["paired_vs"]) == {"astar"}
    (point,) = (out / "points").glob("examples.beeline_make-seed0-*.npz")
    _, stamp, record = read_point(point)
    assert stamp["examples"] == doc["code"]["numerics"]["examples"] and record["method"]["settings"] == {"clearance_m": 0.5}
    capsys.readouterr()
    assert main(argv) == 0 and capsys.readouterr().out.count("loaded from") == 2
    rec = record_episode(ENV, "examples.beeline:make", jax.random.fold_in(jax.random.PRNGKey(0), 1), {"clearance_m": 0.5})
    row = [r for r in (out / "episodes.csv").read_text().splitlines() if r.startswith("examples.beeline:make,0,1,")][0]
    cols = (out / "episodes.csv").read_text().splitlines()[0].split(",")
    vals = dict(zip(cols, row.split(",")))
    for k in ("SR", "H_Coll", "Final", "steps", "path_m"):
        assert rec["metrics"][k] == pytest.approx(float(vals[k]), rel=1e-5), k
