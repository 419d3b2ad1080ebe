"""The catalogue of SocialNav-Map's named variants, and the exact settings each one runs with.

A *full method* (``BASES``) is a set of ``Hyper`` values and ``PolicyConfig`` values on top of the
defaults: the paper's method as snmap runs it (``socialnav_map``), the released program's
(``socialnav_map/released``), SocialNav-Map+ (``socialnav_map_plus``), and the pinned references
of the departures. A *variant* (``VARIANTS``) is a full method with a *switch*: the Table II
ablations (``METHOD/no_...``) and SocialNav-Map+'s additions switched off one at a time.

A user's settings (``--set``) are exact: ``variant_hyper`` gives every named field the value
given, over the full method's own values. A setting of a field the variant's own switch sets is
refused in one line naming the field and the variant (it could only be dropped or overrule the
variant's name).
"""

from __future__ import annotations

from sncore.config import HYPER_FIELDS, Hyper, PolicyConfig
from sncore.fields import parse_value
from sncore.policy import SNMConfig, make_config

__all__ = ["ABLATED", "ABLATIONS", "BASES", "DEPARTURES", "PLUS_ABLATIONS", "PLUS_HYPER", "PRE_DEPARTURES_HYPER",
           "PRE_DEPARTURES_SHAPES", "RELEASED_HYPER", "RELEASED_SHAPES", "VARIANTS", "ablation_of", "check_settings", "config",
           "variant_hyper", "variant_shapes"]


# The released program's values for every departure (docs/design.md, "Departures"); the
# quirks the notes name (expired disks erasing walls, the robot's own path forced free over
# humans, state kept between episodes) are not copied.
RELEASED_HYPER = {"w_base": 0.1, "alpha": 0.3, "fusion_points": 3.0, "pred_decay": 0.0, "band_footprint": True,
                  "around_cost": 1.0, "released_clearing": True, "released_marks": True}
RELEASED_SHAPES = {"window_cells": 480, "recentre_every": 10}
# snmap's values on every departure row before the departures were measured (pinned: the
# departures table pairs each row with these, whatever the defaults become)
PRE_DEPARTURES_HYPER = {"w_base": 1.0, "alpha": 0.5, "fusion_points": 100.0, "pred_decay": -1.0,
                        "band_footprint": False, "around_cost": 0.0, "released_clearing": False,
                        "released_marks": False}
PRE_DEPARTURES_SHAPES = {"window_cells": 192, "recentre_every": 1}
# each departure alone: the released value of one row, everything else as before the departures
DEPARTURES = {
    "window": ({}, RELEASED_SHAPES),  # 480-cell window re-centred every 10 steps (intermediate goal 8 m away)
    "fusion": ({"w_base": 0.1, "alpha": 0.3, "fusion_points": 3.0}, {}),
    "footprint": ({"band_footprint": True}, {}),
    "decay": ({"pred_decay": 0.0}, {}),
    "around": ({"around_cost": 1.0}, {}),
    "clearing": ({"released_clearing": True}, {}),
    "marks": ({"released_marks": True}, {}),
}
# SocialNav-Map+ (a method of this project, not the paper's): the constant-velocity predictor in
# place of the paper's fusion (the velocity predictor with lag decay 0, scale 1, no damping: the
# model the calibrated one has not yet beaten on scenes it was not fitted on) and the next-step
# safety layer (``sncore.safety``), turning as the released code does (no no-dithering lock) and
# with the layer's waits turning toward the planner's target (chosen on development seeds 100-101,
# docs/design.md "Turning"). Each addition is a switch: socialnav_map_plus/no_... (turn_lock puts
# the lock back).
PLUS_HYPER = {"velocity_predictor": True, "v_lag_decay": 0.0, "v_scale": 1.0, "v_damping": 1.0, "safety": True,
              "turn_lock": False, "safe_turn_toward": True}
PLUS_ABLATIONS = {"no_safety": {"safety": False}, "no_velocity": {"velocity_predictor": False},
                  "turn_lock": {"turn_lock": True}, "no_turn_toward": {"safe_turn_toward": False}}
# full methods: (Hyper values, PolicyConfig values)
BASES = {"socialnav_map": ({}, {}), "socialnav_map/released": (RELEASED_HYPER, RELEASED_SHAPES),
         "socialnav_map_plus": (PLUS_HYPER, {}),
         "socialnav_map/pre_departures": (PRE_DEPARTURES_HYPER, PRE_DEPARTURES_SHAPES)}
