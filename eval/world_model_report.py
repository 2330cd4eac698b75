"""The world-model pages: one evaluation (``eval homography --world-model``) or the RQ3 study (``--study``).

Each opens with what the figures say: which model predicts the next frame better and by how much
(a difference counts only beyond two standard errors of the pair-to-pair spread), where the two
references sit, and where the paper's homography errors (Figure 5) are.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from eval.report import PAIRED, Column, LineChart, Report, Series, Table, pyplot, save_figure

PAPER_ERROR = {2000: "0.76", 5000: "0.59", 8000: "< 0.2", 10000: "< 0.2"}
"""The paper's mean homography error of its GAN by training-set size (§5, Figure 5)."""

COLUMNS = [
    Column("homography_error", "homography error E", spread="error_std", digits=3,
           tip="0: the model moves the image exactly as the world did; 1: unrelated (SIFT homography, paper eq. 9)"),
    Column("psnr", "PSNR of ŝ_t+1", "dB", digits=1, tip="peak signal-to-noise ratio against the real next frame"),
    Column("ssim", "SSIM", digits=3, tip="structural similarity with the real next frame (1 = identical)"),
    Column("state_rmse", "state RMSE", digits=3, tip="error of the predicted next state vector"),
    Column("action_zeroed_homography_error", "E, action zeroed", digits=3,
           tip="the same with every action input zeroed: higher means the model uses the action"),
    Column("scored", "pairs scored", kind="count", tip="pairs whose real transition has enough SIFT inliers"),
    Column("generated_failed", "generated failed", kind="count",
           tip="generated frames whose homography fails: each scores E = 1"),
    Column("real_unscorable", "unscorable", kind="count",
           tip="pairs whose real transition has too few inliers to score (left out)"),
]


def _flat(name: str, figures: dict) -> dict:
    h = figures["homography"]
    return {"model": name, **figures, "error_std": h["error_std"], "scored": h["scored"],
            "generated_failed": h["generated_failed"], "real_unscorable": h["real_unscorable"]}


def _standard_error(row: dict) -> float:
    return (row.get("error_std") or 0.0) / math.sqrt(max(1, row.get("scored") or 1))


def compare(a: dict, b: dict) -> str:
    """``GAN 0.16 vs MSE 0.21: GAN better by 0.05`` or ``alike``: beyond two standard errors or not."""
    diff = a["homography_error"] - b["homography_error"]
    noise = 2 * math.hypot(_standard_error(a), _standard_error(b))
    if abs(diff) <= noise:
        return "alike"
    better = a if diff < 0 else b
    return f"{better['model'].upper()} better by {abs(diff):.3f}"


def conclusion(rows: list[dict], references: dict) -> str:
    """One sentence from the figures: the models against each other, the references and the paper."""
    said = []
    sizes = sorted({r["size"] for r in rows}) if rows and "size" in rows[0] else []
    if sizes and {"gan", "mse"} <= {r["model"] for r in rows}:
        verdicts = {}
        for size in sizes:
            by = {r["model"]: r for r in rows if r["size"] == size}
            if {"gan", "mse"} <= set(by):
                verdicts[size] = compare(by["gan"], by["mse"])
        alike = [f"{s:,}" for s, v in verdicts.items() if v == "alike"]
        if len(alike) == len(verdicts):
            said.append("GAN ≈ MSE at every training size (their homography errors differ by less than two "
                        "standard errors)")
        else:
            said.append("; ".join(f"at {s:,} samples {v}" for s, v in verdicts.items()))
    best = min(rows, key=lambda r: r["homography_error"] if r["homography_error"] is not None else np.inf)
    label = best["model"].upper() + (f" at {best['size']:,}" if "size" in best else "")
    said.append(f"the best is {label} with E = {best['homography_error']:.3f}")
    refs = {k: v["error_mean"] for k, v in references.items() if v.get("error_mean") is not None}
    if "no_motion" in refs:
        beat = sum(r["homography_error"] < refs["no_motion"] for r in rows)
        said.append(f"{beat} of {len(rows)} beat predicting no motion ({refs['no_motion']:.3f})")
    if "optical_flow_warp" in refs:
        said.append(f"the logged pair's own optical-flow warp reaches {refs['optical_flow_warp']:.3f}")
    if sizes:
        said.append("the paper reports 0.76 at 2K, 0.59 at 5K and under 0.2 from 8K")
    text = "; ".join(said)
    return text[0].upper() + text[1:] + "."


def _line(rows: list[dict], key: str, std: str | None = None) -> tuple[list, list, list | None]:
    rows = sorted(rows, key=lambda r: r["size"])
    return ([r["size"] for r in rows], [r[key] for r in rows], [r[std] or 0.0 for r in rows] if std else None)


def _study_charts(rows: list[dict], references: dict) -> list[LineChart]:
    models = sorted({r["model"] for r in rows})
    colours = {m: PAIRED[0][i % 2] if len(models) <= 2 else None for i, m in enumerate(models)}
    charts = []
    for key, std, title, ylabel in (("homography_error", "error_std", "Homography error by training size", "E"),
                                    ("psnr", None, "PSNR of the predicted next frame", "dB"),
                                    ("state_rmse", None, "Next-state error", "RMSE")):
        chart = LineChart(title, "training samples", ylabel, integer_x=True,
                          y_range=(0.0, 1.0) if key == "homography_error" else (None, None))
        for m in models:
            x, y, s = _line([r for r in rows if r["model"] == m], key, std)
            chart.series.append(Series(m.upper(), x, y, s, colours[m], dashed=m == "mse"))
        if key == "homography_error":
            chart.references = [(v["error_mean"], k.replace("_", " ")) for k, v in references.items()
                                if v.get("error_mean") is not None]
            chart.sentence = "Mean ± std over the scored pairs; lower is better."
        charts.append(chart)
    return charts


