"""The committed reference episodes that hold the numerics versions to the code (tests/data/numerics).

Each folder there is a small run (``run.json``) with its points, computed by the code whose
numerics versions their stamps name (``envs.NUMERICS``, ``sncore.NUMERICS``,
``envs.baselines.NUMERICS``). A test recomputes every point: a point that differs means the code
changed what it computes while the version stood; a point whose stamp is not today's means a
version was raised and the folder not regenerated. After a change meant to alter results:
raise the version of what changed, then, from the project root,
``for f in tests/data/numerics/*/run.json; do snmap evaluate --run $f; done``
and commit the folders (their stale points are recomputed; the others load).
"""

from __future__ import annotations

import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
FOLDERS = sorted(p.parent.name for p in (ROOT / "tests" / "data" / "numerics").glob("*/run.json"))
# the committed points were computed on the developers' CPU; a CI machine's may round the last
# bits of a continuous value otherwise (the tolerance the suite's other checks against committed
# numbers use); an outcome, a step count or a collision that differs is far outside it
RTOL = 1e-5
HINT = ("raise the numerics version of what changed (envs.NUMERICS, sncore.NUMERICS, envs.baselines.NUMERICS), "
        "then regenerate: for f in tests/data/numerics/*/run.json; do snmap evaluate --run $f; done")


def check(name: str, monkeypatch):
    """Recompute every point of the folder ``name``: each must be current (today's stamp, equal)."""
    from experiments.verify import verify_folder

    monkeypatch.chdir(ROOT)  # the runs name their files (a floor plan, a replay) from the project root
    rows = verify_folder(ROOT / "tests" / "data" / "numerics" / name, episodes=1000, rtol=RTOL)
    assert rows, name
    bad = [f"{r['point']}: {r['status']} ({r['detail']})" for r in rows if r["status"] != "current"]
    assert not bad, "\n".join(bad) + "\n" + HINT