BASES.update({f"socialnav_map/released_{k}": ({**PRE_DEPARTURES_HYPER, **h}, {**PRE_DEPARTURES_SHAPES, **sh})
              for k, (h, sh) in DEPARTURES.items()})
# Table II's variants, each a switch on top of a full method: METHOD/no_...
ABLATIONS = {"no_intermediate_goal": {"intermediate_goal": False}, "no_history": {"history_prediction": False},
             "no_orientation": {"orientation_prediction": False}, "no_fusion": {"fusion": False},
             "no_dynamic_obstacles": {"dynamic_obstacles": False}}
# name -> (full method, switch)
VARIANTS = {name: (name, {}) for name in BASES}
VARIANTS.update({f"{b}/{a}": (b, sw) for b in ("socialnav_map", "socialnav_map/released") for a, sw in ABLATIONS.items()})
VARIANTS["socialnav_map/velocity"] = ("socialnav_map", {"velocity_predictor": True})
# the no-dithering rule off (the released code's turns): its effect, measured alone
VARIANTS["socialnav_map/no_turn_lock"] = ("socialnav_map", {"turn_lock": False})
# SocialNav-Map+ as first shipped (with the lock, and the layer's waits turning left): the
# reference of the turning measurements
VARIANTS["socialnav_map_plus/locked"] = ("socialnav_map_plus", {"turn_lock": True, "safe_turn_toward": False})
VARIANTS.update({f"socialnav_map_plus/{a}": ("socialnav_map_plus", sw) for a, sw in PLUS_ABLATIONS.items()})


# the full methods whose switches ``snmap ablation`` runs: Table II's rows for the paper's method
# (as snmap runs it and as released), SocialNav-Map+'s additions off one at a time
ABLATED = ("socialnav_map", "socialnav_map/released", "socialnav_map_plus")


def ablation_of(full: str) -> list:
    """A full method of ``ABLATED`` and its variants: the five Table II rows, or SocialNav-Map+'s
    switches (``PLUS_ABLATIONS``)."""
    if full not in ABLATED:
        raise ValueError(f"--method must list full methods from {list(ABLATED)}; got {full!r}")
    rows = PLUS_ABLATIONS if full == "socialnav_map_plus" else ABLATIONS
    return [full] + [f"{full}/{r}" for r in rows]


def _variant(variant: str):
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; allowed: {sorted(VARIANTS)}")
    return VARIANTS[variant]


def variant_shapes(variant: str) -> dict:
    """The PolicyConfig values a variant's full method sets (the released window, say)."""
    return dict(BASES[_variant(variant)[0]][1])


def check_settings(variant: str, settings=None) -> dict:
    """``settings`` ({field: value}, values typed or as text) checked against ``Hyper``'s fields
    and ``variant``'s switch, each value as its field's type: {field: value}. One-line errors:
    an unknown field (with the allowed names), a value of the wrong kind, a field the variant's
    switch sets."""
    _, switch = _variant(variant)
    out = {}
    for k, v in dict(settings or {}).items():
        if k not in HYPER_FIELDS:
            raise ValueError(f"{variant}: unknown setting {k!r}; allowed: {sorted(HYPER_FIELDS)}")
        if k in switch:
            raise ValueError(f"{k}: {variant} sets it itself ({k}={switch[k]}); a setting of it would overrule "
                             f"the variant's name (drop it, or run {_variant(variant)[0]} with it)")
        out[k] = parse_value(k, v, HYPER_FIELDS[k])
    return out


def variant_hyper(variant: str, settings=None) -> Hyper:
    """The variant's Hyper: its full method's values, then ``settings`` (the user's, exact:
    ``check_settings``), then the variant's switch."""
    base, switch = _variant(variant)
    return Hyper(**BASES[base][0]).replace(**check_settings(variant, settings)).replace(**switch)


def config(shapes: PolicyConfig, variant: str = "socialnav_map", settings=None) -> SNMConfig:
    """The policy configuration of ``variant`` with the user's ``settings`` on ``shapes`` (which
    should carry ``variant_shapes(variant)``), range-checked."""
    return make_config(shapes, variant_hyper(variant, settings))
