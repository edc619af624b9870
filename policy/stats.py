"""Statistics of the policy comparison (paper Sec. VI-B), on scipy.stats.

Omnibus tests over all groups: Shapiro-Wilk per group (normality), Levene (equal variances),
one-way ANOVA and Kruskal-Wallis. Post-hoc, the learned policy against each other group:
Tukey HSD (``scipy.stats.tukey_hsd`` over all groups) and, as the non-parametric post-hoc of
Kruskal-Wallis, pairwise two-sided Mann-Whitney U tests with Holm's step-down correction over
the comparisons made (the paper does not name its post-hoc; Holm-corrected Mann-Whitney is the
usual choice and needs no normality).

``paired=True`` (``policy.evaluate``: every policy runs on the same worlds) adds, for the reference
against each other group, the paired difference of the per-world values: its mean and SE, the
paired t-test and the Wilcoxon signed-rank test (Holm-corrected over the comparisons). These
remove the worlds' own spread from the comparison; the claim check keeps the paper's unpaired
tests.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

__all__ = ["holm", "compare_groups"]


def holm(pvalues: list[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (same order as the input)."""
    p = np.asarray(pvalues, dtype=float)
    m = len(p)
    order = np.argsort(p)
    adj = np.empty(m)
    running = 0.0
    for rank, k in enumerate(order):
        running = max(running, min((m - rank) * p[k], 1.0))
        adj[k] = running
    return adj.tolist()


def _safe(fn, *args):
    try:
        r = fn(*args)
        return float(r.statistic), float(r.pvalue)
    except ValueError:  # e.g. all values identical
        return float("nan"), float("nan")


def compare_groups(groups: dict[str, list[float]], reference: str, paired: bool = False) -> dict:
    """All tests for one metric; ``reference`` is the group compared against each other one.

    ``paired``: the groups' k-th values come from the same world (equal lengths): add ``"paired"``."""
    names = list(groups)
    data = [np.asarray(groups[n], dtype=float) for n in names]
    out = {"shapiro": {}, "levene": None, "anova": None, "kruskal": None, "tukey": {}, "mannwhitney_holm": {}}
    for n, d in zip(names, data):
        w, p = _safe(stats.shapiro, d) if np.ptp(d) > 0 else (float("nan"), float("nan"))
        out["shapiro"][n] = {"W": w, "p": p}
    out["levene"] = dict(zip(("stat", "p"), _safe(stats.levene, *data)))
    out["anova"] = dict(zip(("F", "p"), _safe(stats.f_oneway, *data)))
    out["kruskal"] = dict(zip(("H", "p"), _safe(stats.kruskal, *data)))
    ref = names.index(reference)
    try:
        tk = stats.tukey_hsd(*data)
        for j, n in enumerate(names):
            if j != ref:
                out["tukey"][n] = {"diff": float(data[ref].mean() - data[j].mean()), "p": float(tk.pvalue[ref, j])}
    except ValueError:
        pass
    others = [n for n in names if n != reference]
    raw = []
    for n in others:
        try:
            raw.append(float(stats.mannwhitneyu(data[ref], groups[n], alternative="two-sided").pvalue))
        except ValueError:
            raw.append(float("nan"))
    adj = holm([1.0 if np.isnan(p) else p for p in raw])
    for n, p, pa in zip(others, raw, adj):
        out["mannwhitney_holm"][n] = {"p_raw": p, "p_holm": pa}
    if paired:
        out["paired"] = _paired(data[ref], {n: data[names.index(n)] for n in others})
    return out


def paired_mean_se(ref, other) -> tuple[float, float]:
    """Mean and standard error of ``ref - other`` over paired values (the k-th of each from the same
    world); the SE is nan for a single pair."""
    x = np.asarray(ref, dtype=float) - np.asarray(other, dtype=float)
    return float(x.mean()), float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")


def _paired(ref: np.ndarray, others: dict[str, np.ndarray]) -> dict:
    out, raw = {}, []
    for n, d in others.items():
        if len(d) != len(ref):
            raise ValueError(f"paired comparison needs equal group sizes ({len(ref)} vs {len(d)} for {n})")
        x = ref - d
        diff, se = paired_mean_se(ref, d)
        _, p_t = _safe(stats.ttest_rel, ref, d) if np.ptp(x) > 0 else (float("nan"), float("nan"))
        _, p_w = _safe(stats.wilcoxon, x) if np.any(x != 0) else (float("nan"), float("nan"))
        out[n] = {"diff": diff, "se": se, "p_t": p_t, "p_wilcoxon_raw": p_w}
        raw.append(p_w)
    for n, pa in zip(out, holm([1.0 if np.isnan(p) else p for p in raw])):
        out[n]["p_wilcoxon_holm"] = pa if not np.isnan(out[n]["p_wilcoxon_raw"]) else float("nan")
    return out
