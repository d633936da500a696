"""Grading a folder of submissions: one results.json each, a CSV gradebook, resumable.

Each entry of the folder (a ``.py``, a ``.ipynb`` or a folder) is one student, named by the
entry (without the extension).  A submission already graded (its results.json holds the same
submission hash) is not graded again, so an interrupted batch resumes where it stopped.
"""

from __future__ import annotations

import csv
import json
import queue
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any, TextIO

from .grader import grade_submission, grader_failure, write_results
from .spec import Assignment
from .submission import read_submission

__all__ = ["find_submissions", "grade_batch", "write_gradebook"]


def find_submissions(folder: Path) -> dict[str, Path]:
    """Student id -> submission path, for each ``.py``, ``.ipynb`` or folder in ``folder``."""
    entries = sorted(p for p in folder.iterdir() if not p.name.startswith((".", "_")))
    entries = [p for p in entries if p.is_dir() or p.suffix in (".py", ".ipynb")]
    stems = [p.stem if p.is_file() else p.name for p in entries]
    return {(s if stems.count(s) == 1 else p.name): p for s, p in zip(stems, entries, strict=True)}


def _finished(results_path: Path, submission: Path, assignment: Assignment) -> bool:
    try:
        old = json.loads(results_path.read_text())
        extra = old["extra_data"]
        if extra.get("status") != "graded" or extra.get("assignment") != assignment.name:
            return False
        expected = (assignment.template.name, assignment.notebook.name)
        return extra.get("sha256") == read_submission(submission, expected).sha256
    except Exception:  # unreadable, half-written or from another submission: grade again
        return False


class _Progress:
    def __init__(self, total: int, stream: TextIO) -> None:
        self.total, self.done, self.stream, self.t0 = total, 0, stream, time.monotonic()
        self.lock = threading.Lock()
        self.tty = stream.isatty()

    def step(self, student: str, note: str) -> None:
        with self.lock:
            self.done += 1
            width = 30
            bar = "#" * round(width * self.done / max(self.total, 1))
            line = f"[{bar:<{width}}] {self.done}/{self.total} {time.monotonic() - self.t0:5.0f}s  {student}: {note}"
            self.stream.write(("\r\033[K" + line) if self.tty else line + "\n")
            if self.tty and self.done == self.total:
                self.stream.write("\n")
            self.stream.flush()


def grade_batch(
    folder: str | Path, assignment: Assignment, out: str | Path, *, jobs: int = 1, stream: TextIO | None = None
) -> Path:
    """Grade every submission in ``folder`` into ``out/STUDENT/results.json``; returns the gradebook path."""
    folder, out = Path(folder), Path(out)
    subs = find_submissions(folder)
    out.mkdir(parents=True, exist_ok=True)
    progress = _Progress(len(subs), stream or sys.stderr)
    slots: queue.Queue[int] = queue.Queue()
    for k in range(max(jobs, 1)):
        slots.put(k)

    def one(student: str, path: Path) -> None:
        target = out / student / "results.json"
        if _finished(target, path, assignment):
            progress.step(student, "already graded")
            return
        slot = slots.get()
        try:
            results = grade_submission(path, assignment, slot=slot)
        except Exception as exc:  # one broken submission (or grader bug) never stops the batch
            results = grader_failure(exc, assignment.max_score)
        finally:
            slots.put(slot)
        write_results(results, target)
        progress.step(student, f"{results['score']:g} / {results['max_score']:g}")

    with ThreadPoolExecutor(max_workers=max(jobs, 1)) as pool:
        for fut in as_completed([pool.submit(one, s, p) for s, p in subs.items()]):
            fut.result()
    return write_gradebook(out, assignment, list(subs))


def write_gradebook(out: Path, assignment: Assignment, students: list[str]) -> Path:
    """``out/gradebook.csv``: one row per student, a column per function, total, max and status."""
    names = list(assignment.functions)
    path = out / "gradebook.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["student", *names, "total", "max_score", "status"])
        for student in students:
            res: dict[str, Any] = {}
            try:
                res = json.loads((out / student / "results.json").read_text())
            except (OSError, json.JSONDecodeError):
                pass
            extra = res.get("extra_data", {})
            per = extra.get("functions", {})
            w.writerow([student, *[per.get(n, 0) for n in names], res.get("score", 0),
                        res.get("max_score", assignment.max_score), extra.get("status", "missing")])  # fmt: skip
    return path
