"""Which disks SocialNav-Map stamps for its humans (``policy.predicted_disks``), under every
combination of Table II's and SocialNav-Map+'s switches, against an independent NumPy reading of
the paper's rules (no environment: one compiled function, the switches are traced)."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sncore import policy as snm
from sncore.config import Hyper, PolicyConfig

K, n = 4, 5  # horizon, history length
PC = PolicyConfig(map_cells=64, window_cells=32, max_humans=3, history=n, horizon=K)
RES = PC.resolution_m
# human 0 walks (five positions: a bent line, so the least-squares line is not the last step's
# velocity), human 1 was seen once (no history line, no velocity), human 2 is not observed now
HIST = np.zeros((3, n, 2), np.float32)
HIST[0] = [[1.0, 1.0], [1.1, 1.02], [1.2, 1.01], [1.32, 1.05], [1.4, 1.1]]
HIST[1, -1] = [2.0, 2.5]
HIST[2] = [[0.5, 2.0], [0.55, 2.0], [0.6, 2.0], [0.65, 2.0], [0.7, 2.0]]
VALID = np.array([[True] * n, [False] * (n - 1) + [True], [True] * (n - 1) + [False]])
XY = np.stack([HIST[0, -1], HIST[1, -1], [0.7, 2.0]]).astype(np.float32)
HEADING = np.array([0.3, -2.0, 1.0], np.float32)
OBS = {"humans_xy": jnp.asarray(XY), "humans_heading": jnp.asarray(HEADING),
       "humans_valid": jnp.array([True, True, False])}
ST = snm.PolicyState(start=jnp.zeros(3), static_map=None, expire=None, marks=None, hist_xy=jnp.asarray(HIST),
                     hist_valid=jnp.asarray(VALID), t=0, stuck=0, lost=0, last=0)
DISKS = jax.jit(snm.predicted_disks)
SWITCHES = ("history_prediction", "orientation_prediction", "fusion", "dynamic_obstacles", "band_footprint",
            "velocity_predictor")


def _expected(h: Hyper):
    """Per human: (centres [1 + 2K, 2] m, on [1 + 2K], radii [1 + 2K] cells, life [1 + 2K]) of
    its position and its two predicted trajectories, before the band."""
    k = np.arange(1, K + 1)
    out = []
    for i in range(3):
        ok = VALID[i]
        t = np.arange(n)[ok]
        if ok.sum() >= 2:  # numpy.polyfit's line through the valid history, at t = n - 1 + k
            line = [np.polyval(np.polyfit(t, HIST[i, ok, d], 1), n - 1 + k) for d in range(2)]
            p_hist = np.stack(line, -1)
        else:
            p_hist = None
        d = np.array([np.cos(HEADING[i]), np.sin(HEADING[i])])
        p_or = XY[i] + k[:, None] * h.d_step * d
        use_h = h.history_prediction and p_hist is not None
        use_o = h.orientation_prediction
        if use_h and use_o:
            wh = np.where(k <= h.fusion_points, h.w_base * h.alpha ** k, 0.0)[:, None]
            blend = wh * p_hist + (1 - wh) * p_or
        if h.velocity_predictor:  # lag decay 0, scale 1, no damping: the constant-velocity model
            if ok[-1] and ok[-2]:
                first = XY[i] + k[:, None] * (HIST[i, -1] - HIST[i, -2])
            else:
                first = p_or
            first_on, second_on = True, False
        elif h.fusion:
            first = blend if (use_h and use_o) else (p_hist if use_h else p_or)
            first_on, second_on = use_h or use_o, False
        else:  # both predictions stamped, unblended
            first = p_hist if use_h else p_or
            first_on, second_on = use_h or use_o, use_h and use_o
        here = bool(OBS["humans_valid"][i]) and h.dynamic_obstacles
        pred = not h.band_footprint
        centres = np.concatenate([XY[i][None], first, p_or])
        on = np.array([here] + [here and first_on and pred] * K + [here and second_on and pred] * K)
        life_pred = h.t_decay if h.pred_decay < 0 else h.pred_decay
        radii = np.array([h.r_human / RES] + [h.pred_width / RES] * (2 * K))
        life = np.array([h.t_decay] + [life_pred] * (2 * K))
        band_on = np.array([here and first_on] * K + [here and second_on] * K) & h.band_footprint
        out.append((centres, on, radii, life, band_on))
    return out


BASE = Hyper(r_human=0.3, pred_width=0.2, d_step=0.07, w_base=0.8, alpha=0.6, fusion_points=3.0, t_decay=5.0,
             pred_decay=2.0, v_lag_decay=0.0, v_scale=1.0, v_damping=1.0)


@pytest.mark.parametrize("extra", [{}, {"pred_decay": -1.0, "fusion_points": 100.0, "w_base": 1.0, "alpha": 0.5}])
def test_every_combination_of_the_switches_stamps_the_disks_the_paper_describes(extra):
    P = 3 * (1 + 2 * K)
    seen = set()
    for vals in itertools.product([False, True], repeat=len(SWITCHES)):
        h = BASE.replace(**extra, **dict(zip(SWITCHES, vals)))
        r = DISKS(snm.make_config(PC, h), ST, OBS)
        centres, radii, mask, life = (np.asarray(r[j]) for j in (0, 1, 2, 4))
        want = _expected(h)
        m = mask[:P].reshape(3, 1 + 2 * K)
        for i, (c, on, rad, lf, band_on) in enumerate(want):
            np.testing.assert_array_equal(m[i], on, err_msg=f"{dict(zip(SWITCHES, vals))} human {i}")
            got_c = centres[:P].reshape(3, 1 + 2 * K, 2)[i]
            np.testing.assert_allclose(got_c[on], c[on], atol=2e-5, err_msg=f"{dict(zip(SWITCHES, vals))} human {i}")
            np.testing.assert_allclose(radii[:P].reshape(3, -1)[i][on], rad[on], rtol=1e-6)
            np.testing.assert_allclose(life[:P].reshape(3, -1)[i][on], lf[on], rtol=1e-6)
            # the released band: samples around each predicted point that is on, none elsewhere
            b = mask[P:].reshape(3, 2 * K, -1)[i]
            np.testing.assert_array_equal(b.any(-1), band_on, err_msg=f"{dict(zip(SWITCHES, vals))} human {i}")
            assert (life[P:].reshape(3, 2 * K, -1)[i][b] == lf[1]).all()
        seen.add(tuple(m.sum(1)) + (int(mask[P:].sum() > 0),))
    # nothing; positions only; positions and the band; one trajectory (human 1 without history, or
    # with it); both trajectories (no fusion)
    assert len(seen) == 6
