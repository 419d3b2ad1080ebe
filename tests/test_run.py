"""The run layer: run values, exact settings, points that cannot go stale, the layering of the code."""

import ast
import json
import pathlib
import sys
import textwrap

import numpy as np
import pytest

from experiments import run as runlayer
from experiments.flags import method_specs
from experiments.methods import resolve
from experiments.points import hyper_json
from experiments.run import EnvSpec, MethodSpec, Run, evaluate_run
from sncore.config import Hyper

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_a_setting_reaches_the_method_even_when_it_equals_the_global_default():
    """``--set alpha=0.5`` on the released method (its own alpha 0.3; 0.5 is Hyper's default) runs
    alpha 0.5, and ``w_base=0.1`` on the pre-departures method (its own 1.0; 0.1 the default) runs
    0.1: in the resolved settings, in the policy's parameters and in the points' names."""
    assert Hyper().alpha == 0.5 and Hyper().w_base == 0.1
    env = EnvSpec().build()
    specs = method_specs(["socialnav_map/released", "socialnav_map/pre_departures", "astar"],
                         ["alpha=0.5", "w_base=0.1"])
    assert [s.settings_dict for s in specs] == [{"alpha": 0.5, "w_base": 0.1}] * 2 + [{}]
    rel, pre, astar = (s.resolve() for s in specs)
    for m in (rel, pre):
        hyper = m.resolved(env)["hyper"]
        assert (hyper["alpha"], hyper["w_base"]) == (0.5, 0.1), m.name
        pol = m.build(env)
        assert (float(pol.params.hyper.alpha), float(pol.params.hyper.w_base)) == (0.5, np.float32(0.1)), m.name
    # the method's own values where the user names nothing, and a point of its own for the setting
    assert resolve("socialnav_map/released").resolved(env)["hyper"]["alpha"] == 0.3
    assert resolve("socialnav_map/pre_departures").resolved(env)["hyper"]["w_base"] == 1.0
    assert rel.digest(env) != resolve("socialnav_map/released").digest(env)
    assert astar.settings == {} and astar.digest(env) == ""
    # the same settings spelled in a run file reach it alike
    again = Run.from_json(json.loads(json.dumps(Run(methods=specs).to_json())))
    assert again.methods == specs


def test_a_setting_that_the_variants_own_switch_sets_is_refused_by_name():
    for value in ("true", "false"):
        with pytest.raises(ValueError, match=r"^fusion: socialnav_map/no_fusion sets it itself \(fusion=False\)"):
            method_specs(["socialnav_map/no_fusion"], [f"fusion={value}"])
    with pytest.raises(ValueError, match=r"^turn_lock: socialnav_map_plus/turn_lock sets it itself"):
        resolve("socialnav_map_plus/turn_lock", {"turn_lock": False})
    # a setting no listed method takes, an unknown one, one of the wrong kind
    with pytest.raises(ValueError, match=r"^--set alpha: no method in --methods \(astar, orca\) takes it$"):
        method_specs(["astar", "orca"], ["alpha=0.5"])
    with pytest.raises(ValueError, match=r"^--set alhpa: no method .* SocialNav-Map's settings: \["):
        method_specs(["socialnav_map"], ["alhpa=0.5"])
    with pytest.raises(ValueError, match=r"^fusion must be true or false; got 'maybe'$"):
        method_specs(["socialnav_map"], ["fusion=maybe"])
    with pytest.raises(ValueError, match=r"^alpha: astar takes no settings"):
        resolve("astar", {"alpha": 0.5})


