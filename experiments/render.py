"""``snmap render``: an animated top-down view of one episode (GIF, or MP4 when ffmpeg is there).

Left: the true map with the robot, humans with their last 10 positions and the three predicted
trajectories (history, orientation, fused), dynamic obstacles fading with age, the planned path,
the short-term goal, the goal and the intermediate goal, and the depth image as an inset.
Right: the robot's own map in its planning window (obstacles from depth, collision marks, the
dynamic layer, the Eikonal field). The last frame shows the episode's metrics.
"""

from __future__ import annotations

import argparse
import io
import pathlib
import shutil

import jax
import numpy as np

from envs.metrics import episode_metrics
from envs.rollout import reset_with_redraws
from experiments.files import write_bytes, write_with
from experiments.flags import env_spec, method_specs, parse_params
from experiments.methods import resolve
from sncore.eikonal import reachable
from sncore.fields import check_range


def record_episode(env, method: str, key, settings=None, params=None):
    """Step one episode of ``method`` (a ``--methods`` name) with the user's exact ``settings`` in
    Python (jitted stages) and keep what the frames need: the true scene every step, and the
    method's drawable internals when its policy has ``explain`` (``envs.policy.DRAWABLES``)."""
    pol = resolve(method, settings, params).build(env)
    st, _ = jax.jit(lambda k: reset_with_redraws(env, k))(key)
    step = jax.jit(env.step)
    frames = []
    if pol.explain is not None:
        act = jax.jit(lambda p, s: pol.explain(pol.params, p, s.obs, s.pipeline_state))
    else:
        act = jax.jit(lambda p, s: pol.act(pol.params, p, s.obs, s.pipeline_state) + ({},))
    ps = jax.jit(lambda s: pol.init(pol.params, s.obs, s.pipeline_state))(st)
    hist = []
    while True:
        sim = st.pipeline_state
        fr = {"pose": np.asarray(sim.pose), "humans": np.asarray(sim.humans.xy),
              "valid": np.asarray(sim.ep.human_valid & sim.humans.present), "depth": np.asarray(st.obs["depth"]), "t": int(sim.t)}
        hist.append(fr["humans"])
        if bool(sim.done):
            if frames:  # the last frame keeps the last plan (the policy does not act any more)
                fr.update({k: v for k, v in frames[-1].items() if k not in fr})
            frames.append(fr)
            break
        ps, a, drawn = act(ps, st)
        drawn = jax.tree_util.tree_map(np.asarray, drawn)
        if "map_dynamic" in drawn:  # the dynamic cells as world points, for the scene panel
            live = drawn["map_dynamic"] > 0
            drawn["dynamic_xy"], drawn["dynamic_life"] = drawn["map_cells_xy"][live], drawn["map_dynamic"][live]
            del drawn["map_cells_xy"]
        fr.update(drawn, history=np.array(hist[-10:]), action=int(a))
        frames.append(fr)
        st = step(st, a)
    sim = st.pipeline_state
    m = episode_metrics(env.success(sim), sim.collided, sim.ep.geodesic_m, sim.path_m, sim.t, sim.psc_steps,
                        np.any(np.asarray(sim.ep.human_valid)), sim.min_human_m, sim.bumps)
    metrics = {k: float(v) for k, v in m.items()}
    return {"frames": frames, "heights": np.asarray(sim.ep.heights), "goal": np.asarray(sim.ep.goal),
            "res": env.res, "metrics": metrics, "method": method, "robot_r": env.cfg.robot.radius_m,
            "human_r": env.cfg.humans.radius_m}


