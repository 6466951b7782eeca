"""The results of a ``hil sweep`` study: its folder, the journal, the CSV/Parquet table, the worst cases.

``points.jsonl`` (the journal) holds one JSON row per finished point, appended and
fsync'ed as the point finishes, with exact floats: it is the truth for ``--resume``
and ``--plot``.  ``results.csv`` is appended per row and rewritten sorted at the end;
``results.parquet`` (pyarrow) and ``worst.csv`` are written at the end.
"""
from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Iterator

from hybrid_hil.hil.study import RESERVED, Study, StudyError

JOURNAL = "points.jsonl"
CSV_FILE = "results.csv"
PARQUET_FILE = "results.parquet"
WORST_FILE = "worst.csv"
STUDY_FILE = "study.json"
RECORDINGS = "recordings"
# metrics where a smaller value is the worse one; every other metric: larger is worse
_LOWER_IS_WORSE = ("_fraction", "speed_x_realtime")


class Results:
    """The study's folder: the journal (truth, exact floats), the CSV appended per row, Parquet at the end."""

    def __init__(self, out_dir: Path, study: Study, resume: bool) -> None:
        self.dir = out_dir
        self.study = study
        self.rows: list[dict] = []
        self.torn = 0
        self.lost = 0
        self.renumbered = 0
        journal = out_dir / JOURNAL
        meta = out_dir / STUDY_FILE
        if journal.exists() and journal.stat().st_size and not resume:
            raise StudyError(f"{out_dir}: holds the results of a study ({JOURNAL}); pass --resume to continue it "
                             f"or --out another folder")
        if resume and meta.exists():
            try:
                old = json.loads(meta.read_text())
            except (OSError, ValueError):
                old = {}
            if old.get("fingerprint") not in (None, study.fingerprint):
                raise StudyError(f"{out_dir}: holds another study (its experiment, set or record differ from "
                                 f"{study.source}'s); --out another folder")
        out_dir.mkdir(parents=True, exist_ok=True)
        if resume and journal.exists():
            self.rows = list(self._read_journal(journal))
            if self.torn or self.lost or self.renumbered:
                # drop torn lines (the next row starts on a line of its own) and lost points; renumber
                tmp = out_dir / (JOURNAL + ".tmp")
                tmp.write_text("".join(self._good_lines), encoding="utf-8")
                os.replace(tmp, journal)
        meta.write_text(json.dumps({"study": study.source, "experiment": study.experiment,
                                    "fixed": list(study.fixed), "record": study.record,
                                    "axes": study.columns, "log_axes": [a.name for a in study.axes if a.log],
                                    "points": len(study.points),
                                    "fingerprint": study.fingerprint}, indent=1))
        self._journal = open(journal, "a", encoding="utf-8")
        self.columns: list[str] = []
        self._rewrite_csv()

    def _read_journal(self, path: Path) -> Iterator[dict]:
        keys = {p.key: p.index for p in self.study.points}
        self._good_lines: list[str] = []
        with open(path, encoding="utf-8") as fh:
            for line in fh:
                try:
                    row = json.loads(line)
                except ValueError:   # a line torn by a kill: that point runs again
                    self.torn += 1
                    continue
                if isinstance(row, dict) and row.get("worker_lost"):
                    self.lost += 1   # the worker died, not the point: it runs again
                    continue
                if isinstance(row, dict) and row.get("overrides") in keys:
                    # the point's number in this study (values added to an axis renumber the grid)
                    if row.get("point") != keys[row["overrides"]]:
                        row = {**row, "point": keys[row["overrides"]]}
                        self.renumbered += 1
                    self._good_lines.append(json.dumps(row, default=float) + "\n")
                    yield row
                else:
                    self._good_lines.append(line if line.endswith("\n") else line + "\n")

    @property
    def done_keys(self) -> set[str]:
        return {r["overrides"] for r in self.rows}

    def _column_order(self, rows: list[dict]) -> list[str]:
        head = ["point", *self.study.columns, "status", "within_bounds", "reason", "violations", "wall_s", "exit",
                "cycles", "speed_x_realtime", "metric_error"]
        tail = ["recording", "overrides"]
        cols = [c for c in head]
        for r in rows:
            for k in r:
                if k not in cols and k not in tail:
                    cols.append(k)
        return cols + tail

    def _rewrite_csv(self) -> None:
        self.columns = self._column_order(self.rows)
        tmp = self.dir / (CSV_FILE + ".tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=self.columns, extrasaction="ignore")
            w.writeheader()
            for r in sorted(self.rows, key=lambda r: r["point"]):
                w.writerow(_csv_row(r))
        os.replace(tmp, self.dir / CSV_FILE)

    def add(self, row: dict) -> None:
        self.rows.append(row)
        self._journal.write(json.dumps(row, default=float) + "\n")
        self._journal.flush()
        os.fsync(self._journal.fileno())
        if set(row) - set(self.columns):
            self._rewrite_csv()
        else:
            with open(self.dir / CSV_FILE, "a", newline="", encoding="utf-8") as fh:
                csv.DictWriter(fh, fieldnames=self.columns, extrasaction="ignore").writerow(_csv_row(row))

    def close(self) -> list[str]:
        """Sorted CSV, Parquet and the worst cases; warnings (as lines) about what could not be written."""
        self._journal.close()
        self._rewrite_csv()
        notes = []
        try:
            write_parquet(self.dir / PARQUET_FILE, self.ordered_rows(), self.columns)
        except ImportError:
            notes.append(f"{PARQUET_FILE} not written: it needs pyarrow (pip install 'hybrid-hil[sweep]')")
        worst = worst_cases(self.rows, metric_columns(self.rows, self.study))
        with open(self.dir / WORST_FILE, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["metric", "worst", "direction", "point", *self.study.columns])
            for m, (v, direction, r) in worst.items():
                w.writerow([m, repr(v), direction, r["point"], *[r.get(c, "") for c in self.study.columns]])
        return notes

    def ordered_rows(self) -> list[dict]:
        return sorted(self.rows, key=lambda r: r["point"])


def _csv_row(row: dict) -> dict:
    return {k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()}


def write_parquet(path: Path, rows: list[dict], columns: list[str]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    data = {}
    for c in columns:
        values = [r.get(c) for r in rows]
        try:
            data[c] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):   # a column of mixed types: as text
            data[c] = pa.array([None if v is None else str(v) for v in values])
    pq.write_table(pa.table(data), path)


def read_rows(out_dir: Path) -> list[dict]:
    """The rows of a study folder (from its journal), for --plot and tests."""
    path = out_dir / JOURNAL
    if not path.is_file():
        raise StudyError(f"{out_dir}: no study results here (no {JOURNAL})")
    rows: dict[str, dict] = {}
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            try:
                row = json.loads(line)
            except ValueError:
                continue
            if isinstance(row, dict) and "point" in row:
                rows[row.get("overrides", str(row["point"]))] = row   # a point run again: its last row
    return sorted(rows.values(), key=lambda r: r["point"])


def metric_columns(rows: list[dict], study: Study | None) -> list[str]:
    skip = set(RESERVED) | {"exit"} | (set(study.columns) if study else set())
    cols: list[str] = []
    for r in rows:
        for k, v in r.items():
            if k not in skip and k not in cols and isinstance(v, (int, float)) and not isinstance(v, bool):
                cols.append(k)
    return cols


def lower_is_worse(metric: str) -> bool:
    return metric.endswith(_LOWER_IS_WORSE)


def worst_cases(rows: list[dict], metrics: list[str]) -> dict[str, tuple[float, str, dict]]:
    """metric -> (worst value, 'max' or 'min', its row), over the rows that ran."""
    out = {}
    for m in metrics:
        best = None
        low = lower_is_worse(m)
        for r in rows:
            v = r.get(m)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or math.isnan(v):
                continue
            if best is None or (v < best[0] if low else v > best[0]):
                best = (float(v), r)
        if best is not None:
            out[m] = (best[0], "min" if low else "max", best[1])
    return out


