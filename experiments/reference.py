"""A plain per-episode NumPy + scikit-fmm + scikit-image SocialNav-Map step.

Written the way the original code is structured (one episode, Python objects, skfmm's fast
marching, skimage morphology), as an independent reference for ``sncore.policy`` and as the
baseline the performance work measures against. It implements the same policy as
``sncore.policy`` (including this project's fixes: rotation by the start heading, the
separate dynamic layer, goal snapping, no-path recovery) and the released program's around cost,
clearing rule, collision marks and fusion over the first points, with its own code. Not here (each
tested on hand-built cases instead): the released band footprint and one-step predictions, a window
kept between re-centrings, the velocity predictor; asking for them is refused.
"""

from __future__ import annotations

import math

import numpy as np
import skfmm
from skimage.morphology import dilation, disk

from sncore.actions import FORWARD, LEFT, RIGHT, STOP
from sncore.config import Hyper, PolicyConfig

UNREACHABLE = 1.0e6


class ReferencePolicy:
    def __init__(self, cfg: PolicyConfig, hyper: Hyper | None = None, fmm_order: int = 2):
        self.cfg = cfg
        self.hyper = Hyper() if hyper is None else hyper
        self.order = fmm_order
        h = self.hyper
        if bool(h.band_footprint) or float(h.pred_decay) != -1.0 or bool(h.velocity_predictor) or cfg.recentre_every != 1:
            raise NotImplementedError("the reference implements neither band_footprint, pred_decay, "
                                      "velocity_predictor nor recentre_every > 1")

    # --- frames -------------------------------------------------------------------------
    def to_map(self, xy):
        xy = np.asarray(xy, np.float64)
        d = xy - self.start[:2]
        c, s = math.cos(self.start[2]), math.sin(self.start[2])
        half = self.cfg.map_cells // 2
        mx = c * d[..., 0] + s * d[..., 1]
        my = -s * d[..., 0] + c * d[..., 1]
        return np.stack([mx / self.cfg.resolution_m + half, my / self.cfg.resolution_m + half], -1)

    def reset(self, obs):
        M = self.cfg.map_cells
        self.start = np.asarray(obs["pose"], np.float64)
        self.static_map = np.zeros((M, M), bool)
        self.expire = np.full((M, M), -1, np.int64)
        self.marks = np.zeros((M, M), bool)
        n_h = len(obs["humans_xy"])
        self.history = [[] for _ in range(n_h)]  # per human: list of (t, xy) for valid steps
        self.t = 0
        self.stuck = 0
        self.lost = 0
        self.last = FORWARD

    # --- stages -----------------------------------------------------------------------------
    def project(self, depth, pose):
        c = self.cfg
        f = c.focal_px
        cx, cy = (c.cam_width - 1) / 2, (c.cam_height - 1) / 2
        tau = math.radians(c.cam_tilt_deg)
        v, u = np.mgrid[:c.cam_height, :c.cam_width]
        x, y = (u - cx) / f, (v - cy) / f
        z = np.asarray(depth, np.float64)
        # camera (right, down, forward) -> robot (forward, left, up) at zero tilt, then the pitch
        # down by tau about the left axis (eq. 2's R_x), as matrices
        axes = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        pitch = np.array([[math.cos(tau), 0.0, math.sin(tau)], [0.0, 1.0, 0.0],
                          [-math.sin(tau), 0.0, math.cos(tau)]])
        q = np.stack([x, y, np.ones_like(x)], -1) * z[..., None]
        fwd, left, up = np.moveaxis(q @ (pitch @ axes).T, -1, 0)
        up = up + c.cam_height_m
        ch, sh = math.cos(pose[2]), math.sin(pose[2])
        wx = pose[0] + ch * fwd - sh * left
        wy = pose[1] + sh * fwd + ch * left
        valid = (z >= c.depth_min_m) & (z <= c.depth_max_m)
        cells = np.round(self.to_map(np.stack([wx, wy], -1))).astype(int)
        M = c.map_cells
        inside = valid & (cells[..., 0] >= 0) & (cells[..., 0] < M) & (cells[..., 1] >= 0) & (cells[..., 1] < M)
        obst = np.zeros((M, M), bool)
        floor = np.zeros((M, M), bool)
        ob = inside & (up >= c.z_min_m) & (up <= c.cam_height_m + c.z_max_extra_m)
        fl = inside & (up < c.z_min_m)
        obst[cells[ob][:, 1], cells[ob][:, 0]] = True
        floor[cells[fl][:, 1], cells[fl][:, 0]] = True
        if bool(self.hyper.released_clearing):  # cells hit at all, no obstacle hit in their 3 x 3
            clear = (floor | obst) & ~dilation(obst, np.ones((3, 3), bool)).astype(bool)
        else:  # cells seen as floor only
            clear = floor & ~obst
        self.static_map = (self.static_map | obst) & ~clear

    def predict(self, i, xy, heading):
        c, h = self.cfg, self.hyper
        K, n = c.horizon, c.history
        hist = self.history[i][-n:]
        k = np.arange(1, K + 1)
        orient = xy[None] + (k[:, None] * float(h.d_step)) * np.array([math.cos(heading), math.sin(heading)])
        hist_pred, ok = None, False
        if len(hist) >= 2:
            # time index of the newest entry is n - 1, as in the JAX history buffer
            ts = np.array([t - self.t + (n - 1) for t, _ in hist], np.float64)
            ps = np.array([p for _, p in hist])
            if np.ptp(ts) > 0:
                ax, bx = np.polyfit(ts, ps[:, 0], 1)
                ay, by = np.polyfit(ts, ps[:, 1], 1)
            else:
                ax = ay = 0.0
                bx, by = ps[:, 0].mean(), ps[:, 1].mean()
            tk = (n - 1) + k
            hist_pred = np.stack([ax * tk + bx, ay * tk + by], -1)
            ok = True
        return hist_pred, ok, orient

    def stamp(self, centre_cells, radius_cells):
        M = self.cfg.map_cells
        r0, c0 = int(round(centre_cells[1])), int(round(centre_cells[0]))
        R = self.cfg.max_disk_cells
        until = self.t + int(round(float(self.hyper.t_decay)))
        for dr in range(-R, R + 1):
            for dc in range(-R, R + 1):
                if dr * dr + dc * dc > R * R or math.hypot(dr, dc) > radius_cells:
                    continue
                r, cc = r0 + dr, c0 + dc
                if 0 <= r < M and 0 <= cc < M:
                    self.expire[r, cc] = max(self.expire[r, cc], until)

    def fmm(self, free, source):
        phi = np.ma.MaskedArray(np.where(source, 0.0, 1.0), mask=~free)
        if not (source & free).any():
            return np.full(free.shape, UNREACHABLE)
        d = skfmm.distance(phi, dx=1.0, order=self.order)
        return np.ma.filled(d.astype(np.float64), UNREACHABLE)

    @staticmethod
    def around(free, half: int = 4):
        """The released "around" cost: in the band of traversable cells within a 9 x 9 square of a
        blocked cell, max(d over the band) - d, d the distance (cells) to the nearest blocked cell
        of the square; 0 elsewhere. A loop over the square's offsets."""
        H, W = free.shape
        blocked = np.pad(~free, half)
        d = np.full((H, W), np.inf)
        for dy in range(-half, half + 1):
            for dx in range(-half, half + 1):
                if (dy, dx) != (0, 0):
                    hit = blocked[half + dy:half + dy + H, half + dx:half + dx + W]
                    d = np.where(hit, np.minimum(d, math.hypot(dy, dx)), d)
        band = free & np.isfinite(d)
        return np.where(band, (d[band].max() if band.any() else 0.0) - d, 0.0)

    @staticmethod
    def ring(inner, outer):
        r = int(math.ceil(outer))
        out = []
        for dy in range(-r, r + 1):
            for dx in range(-r, r + 1):
                d = math.hypot(dy, dx)
                if inner <= d <= outer:
                    out.append((dy, dx, d))
        return out

    def stg(self, field, agent):
        H, W = field.shape
        ar, ac = int(round(agent[1])), int(round(agent[0]))
        here = field[min(max(ar, 0), H - 1), min(max(ac, 0), W - 1)]
        best, best_v = None, np.inf
        for dy, dx, d in self.ring(self.cfg.ring_inner_cells, self.cfg.ring_outer_cells):
            r, cc = ar + dy, ac + dx
            if not (0 <= r < H and 0 <= cc < W):
                continue
            v = field[r, cc]
            if here - v > 1.5 * d or v >= 0.5 * UNREACHABLE:
                continue
            if v < best_v:
                best, best_v = (cc, r), v
        ok = here < 0.5 * UNREACHABLE and best is not None
        return (np.array(best, float) if best is not None else None), ok

    # --- one step -------------------------------------------------------------------------------
    def step(self, obs):
        c, h = self.cfg, self.hyper
        res, Wn = c.resolution_m, c.window_cells
        pose = np.asarray(obs["pose"], np.float64)
        self.project(obs["depth"], pose)
        agent = self.to_map(pose[:2])
        heading = pose[2] - self.start[2]
        goal = self.to_map(np.asarray(obs["goal"]))
        if obs["blocked"]:
            self.stuck += 1
            released = bool(h.released_marks)
            width = min(max(self.stuck - 1, 0), 2) if released else min(self.stuck, 4)
            d = np.array([math.cos(heading), math.sin(heading)])
            nrm = np.array([-d[1], d[0]])
            for a in ((0.20, 0.25) if released else (0.20, 0.225, 0.25)):
                for lat in range(-width, width + 1):
                    p = np.round(agent + a / res * d + lat * nrm).astype(int)
                    if 0 <= p[0] < c.map_cells and 0 <= p[1] < c.map_cells:
                        self.marks[p[1], p[0]] = True
        else:
            self.stuck = 0
        xy_all = np.asarray(obs["humans_xy"], np.float64)
        valid = np.asarray(obs["humans_valid"])
        for i in range(len(xy_all)):
            if valid[i]:
                self.history[i].append((self.t, xy_all[i].copy()))
            self.history[i] = [(t, p) for t, p in self.history[i] if t > self.t - c.history]
        # dynamic obstacles
        preds = []
        if bool(h.dynamic_obstacles):
            for i in np.nonzero(valid)[0]:
                xy, th = xy_all[i], float(obs["humans_heading"][i])
                self.stamp(self.to_map(xy), float(h.r_human) / res)
                hist, ok, orient = self.predict(i, xy, th)
                use_h = bool(h.history_prediction) and ok
                use_o = bool(h.orientation_prediction)
                pts = []
                if bool(h.fusion):
                    if use_h and use_o:
                        k = np.arange(1, c.horizon + 1)
                        wh = np.where(k <= float(h.fusion_points), float(h.w_base) * float(h.alpha) ** k, 0.0)
                        pts.append(wh[:, None] * hist + (1 - wh[:, None]) * orient)
                    elif use_h:
                        pts.append(hist)
                    elif use_o:
                        pts.append(orient)
                else:
                    if use_h:
                        pts.append(hist)
                    if use_o:
                        pts.append(orient)
                for p in pts:
                    for q in p:
                        self.stamp(self.to_map(q), float(h.pred_width) / res)
                preds.append(pts)
        # window
        hi = c.map_cells - Wn
        r0 = min(max(int(round(agent[1])) - Wn // 2, 0), hi)
        c0 = min(max(int(round(agent[0])) - Wn // 2, 0), hi)
        sl = (slice(r0, r0 + Wn), slice(c0, c0 + Wn))
        obstacles = self.static_map[sl] | (self.expire[sl] >= self.t) | self.marks[sl]
        a_l = agent - [c0, r0]
        g_l = goal - [c0, r0]
        inside = np.all((g_l >= 0) & (g_l <= Wn - 1))
        if not inside:
            d = g_l - a_l
            if bool(h.intermediate_goal):
                g_l = a_l + d / max(np.linalg.norm(d), 1e-6) * (Wn / 3.0)
            else:  # the window's edge on the way to the goal (bearing kept)
                a = np.clip(a_l, 3.0, Wn - 4.0)
                s = min([((Wn - 4.0 if d[i] > 0 else 3.0) - a[i]) / d[i] for i in range(2) if abs(d[i]) >= 1e-9] + [1.0])
                g_l = a + max(s, 0.0) * d
        g_l = np.clip(g_l, 3.0, Wn - 4.0)
        dil = int(round(float(h.dilation)))
        free = ~dilation(obstacles, disk(dil)).astype(bool) if dil > 0 else ~obstacles
        yy, xx = np.mgrid[:Wn, :Wn]
        free |= (np.abs(yy - round(a_l[1])) <= 1) & (np.abs(xx - round(a_l[0])) <= 1)
        g = np.round(g_l)
        dg = np.hypot(xx - g[0], yy - g[1])
        gd = float(h.goal_dilation)
        dmin = dg[free].min() if free.any() else np.inf
        source = free & (dg <= max(gd, dmin + gd))
        around = float(h.around_cost) * self.around(free) if float(h.around_cost) > 0 else 0.0
        field = self.fmm(free, source) + around
        stg, ok = self.stg(field, a_l)
        if not ok:  # goal cut off: the reachable cells nearest it
            seed = (yy == round(a_l[1])) & (xx == round(a_l[0]))
            reach = self.fmm(free, seed) < 0.5 * UNREACHABLE
            dmin = dg[reach].min() if reach.any() else np.inf
            field = self.fmm(free, reach & (dg <= dmin + gd)) + around
            stg, ok = self.stg(field, a_l)
        dist_goal = float(np.linalg.norm(np.asarray(obs["goal"]) - pose[:2]))
        near = dist_goal <= 2 * c.ring_outer_cells * res
        target = goal - [c0, r0] if near else stg
        good = ok or near
        self.lost = 0 if good else self.lost + 1
        if not good:
            self.marks[:] = False
            action = STOP if self.lost > c.give_up_steps else LEFT
        elif dist_goal <= c.stop_m:
            action = STOP
        else:
            ang = math.atan2(target[1] - a_l[1], target[0] - a_l[0])
            err = (ang - heading + math.pi) % (2 * math.pi) - math.pi
            tol = math.radians(15.0)
            action = FORWARD if abs(err) <= tol else (LEFT if err > 0 else RIGHT)
            if {action, self.last} == {LEFT, RIGHT}:  # no dithering: keep turning the same way
                action = self.last
        self.last = action
        self.t += 1
        return action, {"obstacles": obstacles, "field": field, "stg": stg, "window_origin": (r0, c0)}
