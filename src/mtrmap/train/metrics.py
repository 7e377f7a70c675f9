"""Classification metrics shared by training, evaluation and reports."""

from __future__ import annotations

import numpy as np


def binary_metrics(truth: np.ndarray, pred: np.ndarray) -> dict:
    """Metrics for bool arrays (True = traversable): accuracy, balanced accuracy, precision and
    recall per class, confusion matrix [[TT, TN], [NT, NN]] (rows = truth), n_samples, and the
    false-traversable rate ("false go": the share of non-traversable samples predicted
    traversable, NaN without any)."""
    truth, pred = np.asarray(truth, bool), np.asarray(pred, bool)
    out: dict = {"n_samples": int(truth.size)}
    if truth.size == 0:
        return out
    out["accuracy"] = float((truth == pred).mean())
    per_class = {}
    for name, c in (("traversable", True), ("non_traversable", False)):
        tp = int(((pred == c) & (truth == c)).sum())
        predicted, actual = int((pred == c).sum()), int((truth == c).sum())
        per_class[name] = {
            "precision": tp / predicted if predicted else float("nan"),
            "recall": tp / actual if actual else float("nan"),
            "support": actual,
        }
    recalls = [v["recall"] for v in per_class.values() if v["support"]]
    out["balanced_accuracy"] = float(np.mean(recalls))
    out["per_class"] = per_class
    out["confusion"] = [
        [int((truth & pred).sum()), int((truth & ~pred).sum())],
        [int((~truth & pred).sum()), int((~truth & ~pred).sum())],
    ]
    out["traversable_fraction"] = float(truth.mean())
    out["false_traversable_rate"] = 1.0 - per_class["non_traversable"]["recall"]
    return out


def scores_at(truth: np.ndarray, prob: np.ndarray, threshold: float = 0.5) -> dict:
    """Coverage (share of finite P), and on the covered samples, at "P >= ``threshold`` is
    traversable": accuracy, balanced accuracy, false-traversable rate and the count scored."""
    covered = np.isfinite(prob)
    out = {"samples": int(len(prob)), "coverage": float(covered.mean()) if len(prob) else 0.0}
    if not covered.any():
        return out
    m = binary_metrics(np.asarray(truth, bool)[covered], prob[covered] >= threshold)
    out.update(
        accuracy=m["accuracy"],
        balanced_accuracy=m["balanced_accuracy"],
        false_traversable_rate=m["false_traversable_rate"],
        scored=int(covered.sum()),
    )
    return out


THRESHOLD_GRID = np.round(np.arange(0.30, 0.91, 0.01), 2)


def balanced_threshold(truth: np.ndarray, prob: np.ndarray, grid=THRESHOLD_GRID) -> float:
    """The operating point: the value tau of ``grid`` at which "P >= tau is traversable" has
    the highest balanced accuracy (the lowest of ties), over the samples with a finite P.

    A calibrated model is scored at 0.5, which maximises accuracy; with most samples
    traversable, balanced accuracy peaks higher (at the class prior, for a perfectly calibrated
    model). Fit it on validation samples, never on the ones it is scored on."""
    known = np.isfinite(prob)
    truth, prob = np.asarray(truth, bool)[known], np.asarray(prob)[known]
    if not truth.any() or truth.all():
        raise ValueError("balanced_threshold needs samples of both classes")
    balanced = [binary_metrics(truth, prob >= tau)["balanced_accuracy"] for tau in grid]
    return float(grid[int(np.argmax(balanced))])


def grouped_accuracy(truth, pred, groups) -> dict[str, dict]:
    """{group: {accuracy, balanced_accuracy, n_samples}} per distinct value of ``groups``."""
    out = {}
    for g in sorted(set(np.asarray(groups).tolist())):
        sel = np.asarray(groups) == g
        m = binary_metrics(truth[sel], pred[sel])
        out[str(g)] = {k: m[k] for k in ("accuracy", "balanced_accuracy", "n_samples") if k in m}
    return out


def calibration(truth: np.ndarray, prob: np.ndarray, bins: int = 10) -> dict:
    """Expected calibration error of P(traversable) and its reliability table.

    truth: (N,) bool traversable; prob: (N,) P(traversable) in [0, 1]. Bins are ``bins``
    equal-width intervals of P (P = 1 falls in the last). ECE = sum over bins of
    |bin| / N * |observed traversable rate - mean P|: 0 when P means what it says.
    Returns {"ece", "bins": [{lo, hi, count, mean_p, observed}]}; mean_p and observed are
    None for an empty bin.
    """
    truth, prob = np.asarray(truth, bool), np.asarray(prob, np.float64)
    index = np.clip((prob * bins).astype(np.int64), 0, bins - 1)
    table, ece = [], 0.0
    for b in range(bins):
        sel = index == b
        row = {"lo": b / bins, "hi": (b + 1) / bins, "count": int(sel.sum())}
        row["mean_p"] = float(prob[sel].mean()) if row["count"] else None
        row["observed"] = float(truth[sel].mean()) if row["count"] else None
        if row["count"]:
            ece += row["count"] / truth.size * abs(row["observed"] - row["mean_p"])
        table.append(row)
    return {"ece": float(ece) if truth.size else None, "bins": table}