def test_run_values_are_validated_by_name_and_round_trip_through_json():
    r = Run(env=EnvSpec(preset="falcon", humans_model="orca", observe="noisy", env=("humans.speed_lo=0.7",)),
            methods=("astar", MethodSpec("socialnav_map", {"r_human": 0.3}, label="snm-0.3")), episodes=12,
            seeds=(4, 5), batch=8, out="runs/x", paired_with="astar")
    assert Run.from_json(json.loads(json.dumps(r.to_json()))) == r
    assert r.labels == ["astar", "snm-0.3"]
    for kw, msg in [({"episodes": 0}, r"^--episodes must be in \[1, 1000000\]; got 0$"),
                    ({"batch": 5000}, r"^--batch must be in \[1, 4096\]; got 5000$"),
                    ({"pool": "gpu"}, r"^--pool must be serial or lockstep; got 'gpu'$"),
                    ({"methods": ()}, r"^--methods must name at least one method$"),
                    ({"methods": ("astar", "astar")}, r"^--methods: 'astar' is listed twice"),
                    ({"paired_with": "orca"}, r"^--paired-with must be one of --methods \['astar'\]; got 'orca'$"),
                    ({"seeds": ()}, r"^--seeds must be in \[1, 100\]; got 0$")]:
        with pytest.raises(ValueError, match=msg):
            Run(**kw)
    for kw, msg in [({"preset": "habitat"}, r"^--preset must be one of \["), ({"humans": 17}, r"^--humans must be in"),
                    ({"observe": "xray"}, r"^--observe must be one of"), ({"env": ("nothing",)}, r"^--env expects FIELD=VALUE; got 'nothing'$")]:
        with pytest.raises(ValueError, match=msg):
            EnvSpec(**kw)
    with pytest.raises(ValueError, match=r"^run file: unknown field 'episode'; allowed: \["):
        Run.from_json({"episode": 3})
    with pytest.raises(ValueError, match=r"^run file: unknown method field 'setting'"):
        Run.from_json({"methods": [{"name": "astar", "setting": {}}]})


def _fake_pool(monkeypatch, calls):
    """Episodes without the simulator: each episode's every metric is the method's first action
    on an empty observation (so the numbers say which code ran); the layer around it is real."""
    from envs.metrics import SOCIAL
    from experiments.stats import EXTRA, METRICS

    def fake(env, policy, keys, slots=64, record=False, on_progress=None, pool=None):
        own = getattr(policy.act, "__module__", "").startswith("mypol")  # (the others read a real observation)
        a = float(policy.act(policy.params, None, {}, None)[1]) if own else 0.0
        calls.append(a)
        n = len(keys)
        return {"metrics": {k: np.full(n, a, np.float32) for k in METRICS + EXTRA + SOCIAL}, "ok": np.ones(n, bool),
                "redraws": np.zeros(n, np.int32)}

    monkeypatch.setattr(runlayer, "run_episodes", fake)


def _write_method(folder: pathlib.Path, action: int):
    pkg = folder / "mypol"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "policy.py").write_text(textwrap.dedent(f"""
        import jax.numpy as jnp
        from envs.policy import Policy

        def make(env, **settings):
            return Policy(lambda p, o, s: jnp.int32(0), lambda p, st, o, s: (st, jnp.int32({action})), None)
    """))


def _forget(pkg: str):  # what a new process would see: the package imported afresh
    from experiments import methods

    for k in [k for k in sys.modules if k == pkg or k.startswith(pkg + ".")]:
        del sys.modules[k]
    methods._IMPORTED.pop(pkg, None)


def test_a_point_computed_by_other_code_is_recomputed_never_loaded(tmp_path, monkeypatch, capsys):
    """Two runs into one folder: the second loads the first's points only while the code that
    computed them is today's. An own method's code is its package's source (editing it between
    the runs recomputes its point); a registered method's is its numerics version."""
    import envs.baselines
    import sncore

    calls = []
    _fake_pool(monkeypatch, calls)
    monkeypatch.syspath_prepend(str(tmp_path))
    _write_method(tmp_path, action=2)
    out = tmp_path / "run"
    r = Run(methods=("mypol.policy:make", "astar", "socialnav_map"), episodes=3, out=str(out))
    first = evaluate_run(r, progress="none")
    assert calls and first.per["mypol.policy:make"]["SR"].tolist() == [2.0] * 3
    n = len(calls)
    capsys.readouterr()
    again = evaluate_run(r, progress="none")
    assert len(calls) == n and capsys.readouterr().out.count("loaded from") == 3  # the same code: loaded
    assert again.doc["methods"] == first.doc["methods"]
    # the method's code changes between the runs: its point is recomputed, the others load
    _write_method(tmp_path, action=3)
    _forget("mypol")
    third = evaluate_run(r, progress="none")
    cap = capsys.readouterr()
    assert len(calls) == n + 1 and third.per["mypol.policy:make"]["SR"].tolist() == [3.0] * 3
    assert "mypol.policy_make-seed0-" in cap.err and "was computed by other code (mypol src:" in cap.err
    assert cap.out.count("loaded from") == 2
    # a code change the process has not loaded is refused, not stamped with the new source
    _write_method(tmp_path, action=1)
    with pytest.raises(ValueError, match=r"the source of 'mypol' changed since this process imported it"):
        evaluate_run(r, progress="none")
    _forget("mypol")
    # a registered method's numerics version, and the simulator's, decide for it
    monkeypatch.setitem(envs.baselines.NUMERICS, "astar", envs.baselines.NUMERICS["astar"] + 1)
    evaluate_run(r, progress="none")
    cap = capsys.readouterr()
    assert "astar-seed0-" in cap.err and "(envs.baselines.astar 1 -> 2)" in cap.err
    assert cap.out.count("loaded from") == 1  # socialnav_map's (mypol's source is the last one written)
    monkeypatch.setattr(sncore, "NUMERICS", sncore.NUMERICS + 1)
    evaluate_run(r, progress="none")
    assert "(sncore 1 -> 2)" in capsys.readouterr().err
    monkeypatch.setattr(envs, "NUMERICS", envs.NUMERICS + 1)
    evaluate_run(r, progress="none")
    assert capsys.readouterr().out.count("loaded from") == 0  # every method runs in the simulator
    # results.json records the code and every method's resolved settings
    doc = json.loads((out / "results.json").read_text())
    assert doc["code"]["numerics"]["envs.baselines.astar"] == 2 and doc["code"]["numerics"]["sncore"] == 2
    assert doc["code"]["numerics"]["mypol"].startswith("src:") and doc["code"]["backend"] == "cpu"
    assert {"snmap", "commit", "uncommitted_changes", "source_digest", "jax", "jaxlib"} <= set(doc["code"])
    assert doc["settings"]["socialnav_map"]["hyper"] == hyper_json(Hyper())
    assert Run.read(out / "run.json") == r


