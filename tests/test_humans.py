"""The waypoint walkers (``envs.humans.step_humans`` and ``init_humans``) on hand-built episodes
without an environment: every counted duration (the pause at a waypoint, the stand-off that gives a
waypoint up, the turn in place) to the step, the arrival radius and the keep-apart rules at their
edges, the stand draws' range and spread, waiting for the robot, both route endings, and the
replayed pedestrians. Tiny shapes (3 humans, a 4.8 m open square): each configuration compiles in
seconds."""

import functools
import math
from typing import NamedTuple
from types import SimpleNamespace as NS

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.config import HumanConfig, RobotConfig
from envs.geometry import clearance
from envs.humans import HumanState, init_humans, replay_humans, step_humans

RES = 0.05
F = 2  # coarse route cells of 0.1 m
CELL = F * RES
G = 48  # coarse cells per side: a 4.8 m square
N, K = 3, 3
T = 40  # steps per rollout
FAR = (-9.0, -9.0)  # a robot nobody meets

_occ = np.zeros((G * F, G * F), bool)
_occ[0] = _occ[-1] = _occ[:, 0] = _occ[:, -1] = True
CLEAR = clearance(jnp.asarray(_occ), RES)


class Ep(NamedTuple):  # the Episode fields the walkers read (a pytree: passed into jit)
    human_valid: jax.Array
    human_wp: jax.Array
    human_fields: jax.Array
    human_speed: jax.Array
    clear_m: jax.Array


def _field(p):
    """Euclidean distance (coarse cells) to the coarse cell of p (m): an open floor's route field."""
    rr, cc = np.mgrid[0:G, 0:G]
    return np.hypot(rr - round(p[1] / CELL), cc - round(p[0] / CELL)).astype(np.float32)


def _episode(routes, speed=0.09, valid=None):
    """routes[i]: K waypoints (m) of human i, the first its start; missing humans are invalid."""
    wp = np.full((N, K, 2), 4.0, np.float32)
    fields = np.zeros((N, K, G, G), np.float32)
    for i, r in enumerate(routes):
        wp[i] = r
        for k in range(K):
            fields[i, k] = _field(r[k])
    v = np.arange(N) < len(routes) if valid is None else np.asarray(valid)
    sp = np.broadcast_to(np.asarray(speed, np.float32), (N,))
    return Ep(human_valid=jnp.asarray(v), human_wp=jnp.asarray(wp), human_fields=jnp.asarray(fields),
              human_speed=jnp.asarray(sp, jnp.float32), clear_m=CLEAR)


def _state(ep, heading=None, stand=0, target=1, finished=False, xy=None):
    wp = np.asarray(ep.human_wp)
    d = wp[:, 1] - wp[:, 0]
    hd = np.arctan2(d[:, 1], d[:, 0]) if heading is None else np.broadcast_to(heading, (N,))
    return HumanState(xy=jnp.asarray(wp[:, 0] if xy is None else xy, jnp.float32),
                      heading=jnp.asarray(hd, jnp.float32),
                      target=jnp.broadcast_to(jnp.asarray(target, jnp.int32), (N,)),
                      stand=jnp.broadcast_to(jnp.asarray(stand, jnp.int32), (N,)),
                      waited=jnp.zeros(N, jnp.int32), finished=jnp.broadcast_to(jnp.asarray(finished), (N,)),
                      present=ep.human_valid, vel=jnp.zeros((N, 2), jnp.float32))


@functools.lru_cache(maxsize=None)
def _roller(hc, robot_seen=True):
    cfg = NS(humans=hc, robot=RobotConfig())

    def roll(ep, hs, robot):
        def body(hs, k):
            # (seen: the default, as the environment's own call relies on it)
            kw = {} if robot_seen else {"robot_seen": False}
            hs = step_humans(k, hs, ep, robot, cfg, RES, F, **kw)
            return hs, (hs.xy, hs.heading, hs.target, hs.stand, hs.waited, hs.finished)
        return jax.lax.scan(body, hs, jax.random.split(jax.random.PRNGKey(3), T))[1]

    return jax.jit(roll)


