"""Curation strategies: which metric scores which segment, and how scores become one rank.

A strategy is a plan (`Plan`) of (segment, metric) pairs plus an aggregation. It knows
nothing about files or simulators: it takes score arrays and returns an aggregate.

- ``global``: one metric over the whole truncated trajectory (or over one phase alone,
  as the experiments' per-phase sweep does).
- ``uniform``: one metric in every phase; per-phase ranks averaged.
- ``phase_gated``: a metric per phase; per-phase ranks averaged.
- ``phase_gated`` with a confidence threshold: a phase whose sweep success is below the
  threshold is scored with the uniform metric instead.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.stats import rankdata

from lerobot_phasecure.engine.errors import UsageError
from lerobot_phasecure.engine.io import atomic_write_text
from lerobot_phasecure.engine.metrics import metric_names
from lerobot_phasecure.engine.phases import PHASE_NAMES, Phase, parse_phase

STRATEGIES = ("global", "uniform", "phase_gated")
AGGREGATES = ("mean", "worst_phase", "weighted")
TRAJECTORY = "trajectory"  # the segment name of the whole truncated trajectory


class CurationConfigError(UsageError):
    """The curation settings are invalid; the message says which and what is allowed."""


def segment_name(phase: Phase | None) -> str:
    return TRAJECTORY if phase is None else phase.name


def check_metric(name: str | None, role: str) -> str:
    if not name:
        raise CurationConfigError(f"{role} is required. Metrics are: {', '.join(metric_names())}.")
    if name not in metric_names():
        raise CurationConfigError(f"Unknown metric {name!r} ({role}). Metrics are: {', '.join(metric_names())}.")
    return name


AUTO = "auto"
AUTO_FLOOR = 0.1  # the auto rule keeps at least this fraction of the episodes (and two)
AUTO_BIC_MARGIN = 10.0  # two groups must beat one by this much BIC ("very strong" evidence)
AUTO_REG_COVAR = 1e-4  # variance floor of a group, in squared aggregate units (ranks in [0, 1])


def check_keep_fraction(keep_fraction: float | str) -> float | str:
    """A fraction in (0, 1], or "auto" (the cut chosen from the scores, `auto_keep_count`)."""
    if isinstance(keep_fraction, str) and keep_fraction.strip().lower() == AUTO:
        return AUTO
    try:
        keep_fraction = float(keep_fraction)
    except (TypeError, ValueError):
        raise CurationConfigError(f"keep_fraction must be in (0, 1] or 'auto', got {keep_fraction!r}.") from None
    if not (0.0 < keep_fraction <= 1.0) or not np.isfinite(keep_fraction):
        raise CurationConfigError(f"keep_fraction must be in (0, 1] or 'auto', got {keep_fraction}.")
    return keep_fraction


def auto_keep_count(aggregate: np.ndarray, floor: float = AUTO_FLOOR) -> tuple[int, dict]:
    """How many episodes to keep, chosen from the aggregate scores alone, and the evidence.

    A one- and a two-component Gaussian mixture are fitted to the aggregate (scikit-learn,
    BIC). When two groups explain the scores better than one by more than AUTO_BIC_MARGIN,
    the episodes the upper group claims (posterior above one half) are kept; otherwise the
    scores show no separation and every episode is kept. At least `floor` of the episodes
    (and two) are kept whatever the rule says.

    Returns:
        (count, {"rule", "bic_one", "bic_two", "margin", "separated", "cut", "floor"}); `cut`
        is the lowest kept aggregate value.
    """
    # scikit-learn's mixture module is imported only for keep="auto".
    from sklearn.mixture import GaussianMixture

    x = np.asarray(aggregate, dtype=np.float64).reshape(-1, 1)
    n = x.shape[0]
    minimum = min(n, max(2, int(np.ceil(floor * n))))
    evidence = {
        "rule": "gaussian_mixture_bic",
        "margin": AUTO_BIC_MARGIN,
        "floor": minimum,
        "bic_one": None,
        "bic_two": None,
        "separated": False,
    }
    count = n
    if n >= 4 and np.ptp(x) > 1e-9:
        fits = [GaussianMixture(k, random_state=0, reg_covar=AUTO_REG_COVAR).fit(x) for k in (1, 2)]
        bic_one, bic_two = (float(f.bic(x)) for f in fits)
        evidence.update(bic_one=bic_one, bic_two=bic_two)
        if bic_two + AUTO_BIC_MARGIN < bic_one:
            upper = int(np.argmax(fits[1].means_[:, 0]))
            claimed = fits[1].predict_proba(x)[:, upper] > 0.5
            evidence["separated"] = True
            count = int(claimed.sum())
    count = max(count, minimum)
    evidence["cut"] = float(np.sort(x[:, 0])[::-1][count - 1])
    return count, evidence


def keep_count(num_episodes: int, keep_fraction: float) -> int:
    """How many of `num_episodes` the top `keep_fraction` keeps (rounded down)."""
    count = int(np.floor(num_episodes * keep_fraction + 1e-9))
    if count < 1:
        raise CurationConfigError(
            f"keep_fraction={keep_fraction} of {num_episodes} episodes keeps no episode. "
            f"Use keep_fraction >= {1.0 / num_episodes:.4g}."
        )
    return count


@dataclass
class Selection:
    """A per-phase metric selection, as the experiments' sweep writes it.

    Attributes:
        phase_metrics: metric per phase name, for ``phase_gated``.
        phase_success: the sweep's success rate (0-1) of each phase's selected metric;
            needed only with a threshold.
        uniform_metric: the fallback metric of the threshold variant.
        threshold: phases whose success is below it fall back to `uniform_metric`.
        directions: {"SEGMENT.metric": -1} for a pair whose lower scores are the better
            episodes on this dataset (`phasecure select` takes it from labels); +1 if absent.
    """

    phase_metrics: dict[str, str]
    phase_success: dict[str, float] = field(default_factory=dict)
    uniform_metric: str | None = None
    threshold: float | None = None
    directions: dict[str, int] = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @classmethod
    def load(cls, path: str | Path) -> "Selection":
        path = Path(path)
        if not path.is_file():
            raise CurationConfigError(
                f"Selection file {path} does not exist. Write one with `phasecure reproduce` "
                'or by hand: {"phase_metrics": {"PREGRASP": "isolation_forest", ...}}.'
            )
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise CurationConfigError(f"Selection file {path} is not valid JSON: {err}.") from None
        if not isinstance(data, dict) or not isinstance(data.get("phase_metrics"), dict):
            raise CurationConfigError(f"Selection file {path} has no 'phase_metrics' mapping of phase to metric.")
        known = {"phase_metrics", "phase_success", "uniform_metric", "threshold", "directions"}
        directions = data.get("directions") or {}
        if not isinstance(directions, dict) or any(int(v) not in (-1, 1) for v in directions.values()):
            raise CurationConfigError(f"Selection file {path}: 'directions' maps 'SEGMENT.metric' to 1 or -1.")
        return cls(
            phase_metrics=dict(data["phase_metrics"]),
            phase_success={k: float(v) for k, v in (data.get("phase_success") or {}).items()},
            uniform_metric=data.get("uniform_metric"),
            threshold=data.get("threshold"),
            directions={str(k): int(v) for k, v in directions.items()},
            extra={k: v for k, v in data.items() if k not in known},
        )

    def to_dict(self) -> dict:
        out = {
            "phase_metrics": self.phase_metrics,
            "phase_success": self.phase_success,
            "uniform_metric": self.uniform_metric,
            "threshold": self.threshold,
        }
        if self.directions:
            out["directions"] = self.directions
        out.update(self.extra)
        return out

    def save(self, path: str | Path) -> None:
        atomic_write_text(Path(path), json.dumps(self.to_dict(), indent=2) + "\n")


@dataclass
class Plan:
    """Which metric scores which segment, and how the segments' ranks combine.

    Attributes:
        strategy: one of STRATEGIES.
        assignments: (segment, metric) pairs; segment None is the whole trajectory.
        aggregate: how per-segment ranks combine (``mean`` or ``worst_phase``).
        fallbacks: phases that fell back to the uniform metric under a threshold.
    """

    strategy: str
    assignments: list[tuple[Phase | None, str]]
    aggregate: str = "mean"
    fallbacks: list[str] = field(default_factory=list)

    def describe(self) -> dict:
        return {
            "strategy": self.strategy,
            "aggregate": self.aggregate,
            "assignments": {segment_name(p): m for p, m in self.assignments},
            "fallbacks": self.fallbacks,
        }


def make_plan(
    strategy: str,
    *,
    metric: str | None = None,
    phase_metrics: dict | None = None,
    threshold: float | None = None,
    phase_success: dict | None = None,
    aggregate: str = "mean",
    phase: str | None = None,
) -> Plan:
    """Validate a strategy's settings and return its `Plan`.

    Raises:
        CurationConfigError: unknown strategy, metric, phase or aggregate; missing settings.
    """
    if strategy not in STRATEGIES:
        raise CurationConfigError(f"Unknown strategy {strategy!r}. Strategies are: {', '.join(STRATEGIES)}.")
    if aggregate not in AGGREGATES:
        raise CurationConfigError(f"Unknown aggregate {aggregate!r}. Aggregates are: {', '.join(AGGREGATES)}.")
    if phase is not None and strategy != "global":
        raise CurationConfigError(f"phase= scores one phase alone and goes with strategy=global, not {strategy}.")
    if strategy == "global":
        try:
            segment = None if phase is None else parse_phase(phase)
        except ValueError as err:
            raise CurationConfigError(str(err)) from None
        return Plan(strategy, [(segment, check_metric(metric, "metric (for strategy=global)"))], aggregate)
    if strategy == "uniform":
        name = check_metric(metric, "metric (for strategy=uniform)")
        return Plan(strategy, [(p, name) for p in Phase], aggregate)
    if not phase_metrics:
        raise CurationConfigError(
            "strategy=phase_gated needs phase_metrics, a metric for each phase "
            f"({', '.join(PHASE_NAMES)}), or a selection file."
        )
    chosen: dict[Phase, str] = {}
    for key, name in phase_metrics.items():
        try:
            phase = parse_phase(key)
        except ValueError as err:
            raise CurationConfigError(str(err)) from None
        chosen[phase] = check_metric(name, f"phase_metrics[{phase.name}]")
    missing = [p.name for p in Phase if p not in chosen]
    if missing:
        raise CurationConfigError(f"phase_metrics has no metric for {', '.join(missing)}; give one for every phase.")
    fallbacks: list[str] = []
    if threshold is not None:
        threshold = float(threshold)
        fallback = check_metric(metric, "metric (the uniform fallback of a thresholded phase_gated)")
        success = {parse_phase(k): float(v) for k, v in (phase_success or {}).items()}
        absent = [p.name for p in Phase if p not in success]
        if absent:
            raise CurationConfigError(
                f"A threshold needs the sweep success of every phase; phase_success lacks {', '.join(absent)}."
            )
        for phase in Phase:
            if success[phase] < threshold:
                chosen[phase] = fallback
                fallbacks.append(phase.name)
    return Plan(strategy, [(p, chosen[p]) for p in Phase], aggregate, fallbacks)


def rank_normalise(scores: np.ndarray) -> np.ndarray:
    """Ranks scaled to (0, 1], higher score = higher rank, ties averaged.
    (`curate` sets an unsegmented episode's phase ranks to 0, below every other.)

    NaN scores (a segment absent from an episode) get the neutral rank 0.5, so that a
    missing phase neither rescues nor condemns an episode.
    """
    scores = np.asarray(scores, dtype=np.float64)
    out = np.full(scores.shape, 0.5)
    finite = np.isfinite(scores)
    if finite.any():
        out[finite] = rankdata(scores[finite], method="average") / finite.sum()
    return out


def aggregate_ranks(ranks: np.ndarray, how: str = "mean", weights: np.ndarray | None = None) -> np.ndarray:
    """Combine (E, S) per-segment ranks into one (E,) aggregate.

    ``mean`` averages the ranks; ``worst_phase`` takes each episode's lowest rank, so a
    defect seen in one phase cannot be averaged away; ``weighted`` averages with
    `weights` (S,), e.g. each segment's `separation` (all-zero weights fall back to mean).
    """
    if how == "mean":
        return ranks.mean(axis=1)
    if how == "worst_phase":
        return ranks.min(axis=1)
    if how == "weighted":
        w = np.asarray(weights, dtype=np.float64) if weights is not None else np.zeros(ranks.shape[1])
        if not np.isfinite(w).all() or w.sum() <= 0:
            return ranks.mean(axis=1)
        return ranks @ (w / w.sum())
    raise CurationConfigError(f"Unknown aggregate {how!r}. Aggregates are: {', '.join(AGGREGATES)}.")


def ranking(aggregate: np.ndarray, episode_index: np.ndarray) -> np.ndarray:
    """Positions of the episodes from best to worst aggregate; ties go to the lower
    episode index."""
    return np.lexsort((episode_index, -aggregate))


def select_top(
    aggregate: np.ndarray, episode_index: np.ndarray, count: int, order: np.ndarray | None = None
) -> np.ndarray:
    """Boolean mask of the `count` best episodes; ties go to the lower episode index.
    Pass `order`, the `ranking` of the same aggregate, when it is already at hand."""
    order = ranking(aggregate, episode_index) if order is None else order
    kept = np.zeros(aggregate.shape[0], dtype=bool)
    kept[order[:count]] = True
    return kept
