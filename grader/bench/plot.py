"""bench.png: time per submission against the worst score error, one colour per axis, the Pareto front."""

from __future__ import annotations

from pathlib import Path


def plot(data: dict, path: Path) -> None:
    """Time per submission against the worst score error (vs GT-mesh), one colour per axis, the Pareto front."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = data["points"]
    fig, ax = plt.subplots(figsize=(9, 5.5), dpi=110)
    colours = {"default": "black", "size": "tab:blue", "samples": "tab:orange", "tessellation": "tab:green",
               "precision": "tab:purple", "comparator": "tab:red"}
    for axis, colour in colours.items():
        pts = [r for r in rows if r["axis"] == axis]
        if pts:
            ax.scatter([r["per_submission_ms"] for r in pts], [r["error"]["max_error"] for r in pts], s=60 if
                       axis == "default" else 36, c=colour, label=axis, zorder=3, marker="*" if axis == "default"
                       else "o")
    labels = {"samples": "{} spp", "tessellation": "mesh {}", "default": "defaults"}
    for r in rows:
        ax.annotate(labels.get(r["axis"], "{}").format(r["value"]), (r["per_submission_ms"], r["error"]["max_error"]),
                    textcoords="offset points", xytext=(4, 4), fontsize=7)
    front = sorted((r for r in rows if r["pareto"]), key=lambda r: r["per_submission_ms"])
    if front:
        xs, ys = [front[0]["per_submission_ms"]], [front[0]["error"]["max_error"]]
        for r in front[1:]:
            xs += [r["per_submission_ms"], r["per_submission_ms"]]
            ys += [ys[-1], r["error"]["max_error"]]
        ax.plot(xs, ys, "k--", lw=1, label="Pareto front", zorder=2)
    ax.set_xscale("log")
    ax.set_xlabel("time to grade one submission (ms, median, warm renderer)")
    ax.set_ylabel("worst score error vs GT-mesh (points of 100)")
    ax.set_title(f"Accuracy vs time ({data['mode']} run, {data['submissions']} submissions, "
                 f"{data['scene_gradings']} scene gradings)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
