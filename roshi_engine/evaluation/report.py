"""Tables and plots of an evaluation (`harness.EvalReport`).

Files `write_report(report, out_dir)` writes:
- `table_iii.md` / `table_iii.csv`: the paper's Table III layout: one row per method, one column
  per dataset, cells "MPJPE / JAE" (cm / deg, frame-weighted over the dataset's takes). A method
  that could not run says so in its cell ("not available", "failed", "input error"); one that
  failed on some takes shows the figures of the others and "(k/n takes)".
- `details.md`: per dataset, every metric of `metrics.MetricsReport` per method (PA-MPJPE,
  root-relative MPJPE, bone-direction error, root trajectory raw/aligned, foot skating and jitter
  beside the ground truth's own, coverage, frames) and MPJPE / JAE per joint group, then the
  per-take status lines.
- `takes.csv`: one row per (dataset, take, method) with status, message and every metric
  (`MetricsReport.to_dict` keys).
- `results.json`: `EvalReport.to_dict()`.
- `plots/<dataset>/<take>.png`: error over time per joint group (one panel per group of
  `metrics.JOINT_GROUPS`, one line per method), matplotlib's Agg backend.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from roshi_engine.evaluation.metrics import JOINT_GROUPS

__all__ = ["STATUS_TEXT", "cell", "table_iii_markdown", "table_iii_rows", "details_markdown",
           "takes_rows", "plot_take", "write_report", "report_lines"]

STATUS_TEXT: dict[str, str] = {
    "unavailable": "not available", "failed": "failed", "input_error": "input error",
    "no_frames": "no scored frames", "not_run": "-",
}
"""Table text of a method that produced no figure."""


def _f(x: Any, digits: int = 1) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "-"
    return f"{v:.{digits}f}" if np.isfinite(v) else "-"


def cell(summary: dict[str, Any], digits: int = 1) -> str:
    """Table III cell of a `DatasetEval.summary`: "9.6 / 12.0", "9.6 / 12.0 (3/4 takes)" or the
    status text."""
    st = summary.get("status")
    if st in ("ok", "partial"):
        text = f"{_f(summary['mpjpe_cm'], digits)} / {_f(summary['jae_deg'], digits)}"
        if st == "partial":
            text += f" ({summary['ok_takes']}/{summary['takes']} takes)"
        return text
    return STATUS_TEXT.get(str(st), str(st))


def table_iii_markdown(rep: Any) -> str:
    """The Table III Markdown (module docstring)."""
    labels = [d.label for d in rep.datasets]
    lines = ["| method | " + " | ".join(labels) + " |",
             "|---|" + "---|" * len(labels)]
    for m in rep.methods:
        lines.append(f"| {m} | " + " | ".join(cell(d.summary(m)) for d in rep.datasets) + " |")
    lines.append("")
    lines.append("MPJPE cm / JAE deg (JAE: mean absolute bend-angle difference, as the RoSHI "
                 "reference code), averaged over the scored frames of each dataset's takes.")
    return "\n".join(lines) + "\n"


def table_iii_rows(rep: Any) -> list[dict[str, Any]]:
    """Rows of table_iii.csv: method, then per dataset "<label> mpjpe_cm", "<label> jae_deg",
    "<label> status", "<label> takes"."""
    rows = []
    for m in rep.methods:
        row: dict[str, Any] = {"method": m}
        for d in rep.datasets:
            s = d.summary(m)
            row[f"{d.label} mpjpe_cm"] = _f(s.get("mpjpe_cm"), 3)
            row[f"{d.label} jae_deg"] = _f(s.get("jae_deg"), 3)
            row[f"{d.label} status"] = s["status"]
            row[f"{d.label} takes"] = f"{s['ok_takes']}/{s['takes']}"
        rows.append(row)
    return rows


_DETAIL_COLUMNS: tuple[tuple[str, str], ...] = (
    ("MPJPE", "mpjpe_cm"), ("PA-MPJPE", "pa_mpjpe_cm"), ("RR-MPJPE", "root_relative_mpjpe_cm"),
    ("JAE", "jae_deg"), ("bone dir", "bone_direction_error_deg"),
    ("root", "root_trajectory_error_cm"), ("root (aligned)", "aligned_root_trajectory_error_cm"),
)


def details_markdown(rep: Any) -> str:
    """details.md (module docstring)."""
    out = io.StringIO()
    for d in rep.datasets:
        out.write(f"## {d.label}\n\n")
        for n in d.notes:
            out.write(f"{n}\n\n")
        head = [h for h, _ in _DETAIL_COLUMNS] + ["foot skating (gt)", "jitter (gt)", "coverage",
                                                 "frames", "takes"]
        out.write("| method | " + " | ".join(head) + " |\n|---|" + "---|" * len(head) + "\n")
        for m in rep.methods:
            s = d.summary(m)
            if s["status"] not in ("ok", "partial"):
                out.write(f"| {m} | {cell(s)} |" + " |" * (len(head) - 1) + "\n")
                continue
            vals = [_f(s[k]) for _, k in _DETAIL_COLUMNS]
            vals.append(f"{_f(s['foot_skating_cm_per_s'])} ({_f(s['gt_foot_skating_cm_per_s'])})")
            vals.append(f"{_f(s['jitter_m_per_s3'], 0)} ({_f(s['gt_jitter_m_per_s3'], 0)})")
            vals += [_f(s["coverage"], 3), str(s["frames"]), f"{s['ok_takes']}/{s['takes']}"]
            out.write(f"| {m} | " + " | ".join(vals) + " |\n")
        out.write("\nUnits: cm (MPJPE, PA-MPJPE, root-relative MPJPE, root trajectory), deg (JAE, "
                  "bone direction), cm/s (foot skating), m/s^3 (jitter); ground truth's own "
                  "value in brackets.\n\n")
        groups = list(JOINT_GROUPS)
        out.write("MPJPE / JAE per joint group:\n\n| method | " + " | ".join(groups)
                  + " |\n|---|" + "---|" * len(groups) + "\n")
        for m in rep.methods:
            s = d.summary(m)
            if s["status"] not in ("ok", "partial"):
                continue
            out.write(f"| {m} | " + " | ".join(
                f"{_f(s[f'{g}.mpjpe_cm'])} / {_f(s[f'{g}.jae_deg'])}" for g in groups) + " |\n")
        out.write("\nTakes:\n\n")
        for t in d.takes:
            fig = (f"{t.metrics.as_row()} ({t.metrics.num_scored_frames} frames)"
                   if t.metrics is not None else STATUS_TEXT.get(t.status, t.status))
            msg = f" - {t.message}" if t.message and t.status != "ok" else ""
            out.write(f"- {t.take} / {t.method}: {fig}{msg}\n")
        out.write("\n")
    return out.getvalue()


def takes_rows(rep: Any) -> list[dict[str, Any]]:
    """Rows of takes.csv (module docstring)."""
    keys: list[str] = []
    for t in rep.takes:
        if t.metrics is not None:
            keys = list(t.metrics.to_dict())
            break
    rows = []
    for t in rep.takes:
        row: dict[str, Any] = {"dataset": t.dataset, "take": t.take, "method": t.method,
                               "status": t.status, "message": t.message,
                               "seconds": f"{t.seconds:.2f}"}
        vals = t.metrics.to_dict() if t.metrics is not None else {}
        for k in keys:
            v = vals.get(k, "")
            row[k] = (f"{v:.6g}" if isinstance(v, (float, np.floating)) else v)
        rows.append(row)
    return rows


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow(r)
    return path


def plot_take(take: str, curves: dict[str, dict[str, np.ndarray]], out: str | Path) -> Path:
    """One PNG: a panel per joint group, mean joint error (cm) over time (s) per method.
    curves: method -> `TakeEval.curves`."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    groups = list(JOINT_GROUPS)
    fig, axes = plt.subplots(len(groups), 1, figsize=(9, 2.2 * len(groups)), sharex=True,
                             squeeze=False)
    for ax, g in zip(axes[:, 0], groups):
        for method, c in curves.items():
            ax.plot(c["t_s"], c[g], label=method, linewidth=1.0)
        ax.set_ylabel(f"{g}\nerror (cm)")
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(f"{take}: mean joint position error per joint group")
    axes[-1, 0].set_xlabel("time after the calibration segment (s)")
    if curves:
        axes[0, 0].legend(loc="upper right", fontsize="small", ncol=min(len(curves), 6))
    fig.tight_layout()
    p = Path(out)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=80)
    plt.close(fig)
    return p