def _roll(hc, ep, hs, robot=FAR, robot_seen=True):
    xy, hd, tgt, stand, waited, fin = _roller(hc, robot_seen)(ep, hs, jnp.asarray(robot, jnp.float32))
    start = np.asarray(hs.xy)[None]
    moves = np.linalg.norm(np.diff(np.concatenate([start, np.asarray(xy)]), axis=0), axis=-1)  # [T, N]
    return NS(xy=np.asarray(xy), heading=np.asarray(hd), target=np.asarray(tgt), stand=np.asarray(stand),
              waited=np.asarray(waited), finished=np.asarray(fin), moves=moves)


INSTANT = dict(turn_deg=0.0)  # heading follows the motion: no turning in place


@pytest.mark.parametrize("pause", [0, 3])
def test_walker_steps_its_speed_pauses_exactly_at_a_waypoint_then_walks_on(pause):
    hc = HumanConfig(stand_min_steps=pause, stand_max_steps=pause, **INSTANT)
    ep = _episode([((0.6, 1.0), (2.6, 1.0), (2.6, 3.6))])
    r = _roll(hc, ep, _state(ep))
    m = r.moves[:, 0]
    # within 0.15 m of (2.6, 1.0) after ceil(1.85 / 0.09) = 21 steps of 0.09 m along y = 1
    arrive = math.ceil((2.0 - 0.15) / 0.09)
    np.testing.assert_allclose(m[:arrive], 0.09, atol=2e-6)
    np.testing.assert_allclose(r.xy[arrive - 1, 0], [0.6 + arrive * 0.09, 1.0], atol=1e-5)
    assert np.all(r.target[:arrive - 1, 0] == 1) and r.target[arrive - 1, 0] == 2
    assert r.stand[arrive - 1, 0] == pause
    # it stands exactly `pause` steps, then walks on toward (2.6, 3.6) at its speed
    assert np.all(m[arrive:arrive + pause] == 0.0), m[arrive - 1:arrive + pause + 2]
    assert m[arrive + pause] > 0.05
    nxt = r.xy[arrive + pause + 1:, 0]
    assert np.all(np.diff(nxt[:, 1]) > 0.05)  # now walking up, toward the second waypoint
    assert r.heading[-1, 0] == pytest.approx(math.atan2(3.6 - r.xy[-2, 0, 1], 2.6 - r.xy[-2, 0, 0]), abs=0.3)


def test_the_first_pause_is_drawn_at_the_start_and_the_invalid_never_move():
    hc = HumanConfig(stand_min_steps=3, stand_max_steps=3, **INSTANT)
    ep = _episode([((0.6, 1.0), (2.6, 1.0), (2.6, 3.6)), ((0.6, 2.0), (3.6, 2.0), (3.6, 4.0))],
                  valid=[True, False, False])
    hs = init_humans(jax.random.PRNGKey(0), ep, NS(humans=hc))
    assert np.all(np.asarray(hs.stand) == 3) and np.all(np.asarray(hs.target) == 1)
    np.testing.assert_allclose(np.asarray(hs.heading)[:2], [0.0, 0.0], atol=1e-7)
    r = _roll(hc, ep, hs)
    assert np.all(r.moves[:3, 0] == 0.0) and r.moves[3, 0] == pytest.approx(0.09, abs=2e-6)
    assert np.all(r.moves[:, 1:] == 0.0)  # human 1 has a route but is not in the episode


def test_init_heads_each_human_at_its_first_waypoint():
    ep = _episode([((1.0, 1.0), (1.0, 3.0), (3.0, 3.0)), ((3.0, 3.0), (1.0, 1.0), (3.0, 1.0)),
                   ((2.0, 2.0), (1.0, 2.0), (3.0, 2.0))])
    hs = init_humans(jax.random.PRNGKey(0), ep, NS(humans=HumanConfig()))
    np.testing.assert_allclose(np.asarray(hs.heading), [math.pi / 2, -3 * math.pi / 4, math.pi], atol=1e-6)
    np.testing.assert_array_equal(np.asarray(hs.xy), np.asarray(ep.human_wp[:, 0]))


