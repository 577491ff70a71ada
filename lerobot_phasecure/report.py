"""An HTML report of a curation: what was scored, what was kept, and (with ground truth)
how well the ranking found the defective episodes."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

from lerobot_phasecure.diagnostics import curation_diagnostics
from lerobot_phasecure.io import atomic_write_text


def _png(fig) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return f'<img src="data:image/png;base64,{base64.b64encode(buffer.getvalue()).decode()}"/>'


def _table(frame: pd.DataFrame) -> str:
    return frame.to_html(index=False, float_format=lambda v: f"{v:.3f}", border=0, classes="t")


def build_report(scores: pd.DataFrame, settings: dict, truth: pd.DataFrame | None = None) -> str:
    """The report as one self-contained HTML page (plots inlined as PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kept = scores["kept"].to_numpy(dtype=bool)
    used = [f"score.{seg}.{m}" for seg, m in settings.get("assignments", {}).items()]
    used = [c for c in used if c in scores.columns]
    parts = [
        "<html><head><meta charset='utf-8'><title>phasecure report</title><style>"
        "body{font-family:sans-serif;max-width:1100px;margin:auto} .t td,.t th{padding:2px 8px}"
        "</style></head><body><h1>Curation report</h1>",
        f"<p>Strategy <b>{html.escape(str(settings.get('strategy')))}</b>, aggregate "
        f"<b>{html.escape(str(settings.get('aggregate')))}</b>: kept {int(kept.sum())} of {len(kept)} episodes "
        f"(keep_fraction {settings.get('keep_fraction')}), trajectories truncated to {settings.get('truncate')} "
        f"frames, phases from {html.escape(str(settings.get('phase_source')))}.</p>",
        _table(pd.DataFrame({"segment": list(settings.get("assignments", {})), "metric": list(settings.get("assignments", {}).values())})),
    ]

    # Score distributions, kept against dropped.
    columns = used + ["aggregate"]
    fig, axes = plt.subplots(1, len(columns), figsize=(3.2 * len(columns), 2.6), squeeze=False)
    for ax, col in zip(axes[0], columns):
        values = scores[col].to_numpy(dtype=float)
        finite = np.isfinite(values)
        bins = np.histogram_bin_edges(values[finite], bins=20) if finite.any() else 10
        ax.hist(values[finite & kept], bins=bins, alpha=0.7, label="kept")
        ax.hist(values[finite & ~kept], bins=bins, alpha=0.7, label="dropped")
        ax.set_title(col.removeprefix("score."), fontsize=8)
    axes[0][0].legend(fontsize=7)
    parts += ["<h2>Score distributions, kept against dropped</h2>", _png(fig)]

    # Per-phase rank heatmap, episodes ordered by aggregate.
    rank_cols = [c.replace("score.", "rank.", 1) for c in used]
    order = np.argsort(scores["position"].to_numpy())
    matrix = scores[rank_cols].to_numpy(dtype=float)[order]
    fig, ax = plt.subplots(figsize=(min(14, 2 + 0.06 * len(scores)), 2.4))
    image = ax.imshow(matrix.T, aspect="auto", cmap="viridis", vmin=0, vmax=1, interpolation="nearest")
    ax.set_yticks(range(len(rank_cols)), [c.removeprefix("rank.") for c in rank_cols], fontsize=7)
    ax.axvline(kept.sum() - 0.5, color="red", lw=1)
    ax.set_xlabel("episodes, best aggregate first (red line: keep cut)")
    fig.colorbar(image, ax=ax, label="rank")
    parts += ["<h2>Per-segment ranks</h2>", _png(fig)]

    # Length confound: does any score simply follow the episode's original length?
    length = scores["length"].to_numpy(dtype=float)
    rows = []
    for col in [c for c in scores.columns if c.startswith("score.")] + ["aggregate"]:
        values = scores[col].to_numpy(dtype=float)
        ok = np.isfinite(values)
        rho = spearmanr(values[ok], length[ok]).statistic if ok.sum() > 2 and np.ptp(values[ok]) > 0 else np.nan
        rows.append({"score": col.removeprefix("score."), "spearman_vs_length": rho})
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.scatter(length[kept], scores["aggregate"][kept], s=10, label="kept")
    ax.scatter(length[~kept], scores["aggregate"][~kept], s=10, label="dropped")
    ax.set_xlabel("original episode length (frames)")
    ax.set_ylabel("aggregate")
    ax.legend(fontsize=7)
    parts += ["<h2>Length confound check</h2>", "<p>Scores are computed on truncated trajectories; "
              "a strong correlation with the original length would mean a score measures length, "
              "not content.</p>", _png(fig), _table(pd.DataFrame(rows))]

    if truth is not None:
        diag = curation_diagnostics(scores, truth)
        parts += [
            "<h2>Against ground truth</h2>",
            f"<p>{diag['defective_kept']} of {diag['num_defective']} defective episodes survive; "
            f"{diag['clean_kept']} of {len(kept) - diag['num_defective']} clean episodes kept. "
            f"Detection AUROC of the aggregate: {diag['auroc']:.3f}.</p>",
            _table(pd.DataFrame([{"score": k.removeprefix("score."), "auroc": v} for k, v in diag["auroc_by_column"].items()])),
        ]
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(path: Path, scores: pd.DataFrame, settings: dict, truth: pd.DataFrame | None = None) -> Path:
    atomic_write_text(Path(path), build_report(scores, settings, truth))
    return Path(path)
