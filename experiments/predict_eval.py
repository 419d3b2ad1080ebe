"""``snmap predict-eval``: the trajectory predictors scored on real pedestrians (ETH/UCY protocol).

Every predictor is the ``sncore.prediction`` function the policy uses, run on windows of 8
observed and 12 predicted frames (0.4 s apart). Units: the policy's parameters count simulator
steps; the data's count frames. The simulator's humans walk ``HumanConfig.step_m`` per step, which
at a nominal walking speed of 1.3 m/s makes one step ``SIM_STEP_S`` seconds; that one factor
converts ``d_step`` (m per step) and the per-step decays both ways.

Calibration: ``fit`` minimises the mean ADE with optax (Adam) over the predictor's continuous
parameters (history length by a grid), leave-one-scene-out: fitted on the other scenes, each
weighted equally, scored on the held-out one.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from envs import ethucy
from envs.config import preset
from sncore.fields import check_range

HUMAN_STEP_M = preset("socialnav_map").humans.step_m  # the default preset's human step (m per simulator step)
SIM_STEP_S = ethucy.sim_step_s(HUMAN_STEP_M)  # at ethucy.NOMINAL_WALK_MPS
ALPHA_GRID = tuple(round(0.1 * i, 1) for i in range(11))
FIT_STEPS = 400


def per_frame(d_step_m_per_step: float) -> float:
    """A simulator distance per step as metres per data frame."""
    return d_step_m_per_step * ethucy.FRAME_S / SIM_STEP_S


def decay_per_step(decay_per_frame: float) -> float:
    """A per-frame geometric decay as the per-simulator-step decay with the same time constant."""
    return float(decay_per_frame) ** (SIM_STEP_S / ethucy.FRAME_S)


# ----------------------------------------------------------------------------- predictors
def _heading(obs_xy):
    """Heading (rad) from the last observed displacement and whether it moved at all."""
    import jax.numpy as jnp

    d = obs_xy[:, -1] - obs_xy[:, -2]
    return jnp.arctan2(d[:, 1], d[:, 0]), jnp.linalg.norm(d, axis=-1) > 1e-6


def predict(method: str, obs_xy, pred_len: int, p: dict):
    """Predicted positions [P, pred_len, 2] for ``method`` from observed [P, obs, 2] (m).

    ``p`` holds the method's parameters in data units (frames): ``n`` (history length),
    ``d_step`` (m per frame), ``w_base``, ``alpha``, ``lag_decay``, ``scale``, ``damping``."""
    import jax.numpy as jnp

    from sncore import prediction as pr

    P = obs_xy.shape[0]
    xy = obs_xy[:, -1]
    if method == "cvm":
        v = obs_xy[:, -1] - obs_xy[:, -2]
        return xy[:, None] + jnp.arange(1, pred_len + 1, dtype=obs_xy.dtype)[None, :, None] * v[:, None]
    if method == "velocity":
        out, _ = pr.velocity_prediction(obs_xy, jnp.ones(obs_xy.shape[:2], bool), p["lag_decay"], p["scale"],
                                        p["damping"], pred_len)
        return out
    heading, moving = _heading(obs_xy)
    p_orient = pr.orientation_prediction(xy, heading, p.get("d_step", 0.0), pred_len)
    p_orient = jnp.where(moving[:, None, None], p_orient, xy[:, None])  # no heading when standing: stay
    if method == "orientation":
        return p_orient
    # the last n observed points: a validity mask, so that n can be traced (one compile for all n)
    n_obs = obs_xy.shape[1]
    n = p.get("n", n_obs)
    valid = jnp.broadcast_to(jnp.arange(n_obs) >= n_obs - n, (P, n_obs))
    p_hist, ok = pr.history_prediction(obs_xy, valid, pred_len)
    if method == "history":
        return p_hist
    if method == "fusion":
        return pr.fuse(p_hist, ok, p_orient, p["w_base"], p["alpha"])
    raise ValueError(f"unknown predictor {method!r}")


def errors(pred, fut, eps: float = 0.0):
    """(ADE, FDE) in metres, averaged over the rows. ``eps`` > 0 (fitting only) keeps the gradient
    finite where a prediction is exact (standing pedestrians)."""
    import jax.numpy as jnp

    e = jnp.sqrt(jnp.sum((pred - fut) ** 2, axis=-1) + eps)
    return e.mean(), e[:, -1].mean()


# ----------------------------------------------------------------------------- calibration
_FREE = {  # parameter -> (to unconstrained, from unconstrained)
    "w_base": ("sigmoid",), "alpha": ("sigmoid",), "lag_decay": ("sigmoid",), "damping": ("sigmoid",),
    "d_step": ("softplus",), "scale": ("softplus",),
}


def _to_u(name, v):
    v = float(v)
    if _FREE[name][0] == "sigmoid":
        v = min(max(v, 1e-4), 1 - 1e-4)
        return math.log(v / (1 - v))
    return math.log(math.expm1(max(v, 1e-4)))


def _from_u(name, u):
    import jax

    return jax.nn.sigmoid(u) if _FREE[name][0] == "sigmoid" else jax.nn.softplus(u)


def fit(method: str, train: list, pred_len: int, init: dict, fixed: dict | None = None, steps: int = FIT_STEPS,
        lr: float = 0.05):
    """Adam on the mean over training scenes of each scene's ADE; returns (params, training ADE).

    ``train``: list of (obs [P, obs, 2], fut [P, pred, 2]) arrays, one per scene. ``fixed``
    parameters are traced too, so fits that differ only in them share one compiled program."""
    import jax.numpy as jnp

    fixed = dict(fixed or {})
    names = tuple(sorted(init))
    u0 = {k: jnp.float32(_to_u(k, init[k])) for k in names}
    data = tuple((jnp.asarray(o, jnp.float32), jnp.asarray(f, jnp.float32)) for o, f in train)
    run = _runner(method, pred_len, names, tuple(sorted(fixed)), int(steps), float(lr))
    u, final = run(u0, {k: jnp.float32(v) for k, v in fixed.items()}, data)
    params = {k: float(_from_u(k, u[k])) for k in names} | fixed
    if not np.isfinite(float(final)):
        raise ValueError(f"fit of {method} diverged (non-finite ADE)")
    return params, float(final)


@functools.lru_cache(maxsize=32)
def _runner(method, pred_len, names, fixed_names, steps, lr):
    import jax
    import optax

    def loss(u, fixed, data):
        p = {k: _from_u(k, u[k]) for k in names} | dict(fixed)
        return sum(errors(predict(method, o, pred_len, p), f, 1e-12)[0] for o, f in data) / len(data)

    opt = optax.adam(lr)

    @jax.jit
    def run(u, fixed, data):
        def body(carry, _):
            u, s = carry
            val, g = jax.value_and_grad(loss)(u, fixed, data)
            upd, s = opt.update(g, s, u)
            return (optax.apply_updates(u, upd), s), val

        (u, _), _ = jax.lax.scan(body, (u, opt.init(u)), None, length=steps)
        return u, loss(u, fixed, data)

    return run


def fit_fusion(train, obs_len, pred_len, defaults):
    """The paper's fusion: (w_base, alpha, d_step) by Adam for each history length, the best kept."""
    best = None
    for n in range(2, obs_len + 1):
        p, val = fit("fusion", train, pred_len, {k: defaults[k] for k in ("w_base", "alpha", "d_step")},
                     fixed={"n": n})
        if best is None or val < best[1]:
            best = (p, val)
    return best