def test_stand_draws_cover_their_range_uniformly(lo=2, hi=6):
    """At the start (init_humans) and at each arrival (step_humans) a pause is uniform on
    [lo, hi] steps, both ends included."""
    hc = HumanConfig(stand_min_steps=lo, stand_max_steps=hi, **INSTANT)
    cfg = NS(humans=hc, robot=RobotConfig())
    # three humans 0.1 m from their first waypoint, standing still (speed 0): they arrive at once
    ep = _episode([((1.0 + i, 1.0), (1.1 + i, 1.0), (1.1 + i, 3.0)) for i in range(3)], speed=0.0)
    keys = jax.random.split(jax.random.PRNGKey(7), 2000)
    at_start = jax.jit(jax.vmap(lambda k: init_humans(k, ep, cfg).stand))(keys)
    hs = _state(ep)
    at_arrival = jax.jit(jax.vmap(lambda k: step_humans(k, hs, ep, jnp.asarray(FAR), cfg, RES, F).stand))(keys)
    n = hi - lo + 1
    for draws in (np.asarray(at_start).ravel(), np.asarray(at_arrival).ravel()):
        assert draws.min() == lo and draws.max() == hi
        counts = np.bincount(draws - lo, minlength=n)
        chi2 = ((counts - draws.size / n) ** 2 / (draws.size / n)).sum()
        assert chi2 < 25.0, counts  # df <= 4: p ~ 5e-5


def test_arrival_is_within_0_15_m_of_the_waypoint_and_only_for_a_walker():
    hc = HumanConfig(stand_min_steps=3, stand_max_steps=3, **INSTANT)
    # speed 0: nobody moves; 0.149 and 0.151 m from the waypoint; the third at 0.05 m but still pausing
    ep = _episode([((1.0, 1.0), (1.149, 1.0), (1.149, 3.0)), ((2.0, 1.0), (2.0, 1.151), (2.0, 3.0)),
                   ((3.0, 1.0), (3.05, 1.0), (3.05, 3.0))], speed=0.0)
    r = _roll(hc, ep, _state(ep).replace(stand=jnp.array([0, 0, 2], jnp.int32)))
    np.testing.assert_array_equal(r.target[0], [2, 1, 1])
    np.testing.assert_array_equal(r.stand[0], [3, 0, 1])
    np.testing.assert_array_equal(r.target[2], [2, 1, 2])  # the third arrives once its pause is over


def test_a_walker_held_up_gives_its_waypoint_up_on_the_eleventh_blocked_step():
    """Human 1 stands (its route done) 0.75 m ahead of human 0 on its path: human 0 waits (someone
    within 0.8 m ahead), counting the steps; on the 11th it gives waypoint 1 up for waypoint 2, to
    the side, and walks there."""
    hc = HumanConfig(stand_min_steps=0, stand_max_steps=0, **INSTANT)
    ep = _episode([((1.0, 2.0), (3.0, 2.0), (1.0, 4.0)), ((1.75, 2.0), (1.75, 2.0), (1.75, 2.0))])
    hs = _state(ep, finished=[False, True, False])
    r = _roll(hc, ep, hs)
    assert np.all(r.moves[:11, 0] == 0.0)
    np.testing.assert_array_equal(r.waited[:11, 0], [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 0])
    assert np.all(r.target[:10, 0] == 1) and np.all(r.target[10:, 0] == 2)
    assert not r.finished[10, 0]
    assert r.moves[11, 0] == pytest.approx(0.09, abs=2e-6) and r.xy[-1, 0, 1] > 2.5  # on its way up
    assert np.all(r.moves[:, 1] == 0.0)


def test_a_pause_beside_someone_is_not_a_stand_off():
    """Pausing (stand > 0) within 0.65 m of someone is not being held up: the count stays 0 and
    the waypoint is kept through a 30-step pause; from the first step it would walk, it counts."""
    hc = HumanConfig(stand_min_steps=0, stand_max_steps=0, **INSTANT)
    ep = _episode([((1.0, 2.0), (3.0, 2.0), (1.0, 4.0)), ((1.5, 2.0), (1.5, 2.0), (1.5, 2.0))])
    r = _roll(hc, ep, _state(ep, stand=[30, 0, 0], finished=[False, True, False]))
    assert np.all(r.waited[:30, 0] == 0) and np.all(r.target[:30, 0] == 1) and np.all(r.moves[:, 0] == 0.0)
    np.testing.assert_array_equal(r.waited[30:, 0], np.arange(1, T - 29))


