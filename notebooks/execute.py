"""Run a notebook's code cells in order and store their outputs (printed text and matplotlib
figures) in the notebook, so that it reads on a repository page without being run.

``python notebooks/execute.py notebooks/explore.ipynb`` (no Jupyter needed: the cells run in one
namespace, as the suite's notebook test runs them; each cell's open figures become PNG outputs).
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import pathlib
import sys


def execute(path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.files import write_text

    path = pathlib.Path(path)
    nb = json.loads(path.read_text())
    ns = {"__name__": "__notebook__"}
    count = 0
    for cell in nb["cells"]:
        if cell["cell_type"] != "code":
            continue
        count += 1
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            exec(compile("".join(cell["source"]), f"{path.name}[cell {count}]", "exec"), ns)
        outputs = []
        if buf.getvalue():
            outputs.append({"output_type": "stream", "name": "stdout", "text": buf.getvalue().splitlines(keepends=True)})
        for num in plt.get_fignums():
            png = io.BytesIO()
            plt.figure(num).savefig(png, format="png", dpi=72, bbox_inches="tight")
            outputs.append({"output_type": "display_data", "metadata": {},
                            "data": {"image/png": base64.b64encode(png.getvalue()).decode(), "text/plain": ["<Figure>"]}})
        plt.close("all")
        cell["outputs"], cell["execution_count"] = outputs, count
    write_text(path, json.dumps(nb, indent=1) + "\n")


if __name__ == "__main__":
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
    for p in sys.argv[1:]:
        execute(p)
        print(f"{p}: executed, outputs stored")
