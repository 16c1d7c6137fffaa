"""The term decomposition's cost now against a git revision's, in one process (docs/bench.md, "Lighting terms").

    .venv/bin/python scripts/terms_cost.py [REV] [SCENE ...]     (REV: default 7e177c6, before issue 16b)

Loads grader/grading/terms.py as it is at REV (`git show`) beside the current one and runs both `measure()`s
three times, alternating, keeping each number's best (CPU time of this process); then the fit of a wrong image
(the reference with its last reference term at half its share) by both, best of 5. The shader is the current
one for both (its term kinds 0-4 are REV's).
"""

from __future__ import annotations

import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from grader.core.resources import data_dir
from grader.engine.render import Frame, Renderer
from grader.grading import terms as new
from grader.spec.scene import resolve_scene

ROOT = Path(__file__).resolve().parent.parent


def load_old(rev: str):
    text = subprocess.run(["git", "show", f"{rev}:grader/grading/terms.py"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / "terms_before.py"
    path.write_text(text, encoding="utf-8")
    spec = importlib.util.spec_from_file_location("terms_before", path)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def wrong_image(images, ref: Frame) -> Frame:
    shares = np.array([1.0 if t.kind in new.REFERENCE_KINDS else 0.0 for t in images.terms], np.float32)
    shares[max(k for k, t in enumerate(images.terms) if t.kind in new.REFERENCE_KINDS)] = 0.5
    rgb = np.clip(np.tensordot(shares, images.stack, axes=1), 0.0, 1.0)
    return Frame(np.concatenate([rgb, np.ones((*rgb.shape[:2], 1), np.float32)], axis=2), ref.coverage)


def best_ms(module, student: Frame, ref: Frame, images, n: int = 5) -> float:
    times = []
    for _ in range(n):
        t = time.process_time()
        module.explain(student, ref, images, threshold=0.02)
        times.append(time.process_time() - t)
    return 1000 * min(times)


def main(rev: str, names: list[str]) -> None:
    old = load_old(rev)
    best: dict[tuple[str, str], dict] = {}
    for _ in range(3):
        for module, tag in ((old, "before"), (new, "now")):
            for row in module.measure(names, repeats=5):
                prev = best.get((tag, row["scene"]))
                best[(tag, row["scene"])] = row if prev is None else \
                    {k: min(v, row[k]) if isinstance(v, float) else v for k, v in prev.items()}
    renderer = Renderer()
    wrong: dict[str, tuple[float, float]] = {}
    try:
        for name in names:
            scene = resolve_scene(name)
            if not new.scene_terms(scene):
                continue
            ref = renderer.render_reference(scene)
            size = (scene.image.width, scene.image.height)
            images_old = old.render_terms(renderer, scene, scene.default_model, size)
            images_new = new.render_terms(renderer, scene, scene.default_model, size)
            student = wrong_image(images_new, ref)
            wrong[name] = (best_ms(old, student, ref, images_old), best_ms(new, student, ref, images_new))
    finally:
        renderer.release()
    print("| scene | model | terms | term renders ms (once per worker) | fit ms (per grade) | fit ms, a wrong image |")
    print("|---|---|---:|---:|---:|---:|")
    for name in names:
        o, w = best.get(("before", name)), best.get(("now", name))
        if o is None or w is None:
            continue
        print(f"| {name} | {o['model']} | {o['terms']} -> {w['terms']} | {1000 * o['term_renders_s']:.0f} -> "
              f"{1000 * w['term_renders_s']:.0f} | {1000 * o['fit_s']:.0f} -> {1000 * w['fit_s']:.0f} | "
              f"{wrong[name][0]:.0f} -> {wrong[name][1]:.0f} |")
    shown = [n for n in names if ("now", n) in best]

    def median(tag: str, key: str) -> float:
        return 1000 * statistics.median(best[(tag, n)][key] for n in shown)

    ratio = statistics.median(best[("now", n)]["fit_s"] / best[("before", n)]["fit_s"] for n in shown)
    wrong_ratio = statistics.median(wrong[n][1] / wrong[n][0] for n in shown)
    wrong_before, wrong_now = (statistics.median(w[i] for w in wrong.values()) for i in (0, 1))
    print(f"\nmedian over {len(shown)} scenes, before -> now: fit {median('before', 'fit_s'):.0f} -> "
          f"{median('now', 'fit_s'):.0f} ms (ratio {ratio:.2f}); a wrong image's fit "
          f"{wrong_before:.0f} -> {wrong_now:.0f} ms (ratio {wrong_ratio:.2f}); term renders "
          f"{median('before', 'term_renders_s'):.0f} -> "
          f"{median('now', 'term_renders_s'):.0f} ms")


if __name__ == "__main__":
    args = sys.argv[1:]
    revision = args.pop(0) if args and not (ROOT / "grader" / "data" / "scenes" / f"{args[0]}.toml").exists() \
        else "7e177c6"
    main(revision, args or sorted(p.stem for p in data_dir("scenes").glob("*.toml")))