def _drift_chart(named: dict[str, dict]) -> LineChart | None:
    chart = LineChart("Multi-step drift", "rollout horizon (steps)", "PSNR against the log (dB)", integer_x=True,
                      sentence="Open-loop rollouts on the logged actions: how fast the prediction falls away.")
    for k, (name, figures) in enumerate(named.items()):
        drift = figures.get("drift") or []
        if drift:
            size_index, kind = divmod(k, 2)
            colour = PAIRED[size_index % len(PAIRED)][kind] if len(named) > 1 else None
            chart.series.append(Series(name, [d["horizon"] for d in drift], [d["psnr"] for d in drift],
                                       colour=colour, dashed="mse" in name.lower()))
    return chart if chart.series else None


def frame_strip(examples: dict[str, dict[str, np.ndarray]], out: Path, columns: int = 4) -> str | None:
    """Rows of (current, real next, generated next) per model (the paper's Figure 6), each frame big enough
    to see and captioned with what it is."""
    names = [n for n in examples if len(examples[n].get("current", ()))]
    if not names:
        return None
    n = min(columns, *(len(examples[k]["current"]) for k in names))
    plt = pyplot()
    fig, axes = plt.subplots(len(names), 3 * n, figsize=(1.0 * 3 * n + 0.6, 1.25 * len(names) + 0.3), squeeze=False)
    captions = {"current": "s_t (real)", "real": "s_t+1 (real)", "generated": "ŝ_t+1 (generated)"}
    for r, name in enumerate(names):
        for i in range(n):
            for j, key in enumerate(("current", "real", "generated")):
                ax = axes[r, 3 * i + j]
                ax.imshow(examples[name][key][i], interpolation="nearest")
                ax.set_xticks([])
                ax.set_yticks([])
                ax.set_title(captions[key], fontsize=7, color="#b35806" if key == "generated" else "#222")
                if key == "generated":
                    for spine in ax.spines.values():
                        spine.set_edgecolor("#b35806")
                        spine.set_linewidth(1.5)
        axes[r, 0].set_ylabel(name, fontsize=8)
    return save_figure(fig, out, "frames.png")


def write_report(out: Path, title: str, metrics: dict, examples: dict[str, dict[str, np.ndarray]]) -> Path:
    """``report.html`` (and ``frames.png``) in ``out`` for one evaluation (``models``) or a study (``rows``)."""
    out = Path(out)
    references = metrics.get("references", {})
    study = "rows" in metrics
    if study:
        rows = [{**_flat(r["model"], r), "size": r["size"], "samples": r["samples"],
                 "paper": PAPER_ERROR.get(r["size"]) if r["model"] == "gan" else None,
                 "why": {"paper": "the paper gives no figure for this model or size"}} for r in metrics["rows"]]
        rows.sort(key=lambda r: (r["size"], r["model"]))
        columns = [Column("size", "training size", kind="count"), Column("model", "model", kind="text"),
                   *COLUMNS, Column("paper", "paper's E (GAN)", kind="text", tip="§5, Figure 5")]
        named = {f"{r['model'].upper()} {r['size']:,}": r for r in sorted(metrics["rows"],
                                                                          key=lambda r: (r["size"], r["model"]))}
    else:
        rows = [_flat(Path(k).name, v) for k, v in metrics["models"].items()]
        columns = [Column("model", "world model", kind="text"), *COLUMNS]
        named = {Path(k).name: v for k, v in metrics["models"].items()}
    page = Report(title, conclusion(rows, references))
    page.text("Homography error E: 0 means the model moves the image exactly as the world did, 1 unrelated. Pairs "
              "whose real transition has too few SIFT inliers are <i>unscorable</i> (left out); generated frames "
              "whose homography fails score 1. Hover a column's header for what it means.")
    ref_rows = [{"model": k.replace("_", " "), **v} for k, v in references.items() if v.get("error_mean") is not None]
    page.heading("Figures").table(Table(rows, columns, sentence="One row per model; ± is the pair-to-pair spread.",
                                                     seeds_key="scored"))
    if ref_rows:
        page.table(Table(ref_rows, [Column("model", "reference", kind="text"),
                                    Column("error_mean", "homography error E", spread="error_std", digits=3),
                                    Column("scored", "pairs scored", kind="count")],
                         sentence="On the same pairs: predicting ŝ_t+1 = s_t, and warping s_t by the logged pair's "
                                  "own optical flow (what a warp-based model could reach knowing the motion).",
                         seeds_key="scored"))
    charts = _study_charts(rows, references) if study else []
    drift = _drift_chart(named)
    if charts or drift:
        page.heading("Charts").charts(*charts, *([drift] if drift else []))
    strip = frame_strip(examples, out)
    if strip:
        page.heading("Frames").image(strip, "Each row: a model's predictions. Per example, the real frame s_t, the "
                                            "real next frame, then the generated next frame (orange frame).",
                                     "current, real next and generated next frames per model")
    return page.write(out)