def test_a_walker_held_up_at_its_last_waypoint_finishes_and_stands_for_good():
    hc = HumanConfig(stand_min_steps=0, stand_max_steps=0, **INSTANT)
    ep = _episode([((1.0, 2.0), (1.0, 2.0), (3.0, 2.0)), ((1.75, 2.0), (1.75, 2.0), (1.75, 2.0))])
    hs = _state(ep, target=2, finished=[False, True, False])
    r = _roll(hc, ep, hs)
    assert not r.finished[9, 0] and np.all(r.finished[10:, 0])
    assert np.all(r.moves[:, 0] == 0.0) and np.all(r.target[:, 0] == 2)


# human 1 placed relative to human 0, who walks +x from (1.5, 2.0) at 0.09 m: does 0 step?
@pytest.mark.parametrize("offset,moves", [
    ((0.79, 0.0), False),  # within 0.8 m ahead
    ((0.81, 0.0), True),  # 0.72 m from where it would step: beyond 2 r + 5 cm = 0.65
    ((0.0, 0.6), False),  # beside, 0.607 m from its next position
    ((0.0, 0.66), True),  # beside, 0.666 m: clear
    ((-0.62, 0.0), True),  # behind: stepping away
    ((0.3, 0.79), True),  # ahead by the dot product but 0.845 m away
])
def test_keep_apart_rules_at_their_edges(offset, moves):
    ep = _episode([((1.5, 2.0), (4.0, 2.0), (4.0, 4.0)),
                   ((1.5 + offset[0], 2.0 + offset[1]),) * 3])
    r = _roll(HumanConfig(**INSTANT), ep, _state(ep, finished=[False, True, False]))
    assert r.moves[0, 0] == (pytest.approx(0.09, abs=2e-6) if moves else 0.0)
    assert r.waited[0, 0] == (0 if moves else 1)


@pytest.mark.parametrize("robot,seen,moves", [
    ((2.4, 2.0), True, False),  # 0.9 m ahead: waits
    ((2.55, 2.0), True, True),  # 1.05 m ahead: walks
    ((1.5, 2.95), True, True),  # 0.95 m to the side: not ahead
    ((0.7, 2.0), True, True),  # behind
    ((2.4, 2.0), False, True),  # the robot-free twin of the episode: nothing to wait for
])
def test_humans_that_react_wait_only_for_a_robot_close_ahead(robot, seen, moves):
    hc = HumanConfig(react_to_robot=True, **INSTANT)
    ep = _episode([((1.5, 2.0), (4.0, 2.0), (4.0, 4.0))])
    r = _roll(hc, ep, _state(ep), robot=robot, robot_seen=seen)
    if moves:
        assert r.moves[0, 0] == pytest.approx(0.09, abs=2e-6)
    else:  # waiting counts as held up: it gives the waypoint up on the 11th step
        assert np.all(r.moves[:11, 0] == 0.0) and r.target[9, 0] == 1 and r.target[10, 0] == 2


def test_walkers_that_do_not_react_walk_into_the_robot():
    ep = _episode([((1.5, 2.0), (4.0, 2.0), (4.0, 4.0))])
    r = _roll(HumanConfig(**INSTANT), ep, _state(ep), robot=(1.7, 2.0))
    assert r.moves[0, 0] == pytest.approx(0.09, abs=2e-6)


def test_loop_routes_go_back_to_the_start_forever_stand_routes_end():
    kw = dict(stand_min_steps=0, stand_max_steps=0, **INSTANT)
    ep = _episode([((1.0, 1.0), (1.5, 1.0), (1.5, 1.5))], speed=0.2)
    loop = _roll(HumanConfig(route="loop", **kw), ep, _state(ep))
    seq = [t for i, t in enumerate(loop.target[:, 0]) if i == 0 or t != loop.target[i - 1, 0]]
    assert seq[:6] == [1, 2, 0, 1, 2, 0] and not loop.finished.any()
    stand = _roll(HumanConfig(route="stand", **kw), ep, _state(ep))
    first = int(np.argmax(stand.finished[:, 0]))
    assert stand.finished[first:, 0].all() and first > 0
    assert np.all(stand.moves[first + 1:, 0] == 0.0) and np.linalg.norm(stand.xy[first, 0] - [1.5, 1.5]) < 0.15


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


@pytest.mark.parametrize("path,h0,sign,deg", [(0.0, math.pi / 2, -1, 4.77), (0.0, -2.0, 1, 4.77), (0.0, 3.0, -1, 4.77),
                                              (math.pi, -2.6, -1, 4.77), (math.pi, 2.0, 1, 4.77), (0.0, 0.3, -1, 0.8)])