def test_a_point_without_a_code_stamp_is_recomputed(tmp_path, monkeypatch, capsys):
    from experiments.points import read_point

    calls = []
    _fake_pool(monkeypatch, calls)
    r = Run(methods=("astar",), episodes=2, out=str(tmp_path))
    evaluate_run(r, progress="none")
    (point,) = (tmp_path / "points").glob("astar-seed0-*.npz")
    z = {k: v for k, v in np.load(point).items() if not k.startswith("c_")}  # as points were before stamps
    np.savez(point, **z)
    capsys.readouterr()
    evaluate_run(r, progress="none")
    assert len(calls) == 2 and "no code stamp" in capsys.readouterr().err
    out, stamp, record = read_point(point)
    assert stamp["envs.baselines.astar"] == 1 and record["method"] == {"name": "astar"} and record["seed"] == 0
    # another backend's compiler is other code too
    z = dict(np.load(point))
    z["c_code"] = np.str_(json.dumps({**stamp, "backend": "gpu"}))
    np.savez(point, **z)
    evaluate_run(r, progress="none")
    assert len(calls) == 3 and "(backend gpu -> cpu)" in capsys.readouterr().err


def _imports(path: pathlib.Path) -> set:
    """Every project module a file imports, at the top or inside a function."""
    mods = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            mods |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            mods.add(node.module)
            mods |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in mods if m.split(".")[0] in ("sncore", "envs", "experiments")}


def test_no_command_imports_another_and_no_import_runs_back_up_a_layer():
    cmd = {p.stem for p in (ROOT / "experiments").glob("*.py") if "def add_parser(" in p.read_text()}
    assert {"evaluate", "ablation", "departures", "sweep", "compare", "verify"} <= cmd
    for p in (ROOT / "experiments").glob("*.py"):
        others = {m for m in _imports(p) if m.startswith("experiments.") and m.split(".")[1] in cmd - {p.stem}}
        if p.stem != "cli":  # the program, which lists the commands
            assert not others, (p.name, others)
    for p in (ROOT / "sncore").rglob("*.py"):  # the method imports nothing above it
        assert not {m for m in _imports(p) if not m.startswith("sncore")}, p
    shared = {"sncore", "sncore.actions", "sncore.eikonal", "sncore.fields", "sncore.camera"}
    for p in (ROOT / "envs").rglob("*.py"):
        mods = _imports(p)
        assert not {m for m in mods if m.startswith("experiments")}, p
        if "baselines" not in p.parts:  # the simulator takes no baseline's code
            assert not {m for m in mods if m.startswith("envs.baselines")}, p
            sn = {m.rsplit(".", 1)[0] if m.count(".") > 1 else m for m in mods if m.startswith("sncore")}
            assert sn <= shared, (p, sn - shared)