VELOCITY_INIT = {"lag_decay": 0.05, "scale": 1.0, "damping": 0.98}  # near the constant-velocity model


# ----------------------------------------------------------------------------- the command
def policy_defaults(obs_len: int):
    """The policy's predictor defaults (``sncore.config.Hyper``) in data units."""
    from sncore.config import Hyper, PolicyConfig

    h, c = Hyper(), PolicyConfig()
    return {"w_base": float(h.w_base), "alpha": float(h.alpha), "d_step": per_frame(float(h.d_step)),
            "n": min(c.history, obs_len)}


def load(data_dir: str, obs: int, pred: int):
    """Scenes as (name, observed [P, obs, 2], future [P, pred, 2], windows): each scene's windows
    pooled over its files (windows slide within a file; a scene's score is the mean over all of its
    pedestrian-windows, as the protocol computes it)."""
    scenes = []
    for name, paths in ethucy.scenes(data_dir):
        parts = [ethucy.windows(ethucy.read_tracks(p, name), obs, pred) for p in paths]
        xy = np.concatenate([x for x, _ in parts]) if parts else np.zeros((0, obs + pred, 2))
        if len(xy):
            scenes.append((name, xy[:, :obs], xy[:, obs:], sum(len(np.unique(w)) for _, w in parts)))
    if not scenes:
        raise ValueError(f"--data: no scene under {data_dir!r} has a window of {obs + pred} frames "
                         "with two pedestrians present throughout")
    return scenes