def _safe(label: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in label)


def write_report(rep: Any, out_dir: str | Path, *, plots: bool = True) -> dict[str, str]:
    """Write the files of the module docstring into `out_dir`; returns {name: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    (out / "table_iii.md").write_text(table_iii_markdown(rep), encoding="utf-8")
    files["table_iii.md"] = str(out / "table_iii.md")
    files["table_iii.csv"] = str(_write_csv(out / "table_iii.csv", table_iii_rows(rep)))
    (out / "details.md").write_text(details_markdown(rep), encoding="utf-8")
    files["details.md"] = str(out / "details.md")
    files["takes.csv"] = str(_write_csv(out / "takes.csv", takes_rows(rep)))
    if plots:
        n = 0
        for d in rep.datasets:
            by_take: dict[str, dict[str, dict[str, np.ndarray]]] = {}
            for t in d.takes:
                if t.curves is not None:
                    by_take.setdefault(t.take, {})[t.method] = t.curves
            for take, curves in by_take.items():
                plot_take(take, curves, out / "plots" / _safe(d.label) / f"{_safe(take)}.png")
                n += 1
        if n:
            files["plots"] = str(out / "plots")
    doc = rep.to_dict()
    doc["files"] = {**files, "results.json": str(out / "results.json")}
    (out / "results.json").write_text(json.dumps(doc, indent=1, allow_nan=False, default=str)
                                      + "\n", encoding="utf-8")
    files["results.json"] = str(out / "results.json")
    return files


def report_lines(rep: Any) -> list[str]:
    """What `roshi eval` prints: Table III, the detailed tables, the files."""
    lines = ["Table III (MPJPE cm / JAE deg):", ""]
    lines += table_iii_markdown(rep).rstrip().splitlines()
    lines += ["", details_markdown(rep).rstrip()]
    for name, path in rep.files.items():
        lines.append(f"written: {path}" if name != "plots" else f"plots: {path}")
    return lines