def draw_frame(rec, i: int, final: bool = False):
    """One frame as an RGB array [H, W, 3]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fr = rec["frames"][i]
    res = rec["res"]
    Hm, Wm = rec["heights"].shape
    has_map = "map_field" in fr
    fig, axes = plt.subplots(1, 2 if has_map else 1, figsize=(10 if has_map else 5.5, 5), dpi=80)
    ax = axes[0] if has_map else axes
    ext = (-res / 2, (Wm - .5) * res, -res / 2, (Hm - .5) * res)
    ax.imshow(rec["heights"] > 0, origin="lower", cmap="Greys", extent=ext, vmin=0, vmax=1.6)
    trail = np.array([f["pose"] for f in rec["frames"][:i + 1]])
    ax.plot(trail[:, 0], trail[:, 1], "-", color="tab:blue", lw=1.2)
    x, y, th = fr["pose"]
    ax.add_patch(plt.Circle((x, y), rec["robot_r"], color="tab:blue", alpha=0.7))
    ax.arrow(x, y, 0.4 * np.cos(th), 0.4 * np.sin(th), width=0.03, color="k")
    ax.plot(*rec["goal"], "*", color="tab:green", ms=14, label="goal")
    if has_map:
        # dynamic obstacles in the window, fading with age, drawn in world coordinates
        w = fr.get("dynamic_xy", np.zeros((0, 2)))
        if len(w):
            ax.scatter(w[:, 0], w[:, 1], s=2, c=np.clip(fr["dynamic_life"], 0, 1), cmap="Oranges", vmin=0, vmax=1,
                       marker="s", linewidths=0)
        for j in np.nonzero(fr["valid"])[0]:
            h = fr["history"][:, j]
            ax.plot(h[:, 0], h[:, 1], ".", color="tab:red", ms=2)
        for (lab, pred), col in zip(fr.get("predictions", {}).items(), ("tab:purple", "tab:olive", "tab:orange", "tab:pink")):
            for j in np.nonzero(fr["valid"])[0]:
                ax.plot(pred[j, :, 0], pred[j, :, 1], "-", color=col, lw=1, label=lab if j == np.nonzero(fr["valid"])[0][0] else None)
        if "path" in fr:
            ax.plot(fr["path"][:, 0], fr["path"][:, 1], "-", color="tab:cyan", lw=1.5, label="plan")
        if "short_term_goal" in fr:
            ax.plot(*fr["short_term_goal"], "o", color="tab:cyan", ms=5)
        if "goal" in fr:
            ax.plot(*fr["goal"], "x", color="tab:green", ms=9, mew=2, label="(intermediate) goal")
    for j in np.nonzero(fr["valid"])[0]:
        ax.add_patch(plt.Circle(tuple(fr["humans"][j]), rec["human_r"], color="tab:red", alpha=0.6))
    ax.set_xlim(0, Wm * res)
    ax.set_ylim(0, Hm * res)
    ax.set_aspect("equal")
    ax.set_title(f"{rec['method']}  step {fr['t']}", fontsize=9)
    if has_map:
        ax.legend(fontsize=6, loc="lower right")
    ins = ax.inset_axes([0.0, 0.78, 0.3, 0.22])
    ins.imshow(fr["depth"], cmap="viridis", vmin=0, vmax=5)
    ins.set_xticks([])
    ins.set_yticks([])
    if has_map:
        ax2 = axes[1]
        fld = np.where(np.asarray(reachable(fr["map_field"])), fr["map_field"], np.nan)
        ax2.imshow(fld, origin="lower", cmap="Blues_r", alpha=0.6)
        if "map_obstacles" in fr:
            ax2.imshow(np.ma.masked_equal(fr["map_obstacles"].astype(float), 0), origin="lower", cmap="Greys",
                       vmin=0, vmax=1)
        dyn = np.ma.masked_less_equal(fr.get("map_dynamic", np.zeros_like(fld)), 0)
        ax2.imshow(dyn, origin="lower", cmap="Oranges", vmin=0, vmax=1, alpha=0.8)
        ax2.set_title("the robot's map (planning window): depth obstacles, dynamic layer, field", fontsize=8)
        ax2.set_xticks([])
        ax2.set_yticks([])
    if final:
        m = rec["metrics"]
        txt = (f"SR {m['SR']:.0f}  SPL {m['SPL']:.2f}  PSC {m['PSC']:.2f}  H-Coll {m['H_Coll']:.0f}  "
               f"Final {m['Final']:.2f}  steps {m['steps']:.0f}")
        fig.suptitle(txt, fontsize=10, color="darkred")
    fig.tight_layout()
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img


def write_movie(rec, path, fps: int = 8, every: int = 1):
    """GIF (Pillow) or MP4 (ffmpeg, when installed) with a last frame holding the metrics."""
    from PIL import Image

    path = pathlib.Path(path)
    n = len(rec["frames"])
    idx = list(range(0, n - 1, every)) + [n - 1]
    imgs = [draw_frame(rec, i) for i in idx] + [draw_frame(rec, n - 1, final=True)]
    if path.suffix.lower() == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise ValueError("--out: .mp4 needs ffmpeg on the PATH; use a .gif name")
        import subprocess

        def ffmpeg(tmp):
            h, w = imgs[0].shape[:2]
            proc = subprocess.Popen(["ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                                     "-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-pix_fmt", "yuv420p",
                                     "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-f", "mp4", str(tmp)],
                                    stdin=subprocess.PIPE)
            for im in imgs:
                proc.stdin.write(im.tobytes())
            proc.stdin.close()
            if proc.wait() != 0:
                raise ValueError("--out: ffmpeg failed to write the movie")

        write_with(path, ffmpeg)
    else:
        buf = io.BytesIO()
        frames = [Image.fromarray(im) for im in imgs]
        frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:], duration=int(1000 / fps),
                       loop=0)
        write_bytes(path, buf.getvalue())
    return len(imgs)


def run(args) -> int:
    if not 0 <= args.episode < 10**9:
        raise ValueError(f"--episode must be in [0, 1e9); got {args.episode}")
    check_range("--every", args.every, 1, 100)
    if pathlib.Path(args.out).suffix.lower() not in (".gif", ".mp4"):
        raise ValueError(f"--out must end in .gif or .mp4; got {args.out!r}")
    (spec,) = method_specs([args.method], args.set, parse_params(args.params, [args.method]))
    env = env_spec(args).build()
    key = jax.random.fold_in(jax.random.PRNGKey(args.seed), args.episode)  # as snmap evaluate
    rec = record_episode(env, spec.name, key, spec.settings_dict, spec.params)
    pathlib.Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    n = write_movie(rec, args.out, fps=args.fps, every=args.every)
    m = rec["metrics"]
    print(f"{args.out}: {n} frames, {len(rec['frames']) - 1} steps; SR {m['SR']:.0f} H-Coll {m['H_Coll']:.0f} "
          f"Final {100 * m['Final']:.1f}")
    return 0


def add_parser(sub):
    p = sub.add_parser("render", help="an animated top-down view of one episode (GIF or MP4)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--method", default="socialnav_map")
    p.add_argument("--episode", type=int, default=0, help="episode index (as in snmap evaluate)")
    p.add_argument("--out", default="runs/episode.gif", help="FILE.gif or FILE.mp4")
    p.add_argument("--fps", type=int, default=8)
    p.add_argument("--every", type=int, default=1, help="draw every n-th step")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", default="socialnav_map")
    p.add_argument("--scenario", default="apartments")
    p.add_argument("--map", default=None)
    p.add_argument("--map-resolution", type=float, default=0.05)
    p.add_argument("--humans", type=int, default=None)
    p.add_argument("--humans-react", action="store_true")
    p.add_argument("--humans-in-view", action="store_true")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    p.add_argument("--params", action="append", default=[], metavar="DIR|METHOD=DIR",
                   help="trained PPO params for --method ppo / ppo_proximity (default: the shipped ones)")
    p.set_defaults(func=run)