def evaluate_all(scenes, obs: int, pred: int, fit_steps: int = FIT_STEPS, on_progress=None):
    """Every method's per-scene (ADE, FDE); calibrated methods leave-one-scene-out."""
    import jax.numpy as jnp

    defaults = policy_defaults(obs)
    table, fits = {}, {}

    def score(name, method, params_by_scene):
        table[name] = {}
        for (sc, o, f, _), p in zip(scenes, params_by_scene):
            a, fd = errors(predict(method, jnp.asarray(o, jnp.float32), pred, p), jnp.asarray(f, jnp.float32))
            table[name][sc] = {"ADE": float(a), "FDE": float(fd)}

    same = lambda p: [p] * len(scenes)
    score("cvm", "cvm", same({}))
    score("history", "history", same({"n": defaults["n"]}))
    score("orientation", "orientation", same({"d_step": defaults["d_step"]}))
    score("fusion", "fusion", same(defaults))
    for a in ALPHA_GRID:
        score(f"fusion/alpha={a}", "fusion", same(defaults | {"alpha": a}))
    if len(scenes) >= 2:
        fus, vel = [], []
        for i, (sc, *_rest) in enumerate(scenes):
            train = [(o, f) for j, (_, o, f, _) in enumerate(scenes) if j != i]
            pf, _ = fit_fusion(train, obs, pred, defaults)
            pv, _ = fit("velocity", train, pred, VELOCITY_INIT, steps=fit_steps)
            fus.append(pf)
            vel.append(pv)
            fits[sc] = {"fusion": pf, "velocity": pv}
            if on_progress:
                on_progress(i + 1)
        score("fusion/fitted", "fusion", fus)
        score("velocity/fitted", "velocity", vel)
    return table, fits


def fit_all(scenes, obs, pred, fit_steps=FIT_STEPS):
    """The velocity predictor fitted on every scene (for the policy), in data and simulator units."""
    pv, val = fit("velocity", [(o, f) for _, o, f, _ in scenes], pred, VELOCITY_INIT, steps=fit_steps)
    sim = {"v_lag_decay": decay_per_step(pv["lag_decay"]), "v_scale": pv["scale"],
           "v_damping": decay_per_step(pv["damping"])}
    return {"data_units": pv, "train_ADE": val, "policy_set": sim}


def summarise(table, scenes):
    names = [s[0] for s in scenes]
    out = {}
    for m, per in table.items():
        out[m] = {"ADE": float(np.mean([per[s]["ADE"] for s in names])),
                  "FDE": float(np.mean([per[s]["FDE"] for s in names])), "scenes": per}
    return out


def markdown(methods, scenes) -> str:
    names = [s[0] for s in scenes]
    head = "| predictor | " + " | ".join(f"{n} ADE / FDE" for n in names) + " | mean ADE / FDE |"
    lines = [head, "|" + "---|" * (len(names) + 2)]
    for m, r in methods.items():
        cells = [f"{r['scenes'][n]['ADE']:.3f} / {r['scenes'][n]['FDE']:.3f}" for n in names]
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {r['ADE']:.3f} / {r['FDE']:.3f} |")
    return "\n".join(lines)


def add_parser(sub):
    p = sub.add_parser("predict-eval", help="score the trajectory predictors on real pedestrian tracks (ETH/UCY)",
                       description="Score the constant-velocity model, the paper's history, orientation and "
                                   "fused predictors (over an alpha grid and at the policy's defaults) and the "
                                   "project's velocity predictor on ETH/UCY-format tracks; calibrated rows are "
                                   "fitted with optax leave-one-scene-out.")
    p.add_argument("--data", default=ethucy.DATA_DIR,
                   help="folder of track files (tab-separated frame_id ped_id x y); default: the bundled "
                        "ETH, HOTEL and ZARA1 test splits")
    p.add_argument("--obs", type=int, default=8, help="observed frames (default 8 = 3.2 s)")
    p.add_argument("--pred", type=int, default=12, help="predicted frames (default 12 = 4.8 s)")
    p.add_argument("--fit-steps", type=int, default=FIT_STEPS, help="Adam steps per calibration")
    p.add_argument("--json", default=None, help="write the results here (metres)")
    p.set_defaults(func=run)
    return p


def run(args):
    check_range("--obs", args.obs, 2, 50)
    check_range("--pred", args.pred, 1, 100)
    check_range("--fit-steps", args.fit_steps, 1, 100_000)
    from experiments.files import write_json
    from experiments.progress import Progress

    scenes = load(args.data, args.obs, args.pred)
    with Progress(len(scenes) if len(scenes) >= 2 else 1, "fit (leave one scene out)") as bar:
        table, fits = evaluate_all(scenes, args.obs, args.pred, args.fit_steps, on_progress=bar.set)
    methods = summarise(table, scenes)
    result = {"windows": int(sum(len(s[1]) for s in scenes)), "obs": args.obs, "pred": args.pred,
              "frame_s": ethucy.FRAME_S, "sim_step_s": SIM_STEP_S,
              "scenes": {s[0]: {"windows": len(s[1]), "frame_windows": s[3]} for s in scenes},
              "methods": methods, "fits": fits}
    if len(scenes) >= 2:
        result["velocity_all_scenes"] = fit_all(scenes, args.obs, args.pred, args.fit_steps)
    print(markdown(methods, scenes))
    if "velocity_all_scenes" in result:
        s = result["velocity_all_scenes"]["policy_set"]
        print("\nvelocity predictor fitted on every scene, as policy settings: "
              + " ".join(f"--set {k}={v:.4g}" for k, v in s.items()) + " --set velocity_predictor=true")
    if args.json:
        write_json(args.json, result)
    return 0
