"""The report folder: :func:`reproduce` runs the plan, analyses it and writes ``report.md``,
``report.html``, ``results.json`` and ``figures/``; :func:`rerender` writes the text again
from ``results.json``. Every file is written atomically."""

from __future__ import annotations

import json
import os

from cheetah3_gym.app.reproduce.analysis import analyse
from cheetah3_gym.app.reproduce.figures import write_figures
from cheetah3_gym.app.reproduce.html_page import to_html
from cheetah3_gym.app.reproduce.plan import run_all
from cheetah3_gym.app.reproduce.report import markdown
from cheetah3_gym.app.reproduce.settings import Settings
from cheetah3_gym.files import jsonable, write_atomic


def reproduce(out_dir: str, settings: Settings, workers: int = 1, progress: bool = True) -> dict:
    """Run everything and write the report into ``out_dir``; returns the analysis."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise RuntimeError(
            "cheetah3 reproduce draws its figures with matplotlib: pip install matplotlib"
        ) from None
    os.makedirs(out_dir, exist_ok=True)
    results = run_all(settings, workers=workers, progress=progress)
    a = analyse(settings, results)
    a["figures"] = write_figures(a, results, os.path.join(out_dir, "figures"))
    md = markdown(a)
    write_atomic(os.path.join(out_dir, "report.md"), md)
    write_atomic(os.path.join(out_dir, "report.html"), to_html(md))
    write_atomic(os.path.join(out_dir, "results.json"), json.dumps(jsonable(a), indent=1))
    return a


def rerender(out_dir: str) -> dict:
    """Write ``report.md`` and ``report.html`` again from ``out_dir/results.json`` (the
    figures stay as they are): for a change of the report's text without re-running."""
    path = os.path.join(out_dir, "results.json")
    if not os.path.exists(path):
        raise RuntimeError(f"{path}: no results to render (run cheetah3 reproduce --out {out_dir} first)")
    with open(path, encoding="utf-8") as fh:
        a = json.load(fh)
    md = markdown(a)
    write_atomic(os.path.join(out_dir, "report.md"), md)
    write_atomic(os.path.join(out_dir, "report.html"), to_html(md))
    return a
