"""HTML reports with PNG plots: what a person would rather look at than read."""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _frame_grid(examples: dict[str, dict[str, np.ndarray]], path: Path) -> None:
    """Rows of (current, real next, generated next) per model: the paper's Figure 6."""
    plt = pyplot()
    names = list(examples)
    n = min(len(v["current"]) for v in examples.values()) if examples else 0
    if not n:
        return
    fig, axes = plt.subplots(len(names), 3 * n, figsize=(1.1 * 3 * n, 1.3 * len(names)), squeeze=False)
    for r, name in enumerate(names):
        for i in range(n):
            for j, key in enumerate(("current", "real", "generated")):
                ax = axes[r, 3 * i + j]
                ax.imshow(examples[name][key][i])
                ax.set_xticks([])
                ax.set_yticks([])
                if r == 0:
                    ax.set_title({"current": "s_t", "real": "s_t+1", "generated": "ŝ_t+1"}[key], fontsize=7)
        axes[r, 0].set_ylabel(name, fontsize=7, rotation=0, ha="right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _study_plots(rows: list[dict], out: Path, references: dict) -> list[str]:
    plt = pyplot()
    files = []
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
    for kind in sorted({r["model"] for r in rows}):
        mine = sorted((r for r in rows if r["model"] == kind), key=lambda r: r["size"])
        sizes = [r["size"] for r in mine]
        mean = np.array([r["homography"]["error_mean"] or np.nan for r in mine], float)
        std = np.array([r["homography"]["error_std"] or 0 for r in mine], float)
        axes[0].plot(sizes, mean, "o-", label=kind)
        axes[0].fill_between(sizes, mean - std, mean + std, alpha=0.2)
        axes[1].plot(sizes, [r["psnr"] for r in mine], "o-", label=kind)
        axes[2].plot(sizes, [r["state_rmse"] for r in mine], "o-", label=kind)
    for (name, ref), style in zip(references.items(), (":", "--")):
        if ref.get("error_mean") is not None:
            axes[0].axhline(ref["error_mean"], color="grey", linestyle=style, label=name.replace("_", " "))
    for ax, title in zip(axes, ("homography error (mean ± std)", "PSNR of ŝ_t+1 (dB)", "state RMSE")):
        ax.set_xlabel("training samples")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "study.png", dpi=110)
    plt.close(fig)
    files.append("study.png")
    return files


def _drift_plot(models: dict[str, dict], out: Path) -> list[str]:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, figures in models.items():
        drift = figures.get("drift") or []
        if drift:
            ax.plot([d["horizon"] for d in drift], [d["psnr"] for d in drift], "o-", label=Path(name).name)
    ax.set_xlabel("rollout horizon (steps)")
    ax.set_ylabel("PSNR against the log (dB)")
    ax.set_title("multi-step drift")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "drift.png", dpi=110)
    plt.close(fig)
    return ["drift.png"]


def html_table(rows: list[dict], keys: list[str]) -> str:
    head = "".join(f"<th>{html.escape(k)}</th>" for k in keys)
    body = "".join("<tr>" + "".join(f"<td>{_cell(r.get(k))}</td>" for k in keys) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _cell(value: object) -> str:
    return f"{value:.4g}" if isinstance(value, float) else html.escape(str(value))


def html_page(title: str, body: str, images: list[str], metrics: dict) -> str:
    """One self-contained report page: a title, the body (text and tables), the PNGs, the raw metrics."""
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:1200px}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}}img{{max-width:100%;margin:1em 0}}</style></head>
<body><h1>{html.escape(title)}</h1>
{body}
{''.join(f'<img src="{name}" alt="{name}">' for name in images)}
<details><summary>metrics.json</summary><pre>{html.escape(json.dumps(metrics, indent=2)[:20000])}</pre></details>
</body></html>"""


def write_report(out: Path, title: str, metrics: dict, examples: dict[str, dict[str, np.ndarray]]) -> Path:
    """``report.html`` beside its PNGs in ``out``."""
    out = Path(out)
    images = []
    keys = ["model", "homography_error", "psnr", "ssim", "state_rmse", "action_zeroed_homography_error",
            "action_zeroed_psnr", "action_zeroed_state_rmse"]
    if "rows" in metrics:
        images += _study_plots(metrics["rows"], out, metrics.get("references", {}))
        rows = [{**r, "scored": r["homography"]["scored"], "generated_failed": r["homography"]["generated_failed"],
                 "real_unscorable": r["homography"]["real_unscorable"],
                 "error_std": r["homography"]["error_std"]} for r in metrics["rows"]]
        table = html_table(rows, ["size", "samples", *keys, "error_std", "scored", "generated_failed",
                                  "real_unscorable"])
        images += _drift_plot({f"{r['model']} {r['size']}": r for r in metrics["rows"]}, out)
    else:
        rows = [{"path": k, **v, "error_std": v["homography"]["error_std"], "scored": v["homography"]["scored"],
                 "generated_failed": v["homography"]["generated_failed"],
                 "real_unscorable": v["homography"]["real_unscorable"]} for k, v in metrics["models"].items()]
        table = html_table(rows, ["path", *keys, "error_std", "scored", "generated_failed", "real_unscorable"])
        images += _drift_plot(metrics["models"], out)
    _frame_grid(examples, out / "frames.png")
    if (out / "frames.png").exists():
        images.append("frames.png")
    intro = ("<p>Homography error E: 0 means the model moves the image exactly as the world did, 1 unrelated "
             "(the paper reports 0.76 at 2K, 0.59 at 5K, under 0.2 from 8K). Pairs whose real transition has too "
             "few inliers are <i>unscorable</i> (left out); generated frames whose homography fails score 1.</p>")
    refs = {k: v for k, v in metrics.get("references", {}).items() if v.get("error_mean") is not None}
    if refs:
        intro += ("<p>On the same pairs: " + "; ".join(
            f"{html.escape(k.replace('_', ' '))} {v['error_mean']:.3f} ± {v['error_std']:.3f}" for k, v in refs.items())
            + " (predicting s_t+1 = s_t, and warping s_t by the logged pair's own optical flow).</p>")
    page = html_page(title, intro + table, images, metrics)
    (out / "report.html").write_text(page)
    return out / "report.html"
