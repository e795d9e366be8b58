"""A campaign's files: ``runs.csv`` (one row per run), ``summary.json``, figures (PNG).

``runs.csv`` is appended to and flushed row by row while the campaign runs, so an
interrupted campaign leaves a valid CSV of every finished run (``--resume`` reads it back and
skips those runs); when the campaign completes it is rewritten in the campaign's order.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

from quad_analysis.metrics import CRITERIA
from quad_campaign.factors import CampaignError
from quad_campaign.stats import cell_summary

__all__ = ["RunsFile", "read_runs", "summarise", "write_figures", "write_summary"]

BOOL_COLUMNS = ("success", *CRITERIA, "collision", "failsafe")
INT_COLUMNS = ("seed", "plan_iterations", "replans", "replans_kept")
TEXT_COLUMNS = ("run_id", "mission", "profile", "disturbances", "criteria_set", "outcome", "error")


def _cell_text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "nan")
    return str(value)


def _parse(column: str, text: str) -> Any:
    if column in TEXT_COLUMNS:
        return text
    if text == "":
        return None
    if column in BOOL_COLUMNS:
        return text == "True"
    if column in INT_COLUMNS:
        return int(text)
    if text in ("True", "False"):  # a swept switch (wind_drift, gusts)
        return text == "True"
    for kind in (int, float):  # a swept number, as the sweep parsed it
        try:
            return kind(text)
        except ValueError:
            pass
    return text  # a categorical sweep value (voltage_noise.mode)


class RunsFile:
    """``runs.csv`` opened for appending rows as they come (header written if new)."""

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path = path
        self.columns = list(columns)
        new = not path.exists() or path.stat().st_size == 0
        self._file: TextIO = path.open("a", newline="")
        if new:
            self._write_line(self.columns)

    def _write_line(self, cells: Sequence[str]) -> None:
        buf = io.StringIO()
        csv.writer(buf).writerow(cells)
        # one write per row: an interrupt never leaves half a row behind
        self._file.write(buf.getvalue())
        self._file.flush()

    def append(self, row: Mapping[str, Any]) -> None:
        self._write_line([_cell_text(row.get(c)) for c in self.columns])

    def close(self) -> None:
        self._file.close()


def read_runs(path: Path, columns: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """The rows of ``runs.csv``, typed; with ``columns``, the header must be exactly those."""
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            return []
        if columns is not None and header != list(columns):
            raise CampaignError(
                f"{path}: expected the columns {list(columns)} (this campaign's factors), "
                f"got {header}: resume only the campaign that wrote it"
            )
        return [
            {c: _parse(c, t) for c, t in zip(header, cells, strict=True)}
            for cells in reader
            if len(cells) == len(header)
        ]


def rewrite_runs(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """Write every row in the given order (atomically: a new file renamed over the old)."""
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell_text(row.get(c)) for c in columns])
    tmp.replace(path)


def _cell_key(row: Mapping[str, Any], factor_columns: Sequence[str]) -> tuple[Any, ...]:
    return tuple(row.get(c) for c in factor_columns)


def summarise(
    rows: Sequence[Mapping[str, Any]], factor_columns: Sequence[str], meta: Mapping[str, Any]
) -> dict[str, Any]:
    """``summary.json``: per cell (factor values) the pass rate with its Wilson interval."""
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(_cell_key(row, factor_columns), []).append(row)
    cells = []
    for key, members in groups.items():
        cells.append(
            {
                "factors": dict(zip(factor_columns, key, strict=True)),
                "criteria_set": members[0].get("criteria_set"),
                **cell_summary(members, CRITERIA),
            }
        )
    total = len(rows)
    errors = sum(1 for r in rows if r.get("error"))
    return {**meta, "runs": total, "errors": errors, "cells": cells}


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def write_summary(path: Path, summary: Mapping[str, Any]) -> None:
    path.write_text(json.dumps(_json_safe(dict(summary)), indent=2, sort_keys=False) + "\n")


def _label(factors: Mapping[str, Any], skip: Sequence[str]) -> str:
    return " ".join(str(v) for k, v in factors.items() if k not in skip)


def write_figures(out: Path, summary: Mapping[str, Any], sweep_keys: Sequence[str]) -> list[Path]:
    """Pass rate vs each swept factor per profile; pass rates and error spreads per cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = [c for c in summary["cells"] if c["n"]]
    paths: list[Path] = []
    if not cells:
        return paths
    missions = sorted({c["factors"]["mission"] for c in cells})
    for key in sweep_keys:
        fig, axes = plt.subplots(
            1, len(missions), figsize=(5 * len(missions), 4), squeeze=False, sharey=True
        )
        for ax, mission in zip(axes[0], missions, strict=True):
            lines: dict[str, list[tuple[Any, float, float, float]]] = {}
            for c in cells:
                f = c["factors"]
                if f["mission"] != mission:
                    continue
                label = _label(f, ("mission", key))
                low, high = c["wilson95"]
                lines.setdefault(label, []).append((f[key], c["pass_rate"], low, high))
            values = sorted({p[0] for pts in lines.values() for p in pts}, key=_order)
            numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
            for label, pts in sorted(lines.items()):
                pts.sort(key=lambda p: _order(p[0]))
                xs = [p[0] if numeric else values.index(p[0]) for p in pts]
                ys = [p[1] for p in pts]
                err = [[p[1] - p[2] for p in pts], [p[3] - p[1] for p in pts]]
                ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, label=label)
            if numeric and all(v > 0 for v in values) and len(values) > 2:
                ax.set_xscale("log")
            elif numeric and len(values) > 2 and min(values) == 0 and max(values) > 0:
                ax.set_xscale("symlog", linthresh=min(v for v in values if v > 0))
            if not numeric:
                ax.set_xticks(range(len(values)), [str(v) for v in values])
            ax.set_title(mission)
            ax.set_xlabel(key)
            ax.set_ylim(-0.05, 1.05)
            ax.grid(True, alpha=0.3)
        axes[0][0].set_ylabel("pass rate (Wilson 95 %)")
        axes[0][-1].legend(fontsize=7)
        fig.tight_layout()
        path = out / f"pass_rate_vs_{key.replace('.', '_')}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    # pass rate per cell
    fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * len(cells) + 2), 4))
    labels = [_label(c["factors"], ()) for c in cells]
    rates = [c["pass_rate"] for c in cells]
    err = [
        [c["pass_rate"] - c["wilson95"][0] for c in cells],
        [c["wilson95"][1] - c["pass_rate"] for c in cells],
    ]
    ax.bar(range(len(cells)), rates, yerr=err, capsize=3, color="tab:blue", alpha=0.7)
    ax.set_xticks(range(len(cells)), labels, rotation=75, ha="right", fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("pass rate (Wilson 95 %)")
    fig.tight_layout()
    path = out / "pass_rates.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths


def write_error_figures(
    out: Path, rows: Sequence[Mapping[str, Any]], factor_columns: Sequence[str]
) -> list[Path]:
    """Distributions (box plots) of terminal and max tracking error per cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for row in rows:
        if not row.get("error"):
            groups.setdefault(_cell_key(row, factor_columns), []).append(row)
    if not groups:
        return []
    keys = list(groups)
    labels = [" ".join(str(v) for v in k) for k in keys]
    paths = []
    for metric in ("terminal_error_m", "max_tracking_error_m"):
        data = [
            [r[metric] for r in groups[k] if r.get(metric) is not None and math.isfinite(r[metric])]
            or [math.nan]
            for k in keys
        ]
        fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * len(keys) + 2), 4))
        ax.boxplot(data, whis=(5, 95))
        ax.set_yscale("log")
        ax.set_xticks(range(1, len(keys) + 1), labels, rotation=75, ha="right", fontsize=7)
        ax.set_ylabel(metric)
        ax.set_title(f"{metric} per cell (box: quartiles, whiskers: p5-p95)", fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
        fig.tight_layout()
        path = out / f"{metric}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def _order(value: Any) -> tuple[int, Any]:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return (0, value)
    return (1, str(value))