def test_a_walker_turns_in_place_the_short_way_then_walks(path, h0, sign, deg):
    """The path heads ``path`` (+x or -x). Facing h0 the body turns ``deg`` (4.77) degrees a step
    toward it the short way (from -2.6 rad to pi: down, across -pi) and walks from the first step
    that starts within 0.1 rad of the path (turning on, by at most ``deg``, as it walks); a turn
    rate under a degree a step turns too."""
    hc = HumanConfig(turn_deg=deg, turn_tol_rad=0.1, stand_min_steps=0, stand_max_steps=0)
    route = ((1.0, 2.0), (4.0, 2.0), (4.0, 4.0)) if path == 0.0 else ((4.0, 2.0), (1.0, 2.0), (1.0, 4.0))
    ep = _episode([route])
    r = _roll(hc, ep, _state(ep, heading=h0))
    turn = math.radians(deg)
    n = math.ceil((abs(float(_wrap(path - h0))) - 0.1) / turn)  # steps that start more than 0.1 rad off
    assert n >= 2
    assert np.all(r.moves[:n, 0] == 0.0), r.moves[:n + 2, 0]
    want = _wrap(h0 + sign * turn * np.arange(1, n + 1))
    np.testing.assert_allclose(_wrap(r.heading[:n, 0] - want), 0.0, atol=1e-5)
    assert np.all(np.abs(r.heading[:, 0]) <= math.pi + 1e-6)
    assert r.moves[n, 0] == pytest.approx(0.09, abs=2e-6)
    rest = float(_wrap(path - want[-1]))
    assert abs(rest) <= 0.1
    assert float(_wrap(r.heading[n, 0] - want[-1])) == pytest.approx(float(np.clip(rest, -turn, turn)), abs=1e-5)


def test_the_body_turns_to_the_route_five_cells_down():
    """With no turn limit the body faces, after one step, the point five coarse cells down the
    route (the greedy 8-neighbour descent of its field, in NumPy): on an open floor toward a goal
    30 cells across and 3 up, three diagonal steps then two straight, 31 degrees (one cell
    down: 45; the straight line: 5.7)."""
    hc = HumanConfig(turn_deg=180.0, turn_tol_rad=0.1)
    start, goal = (1.0, 1.0), (4.0, 1.3)
    ep = _episode([(start, goal, goal)])
    out = jax.jit(lambda hs: step_humans(jax.random.PRNGKey(0), hs, ep, jnp.asarray(FAR),
                                         NS(humans=hc, robot=RobotConfig()), RES, F))(_state(ep, heading=2.5))
    fld = _field(goal)
    r, c = round(start[1] / CELL), round(start[0] / CELL)
    for _ in range(5):
        nb = [(fld[min(max(r + dr, 0), G - 1), min(max(c + dc, 0), G - 1)], rr, cc)
              for dr in (-1, 0, 1) for dc in (-1, 0, 1)
              for rr, cc in [(min(max(r + dr, 0), G - 1), min(max(c + dc, 0), G - 1))]]
        _, r, c = min(nb, key=lambda t: t[0])
    want = math.atan2(r * CELL - start[1], c * CELL - start[0])
    assert float(out.heading[0]) == pytest.approx(want, abs=1e-5)
    assert want == pytest.approx(math.atan2(3, 5), abs=1e-6)


def test_replayed_pedestrians_follow_their_table_and_face_their_motion():
    xy = np.zeros((5, N, 2), np.float32)
    xy[:, 0] = [[1.0, 1.0], [1.1, 1.0], [1.1, 1.0], [1.1, 1.2], [0.9, 1.2]]  # walks, stops, up, then back (-x)
    xy[:, 1] = [[2.0, 2.0]] * 5
    on = np.ones((5, N), bool)
    on[3:, 1] = False  # leaves at row 3
    ep = NS(replay_xy=jnp.asarray(xy), replay_on=jnp.asarray(on), human_valid=jnp.array([True, True, False]))
    prev = None
    heads = []
    for t in range(7):  # past the table's end: its last row
        hs = replay_humans(ep, t, prev)
        np.testing.assert_array_equal(np.asarray(hs.xy), xy[min(t, 4)])
        np.testing.assert_array_equal(np.asarray(hs.present), on[min(t, 4)] & [True, True, False])
        heads.append(float(hs.heading[0]))
        for f in ("target", "stand", "waited", "finished"):  # (the scan carry: the walkers' shapes)
            v = np.asarray(getattr(hs, f))
            assert v.shape == (N,) and not v.any(), f
        assert hs.vel.shape == (N, 2) and not np.asarray(hs.vel).any()
        prev = hs
    # without a previous state, the table's last row faces the last motion (-x), not the default 0
    assert abs(float(replay_humans(ep, 4).heading[0])) == pytest.approx(math.pi, abs=1e-6)
    # t=0 heads +x (to row 1); t=1 stands (row 2 = row 1): keeps +x; t=2 up (to row 3); t=3, the
    # row before the last, toward the last (-x); at the end and after it, the last motion
    np.testing.assert_allclose(np.abs(heads), [0.0, 0.0, math.pi / 2, math.pi, math.pi, math.pi, math.pi], atol=1e-6)


