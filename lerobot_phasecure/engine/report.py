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

from lerobot_phasecure.engine.diagnostics import curation_diagnostics
from lerobot_phasecure.engine.io import atomic_write_text
from lerobot_phasecure.engine.phases import PHASE_NAMES

# matplotlib is imported by the functions that draw, after the headless Agg backend is
# chosen: the commands that import this module and write no report do not pay for it.


def _png(fig) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return f'<img src="data:image/png;base64,{base64.b64encode(buffer.getvalue()).decode()}"/>'


def _table(frame: pd.DataFrame) -> str:
    return frame.to_html(index=False, float_format=lambda v: f"{v:.3f}", border=0, classes="t")


def _gripper_plots(scores: pd.DataFrame, batch, plt, per_group: int = 3) -> str:
    """The gripper signal of the best kept, the worst dropped and a few unsegmented
    episodes, with the phase boundaries found, so a person can see whether the
    segmentation is right on their robot."""
    if batch is None or batch.gripper_full is None:
        return ""
    by_position = scores.sort_values("position")
    row_of = {int(e): i for i, e in enumerate(batch.episode_index)}
    kept = by_position[by_position["kept"]]
    dropped = by_position[~by_position["kept"]]
    unseg = (
        by_position[by_position["unsegmented"].astype(str) != ""] if "unsegmented" in scores else by_position.iloc[:0]
    )
    picks = [("best kept", e) for e in kept["episode_index"].head(per_group)]
    picks += [("worst dropped", e) for e in dropped["episode_index"].tail(per_group)[::-1]]
    picks += [("unsegmented", e) for e in unseg["episode_index"].head(per_group) if ("worst dropped", e) not in picks]
    if not picks:
        return ""
    colours = ["#dde8f6", "#f6ecd6", "#e0f2df", "#f4dfe9"]
    fig, axes = plt.subplots(len(picks), 1, figsize=(10, 1.7 * len(picks)), squeeze=False)
    for ax, (group, ep) in zip(axes[:, 0], picks):
        i = row_of[int(ep)]
        g = batch.gripper_full[i]
        bounds = batch.full_bounds[i]
        for p, (a, b) in enumerate(bounds):
            if b > a:
                ax.axvspan(a, b, color=colours[p], lw=0)
                ax.text(
                    (a + b) / 2,
                    1.0,
                    PHASE_NAMES[p],
                    transform=ax.get_xaxis_transform(),
                    ha="center",
                    va="top",
                    fontsize=6,
                )
        ax.plot(np.arange(len(g)), g, color="black", lw=1)
        grasp, release = batch.events[i]
        for frame, label, colour in ((grasp, "grasp", "green"), (release, "release", "red")):
            if frame >= 0:
                ax.axvline(frame, color=colour, lw=1, ls="--")
        ax.axvline(batch.horizon, color="grey", lw=0.8, ls=":")
        why = str(batch.unsegmented[i])
        ax.set_title(f"episode {int(ep)} ({group}){': ' + why if why else ''}", fontsize=8, loc="left")
        ax.tick_params(labelsize=6)
    axes[-1, 0].set_xlabel("frame (green: grasp, red: release, dotted: truncation for scoring)", fontsize=7)
    fig.tight_layout()
    return (
        f"<h2>Gripper signal and the phases found</h2><p>Gripper channel "
        f"<code>{html.escape(str(batch.gripper_name))}</code>; phases from "
        f"{html.escape(batch.phase_source)}. If the shaded phases do not match what the robot did, "
        "pass <code>--dataset.gripper_channel</code> or per-frame labels "
        "(<code>--dataset.phase_key</code>).</p>" + _png(fig)
    )


def _episode_table(scores: pd.DataFrame) -> str:
    columns = [
        c
        for c in (
            "episode_index",
            "length",
            "position",
            "kept",
            "lowest_segment",
            "grasp_frame",
            "release_frame",
            "unsegmented",
        )
        if c in scores.columns
    ]
    frame = scores.sort_values("position")[columns].rename(columns={"lowest_segment": "ranked lowest in"})
    return "<h2>Every episode, best first</h2>" + _table(frame)


def build_report(scores: pd.DataFrame, settings: dict, truth: pd.DataFrame | None = None, batch=None) -> str:
    """The report as one self-contained HTML page (plots inlined as PNG); with the
    `EpisodeBatch` that was scored, also the gripper signal with the phases found."""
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
        _table(
            pd.DataFrame(
                {
                    "segment": list(settings.get("assignments", {})),
                    "metric": list(settings.get("assignments", {}).values()),
                }
            )
        ),
    ]
    unsegmented = settings.get("unsegmented_episodes") or {}
    if unsegmented:
        listed = ", ".join(f"{e} ({html.escape(r)})" for e, r in list(unsegmented.items())[:50])
        parts.append(
            f"<p><b>{len(unsegmented)} episode(s) without phases</b>, ranked last in every phase: "
            f"{listed}{' ...' if len(unsegmented) > 50 else ''}.</p>"
        )

    parts.append(_gripper_plots(scores, batch, plt))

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
    rule = settings.get("keep_rule")
    if rule and kept.any():
        cut = float(scores["aggregate"].to_numpy(dtype=float)[kept].min())
        axes[0][-1].axvline(cut, color="red", lw=1)
        axes[0][-1].set_title("aggregate (red: the auto cut)", fontsize=8)
    axes[0][0].legend(fontsize=7)
    parts += ["<h2>Score distributions, kept against dropped</h2>", _png(fig)]
    if rule:
        verdict = (
            f"two groups explain the scores better than one (BIC {rule['bic_two']:.1f} against "
            f"{rule['bic_one']:.1f}, margin {rule['margin']:g}): the upper group is kept"
            if rule["separated"]
            else "the scores show no separation into two groups: everything is kept"
        )
        parts.append(
            f"<p><b>Keep rule: auto.</b> {html.escape(verdict)}; at least {rule['floor']} kept. "
            f"Kept {int(kept.sum())} of {len(kept)}.</p>"
        )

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
    parts += [
        "<h2>Length confound check</h2>",
        "<p>Scores are computed on truncated trajectories; "
        "a strong correlation with the original length would mean a score measures length, "
        "not content.</p>",
        _png(fig),
        _table(pd.DataFrame(rows)),
    ]

    if truth is not None:
        diag = curation_diagnostics(scores, truth)
        parts += [
            "<h2>Against ground truth</h2>",
            f"<p>{diag['defective_kept']} of {diag['num_defective']} defective episodes survive; "
            f"{diag['clean_kept']} of {len(kept) - diag['num_defective']} clean episodes kept. "
            f"Detection AUROC of the aggregate: {diag['auroc']:.3f}.</p>",
            _table(
                pd.DataFrame(
                    [{"score": k.removeprefix("score."), "auroc": v} for k, v in diag["auroc_by_column"].items()]
                )
            ),
        ]
    parts.append(_episode_table(scores))
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(
    path: Path, scores: pd.DataFrame, settings: dict, truth: pd.DataFrame | None = None, batch=None
) -> Path:
    atomic_write_text(Path(path), build_report(scores, settings, truth, batch))
    return Path(path)