def test_the_descent_picks_the_lowest_of_the_3x3_cells_first_in_row_major_order():
    """``_neighbours`` against a brute force on integer fields (many ties), at the edges too."""
    from envs.humans import _neighbours

    rng = np.random.default_rng(7)
    nb = jax.jit(jax.vmap(_neighbours, in_axes=(None, 0, 0)))
    for trial in range(4):
        fld = rng.integers(0, 4, size=(9, 11)).astype(np.float32)
        rs, cs = np.meshgrid(np.arange(9), np.arange(11), indexing="ij")
        got_r, got_c = (np.asarray(x) for x in nb(jnp.asarray(fld), jnp.asarray(rs.ravel()), jnp.asarray(cs.ravel())))
        for k, (r, c) in enumerate(zip(rs.ravel(), cs.ravel())):
            cells = [(min(max(r + dr, 0), 8), min(max(c + dc, 0), 10)) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
            best = min(cells, key=lambda rc: fld[rc])  # min keeps the first of equal values
            assert (got_r[k], got_c[k]) == best, (trial, r, c)


def test_init_starts_every_walker_still_at_its_first_point_and_unblocked():
    ep = _episode([((1.0, 1.0), (1.0, 3.0), (3.0, 3.0)), ((3.0, 3.0), (1.0, 1.0), (3.0, 1.0))], valid=[True, True, False])
    hs = init_humans(jax.random.PRNGKey(0), ep, NS(humans=HumanConfig()))
    assert hs.vel.shape == (N, 2) and hs.vel.dtype == jnp.float32 and not np.asarray(hs.vel).any()
    assert not np.asarray(hs.waited).any() and not np.asarray(hs.finished).any()
    np.testing.assert_array_equal(np.asarray(hs.present), [True, True, False])
    np.testing.assert_array_equal(np.asarray(hs.target), [1, 1, 1])


def _np_step(fld, start, speed, n_sub):
    """A walker's step on an open floor in NumPy: n_sub sub-steps of speed / n_sub, each toward the
    lowest of the 3 x 3 coarse cells around the current point, snapping onto that cell's centre
    when it is within the sub-step."""
    xy = np.asarray(start, np.float64)
    for _ in range(n_sub):
        r, c = (min(max(int(np.round(v / CELL)), 0), G - 1) for v in (xy[1], xy[0]))
        cells = [(min(max(r + dr, 0), G - 1), min(max(c + dc, 0), G - 1)) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
        rk, ck = min(cells, key=lambda rc: fld[rc])
        d = np.array([ck, rk]) * CELL - xy
        dist = np.linalg.norm(d)
        xy = xy + d if dist <= speed / n_sub else xy + d / max(dist, 1e-9) * (speed / n_sub)
    return xy


def test_a_step_is_three_sub_steps_of_the_descent_against_numpy():
    """One walker's step from points near coarse-cell centres toward random goals and toward goals
    one cell off an axis (a diagonal cell, then straight on: the route turns inside the step),
    against ``_np_step`` with three sub-steps; in several of these cases two or four sub-steps
    end elsewhere."""
    hc = HumanConfig(**INSTANT)
    rng = np.random.default_rng(11)
    cases = [(np.round(rng.uniform(0.6, 4.2, 2) / CELL) * CELL + rng.uniform(-0.02, 0.02, 2), rng.uniform(0.6, 4.2, 2),
              rng.uniform(0.05, 0.25)) for _ in range(6)]
    for sx, sy, swap in [(1, 1, False), (-1, 1, True), (1, -1, True), (-1, -1, False), (1, 1, True), (-1, 1, False)]:
        # a goal one cell off the axis: a diagonal step, then straight on (the turn inside the first step)
        off = np.array([sx * 12, sy * 1])[::-1 if swap else 1] * CELL
        start = np.array([2.4, 2.4]) + rng.uniform(-0.02, 0.02, 2)
        cases.append((start, start + off, rng.uniform(0.08, 0.2)))
    # 2.75 sub-steps from the goal's cell centre: two sub-steps toward it, the third snaps onto it
    cases += [(np.array([2.455, 1.6]), np.array([2.4, 1.6]), 0.06), (np.array([3.2, 2.89]), np.array([3.2, 3.0]), 0.12)]
    step = jax.jit(lambda hs, ep: step_humans(jax.random.PRNGKey(0), hs, ep, jnp.asarray(FAR),
                                              NS(humans=hc, robot=RobotConfig()), RES, F).xy)
    differ = {2: 0, 4: 0}
    for start, goal, speed in cases:
        ep = _episode([(start, goal, goal)], speed=speed)
        got = np.asarray(step(_state(ep, stand=0), ep))[0]
        fld = _field(goal)
        want = _np_step(fld, start, speed, 3)
        np.testing.assert_allclose(got, want, atol=2e-5, err_msg=f"{start} -> {goal} at {speed}")
        for k in differ:
            differ[k] += np.linalg.norm(_np_step(fld, start, speed, k) - want) > 1e-3
    assert differ[2] >= 3 and differ[4] >= 4, differ


def _np_step_blocked(fld, start, speed, blocked):
    """``_np_step`` (three sub-steps) where the fine cells ``blocked`` (row, col) may hold no
    walker: a sub-step whose point is blocked snaps onto the route's next coarse centre when that
    is within 1.5 sub-steps, and otherwise stays."""
    xy, sub = np.asarray(start, np.float64), speed / 3
    for _ in range(3):
        r, c = (min(max(int(np.round(v / CELL)), 0), G - 1) for v in (xy[1], xy[0]))
        cells = [(min(max(r + dr, 0), G - 1), min(max(c + dc, 0), G - 1)) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
        rk, ck = min(cells, key=lambda rc: fld[rc])
        tgt = np.array([ck, rk]) * CELL
        d = tgt - xy
        dist = np.linalg.norm(d)
        cand = tgt if dist <= sub else xy + d / dist * sub
        if (int(np.round(cand[1] / RES)), int(np.round(cand[0] / RES))) in blocked:
            cand = tgt if dist <= 1.5 * sub else xy
        xy = cand
    return xy


@pytest.mark.parametrize("speed,passes", [(0.15, False), (0.21, True)])
def test_a_walker_whose_sub_step_touches_a_wall_snaps_to_the_next_centre_or_waits(speed, passes):
    """Fine cell (20, 21) (x 1.05 m, y 1.0 m) between the coarse centres x = 1.0 and 1.1 may hold
    no disk. Walking +x from (1.0, 1.0): at 0.21 m/step the next centre is within 1.5 sub-steps
    (0.105 m), so the walker snaps onto it and walks on; at 0.15 m/step it is not (0.075 m), so it
    waits where it is, step after step."""
    clear = np.asarray(CLEAR).copy()
    clear[20, 21] = 0.0
    ep = _episode([((1.0, 1.0), (3.0, 1.0), (3.0, 3.0))], speed=speed)._replace(clear_m=jnp.asarray(clear))
    r = _roll(HumanConfig(stand_min_steps=0, stand_max_steps=0, **INSTANT), ep, _state(ep))
    want = _np_step_blocked(_field((3.0, 1.0)), (1.0, 1.0), speed, {(20, 21)})
    np.testing.assert_allclose(r.xy[0, 0], want, atol=2e-5)
    if passes:
        assert want[0] > 1.1 and r.xy[5, 0, 0] > 1.5
    else:
        np.testing.assert_array_equal(r.xy[:, 0], np.broadcast_to([1.0, 1.0], r.xy[:, 0].shape))


def test_repelled_walkers_back_off_head_on_and_wait_for_the_robot_as_the_others_do():
    """``humans.avoidance=repel`` through the walkers' step: two walkers head-on 1.5 m apart are
    pushed back at the first step (the blocking model walks them on: nobody is within 0.8 m);
    a reacting walker with the robot 0.9 m ahead stands and gives its waypoint up on the 11th
    step, and walks at its speed when the robot is far."""
    kw = dict(react_to_robot=True, stand_min_steps=0, stand_max_steps=0, **INSTANT)
    ep = _episode([((2.0, 2.0), (4.0, 2.0), (4.0, 4.0)), ((3.5, 2.0), (1.0, 2.0), (1.0, 4.0))])
    r = _roll(HumanConfig(avoidance="repel", **kw), ep, _state(ep))
    assert r.xy[0, 0, 0] < 2.0 and r.xy[0, 1, 0] > 3.5
    r = _roll(HumanConfig(**kw), ep, _state(ep))
    assert r.xy[0, 0, 0] == pytest.approx(2.09, abs=1e-5) and r.xy[0, 1, 0] == pytest.approx(3.41, abs=1e-5)
    one = _episode([((1.5, 2.0), (4.0, 2.0), (4.0, 4.0))])
    r = _roll(HumanConfig(avoidance="repel", **kw), one, _state(one), robot=(2.4, 2.0))
    assert np.all(r.moves[:11, 0] == 0.0) and r.target[9, 0] == 1 and r.target[10, 0] == 2
    assert np.all(r.waited[:10, 0] == np.arange(1, 11))
    r = _roll(HumanConfig(avoidance="repel", **kw), one, _state(one))
    assert r.moves[0, 0] == pytest.approx(0.09, abs=2e-6) and not r.waited.any()


@pytest.mark.parametrize("model", ["social_force", "orca"])
@pytest.mark.parametrize("length", [0.0, 0.8])
def test_the_walkers_step_hands_the_crowd_models_the_route_and_the_robot(model, length):
    """``humans.avoidance=social_force|orca`` through the walkers' step equals the model's own
    step called with the route's proposal (the blocking model's step where nobody blocks), the
    robot before and after its move, its radius and half axis max(0, L / 2 - r) (0 for a disk),
    and its heading; the body faces the velocity. Two walkers apart, the robot 0.7 m from one,
    moving."""
    from envs import humans as hm

    kw = dict(stand_min_steps=0, stand_max_steps=0, **INSTANT)
    ep = _episode([((2.0, 2.0), (4.0, 2.0), (4.0, 4.0)), ((2.0, 3.5), (2.0, 1.0), (4.0, 1.0))])
    hs = _state(ep).replace(vel=jnp.asarray([[0.3, 0.0], [0.0, -0.2], [0.0, 0.0]], jnp.float32))
    robot, robot_prev, robot_heading = jnp.array([2.5, 2.5]), jnp.array([2.55, 2.45]), 2.3
    rc = RobotConfig(body_length_m=length)
    hc = HumanConfig(avoidance=model, **kw)

    def step(h):
        return step_humans(jax.random.PRNGKey(0), hs, ep, robot, NS(humans=h, robot=rc), RES, F,
                           robot_prev_xy=robot_prev, robot_heading=robot_heading)

    prop = step(HumanConfig(**kw)).xy  # nobody within reach of the blocking rules: the proposal itself
    got = step(hc)
    ref = hm.social_force_step if model == "social_force" else hm.orca_crowd_step
    half = max(0.0, 0.5 * length - rc.radius_m) if length > 0 else 0.0
    xy, vel, _ = ref(hs, ep, prop, jnp.asarray([True, True, False]), ep.human_valid, robot, robot_prev, hc, RES,
                     rc.radius_m, True, robot_half=half, robot_heading=robot_heading)
    np.testing.assert_array_equal(np.asarray(got.xy), np.asarray(xy))
    np.testing.assert_array_equal(np.asarray(got.vel), np.asarray(vel))
    v = np.asarray(vel)
    moving = np.linalg.norm(v, axis=1) > 1e-3
    assert moving[:2].all()
    np.testing.assert_allclose(np.asarray(got.heading)[moving], np.arctan2(v[moving, 1], v[moving, 0]), atol=1e-6)
    # the robot's motion matters to the model: read as standing still, another step
    still = ref(hs, ep, prop, jnp.asarray([True, True, False]), ep.human_valid, robot, robot, hc, RES, rc.radius_m,
                True, robot_half=half, robot_heading=robot_heading)[1]
    assert not np.array_equal(np.asarray(still), v)
