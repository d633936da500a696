"""Grading a folder of submissions: one results.json each, a CSV gradebook, resumable, stoppable.

Each entry of the folder (a ``.py``, a ``.ipynb`` or a folder) is one submission, named by the
entry (without the extension).  A Gradescope export (``submission_metadata.yml`` beside
``submission_NNN/`` folders) gives each submission its students' names, ids and emails.  A
submission already graded (its results.json holds the same submission hash and the same
assignment fingerprint: spec, cases and references) is not graded again unless ``force``, so an
interrupted batch resumes where it stopped.  Ctrl-C stops the running gradings at once (their
processes are killed), writes the gradebook of what is done and says how to resume.
"""

from __future__ import annotations

import csv
import json
import signal
import sys
import threading
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any, TextIO

from ..errors import KinlabError, KinlabValueError
from .grader import grade_submission, grader_failure, write_results
from .sandbox import Sandbox
from .spec import Assignment
from .submission import read_submission

__all__ = [
    "BatchInterrupted",
    "GradescopeMetadataError",
    "find_submissions",
    "grade_batch",
    "read_gradescope_metadata",
    "write_gradebook",
]

METADATA = "submission_metadata.yml"


class BatchInterrupted(KinlabError, RuntimeError):
    """The batch was stopped (Ctrl-C); the message says what was done and how to resume."""


class GradescopeMetadataError(KinlabValueError):
    """A Gradescope export's ``submission_metadata.yml`` could not be read; the message names the file."""


def find_submissions(folder: Path) -> dict[str, Path]:
    """Submission id -> path, for each ``.py``, ``.ipynb`` or folder in ``folder``."""
    entries = sorted(p for p in folder.iterdir() if not p.name.startswith((".", "_")))
    entries = [p for p in entries if p.is_dir() or p.suffix in (".py", ".ipynb")]
    stems = [p.stem if p.is_file() else p.name for p in entries]
    return {(s if stems.count(s) == 1 else p.name): p for s, p in zip(stems, entries, strict=True)}


def read_gradescope_metadata(path: Path) -> dict[str, dict[str, str]]:
    """``submission_metadata.yml`` of a Gradescope export: submission id -> {student, sid, email}.

    Gradescope writes Ruby-style keys (``:submitters:``) and may tag values (``!ruby/object``);
    both are read as plain data.  Group submissions list every member, joined by "; ".
    """
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    def untagged(loader: Loader, suffix: str, node: yaml.Node) -> Any:
        if isinstance(node, yaml.MappingNode):
            return loader.construct_mapping(node, deep=True)
        if isinstance(node, yaml.SequenceNode):
            return loader.construct_sequence(node, deep=True)
        return loader.construct_scalar(node)

    Loader.add_multi_constructor("!", untagged)
    try:
        data = yaml.load(path.read_text(encoding="utf-8"), Loader=Loader) or {}
    except yaml.YAMLError as exc:
        raise GradescopeMetadataError(f"{path}: not readable as YAML: {exc}") from None
    if not isinstance(data, dict):
        raise GradescopeMetadataError(f"{path}: expected a mapping of submission ids, found {type(data).__name__}")

    def field(table: Any, name: str) -> Any:
        return table.get(f":{name}", table.get(name)) if isinstance(table, dict) else None

    out = {}
    for sub_id, entry in data.items():
        people = [p for p in field(entry, "submitters") or [] if isinstance(p, dict)]
        out[str(sub_id)] = {
            k: "; ".join(str(field(p, key) or "") for p in people)
            for k, key in (("student", "name"), ("sid", "sid"), ("email", "email"))
        }
    return out


def _finished(results_path: Path, submission: Path, assignment: Assignment, fingerprint: str) -> bool:
    try:
        old = json.loads(results_path.read_text())
        extra = old["extra_data"]
        if extra.get("status") != "graded" or extra.get("assignment_sha256") != fingerprint:
            return False
        expected = (assignment.template.name, assignment.notebook.name)
        return extra.get("sha256") == read_submission(submission, expected).sha256
    except Exception:  # unreadable, half-written or from another submission: grade again
        return False


class _Progress:
    """tqdm's bar (rate, ETA; terminals, notebooks and logs alike), with a line per submission above it."""

    def __init__(self, total: int, stream: TextIO) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=total, file=stream, unit="submission", dynamic_ncols=True, leave=True)
        self.lock = threading.Lock()
        self.seen: set[str] = set()

    def step(self, student: str, note: str) -> None:
        with self.lock:
            self.bar.write(f"{student}: {note}", file=self.bar.fp)
            self.bar.update(1)

    def say(self, line: str) -> None:
        """A line for the instructor above the bar (the log of the batch)."""
        with self.lock:
            self.bar.write(line, file=self.bar.fp)

    def close(self) -> None:
        self.bar.close()

    def notes(self, results: dict[str, Any]) -> None:
        """The grader's notes for the instructor, each once per batch (never in students' output)."""
        with self.lock:
            for note in results.get("extra_data", {}).get("instructor_notes", []):
                if note not in self.seen:
                    self.seen.add(note)
                    self.bar.write(note, file=self.bar.fp)


def grade_batch(
    folder: str | Path,
    assignment: Assignment,
    out: str | Path,
    *,
    jobs: int = 1,
    force: bool = False,
    stream: TextIO | None = None,
) -> Path:
    """Grade every submission in ``folder`` into ``out/ID/results.json``; returns the gradebook path.

    force   grade again what is already graded
    raises  BatchInterrupted on Ctrl-C, after writing the gradebook of what was done
    """
    folder, out = Path(folder), Path(out)
    subs = find_submissions(folder)
    people = read_gradescope_metadata(folder / METADATA) if (folder / METADATA).exists() else {}
    out.mkdir(parents=True, exist_ok=True)
    fingerprint = assignment.fingerprint
    progress = _Progress(len(subs), stream or sys.stderr)
    stop = threading.Event()

    def one(student: str, path: Path) -> None:
        target = out / student / "results.json"
        if not force and _finished(target, path, assignment, fingerprint):
            progress.step(student, "already graded")
        elif not stop.is_set():
            _grade_one(student, path, target, assignment, progress, stop)

    pool = ThreadPoolExecutor(max_workers=max(jobs, 1))
    pending = {pool.submit(one, s, p) for s, p in subs.items()}
    try:
        while pending:
            done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            for fut in done:
                fut.result()
    except KeyboardInterrupt:
        raise _interrupted(pool, stop, progress, out, assignment, subs, people) from None
    pool.shutdown()
    progress.close()
    return write_gradebook(out, assignment, list(subs), people)


def _grade_one(student: str, path: Path, target: Path, assignment: Assignment, progress: _Progress,
               stop: threading.Event) -> None:  # fmt: skip
    """Grade one submission into ``target`` (nothing is written once ``stop`` is set: killed half-way)."""
    # Each grading runs student code as a uid of its own (as root), so they cannot touch each
    # other.  The grader's own failure (not the student's: theirs are graded) is tried once
    # more before it is recorded, since a loaded machine can fail one start of a helper process.
    for attempt in (1, 2):
        try:
            results = grade_submission(path, assignment)
            break
        except Exception as exc:  # one broken submission (or grader bug) never stops the batch
            results = grader_failure(exc, assignment.max_score)
            if stop.is_set():  # it failed because the batch is being stopped: no second try
                return
            if attempt == 1:
                progress.say(f"{student}: the grader failed ({type(exc).__name__}: {exc}); trying once more")
    if stop.is_set():
        return
    write_results(results, target)
    progress.notes(results)
    progress.step(student, f"{results['score']:g} / {results['max_score']:g}")


def _interrupted(pool, stop, progress, out, assignment, subs, people) -> BatchInterrupted:
    """After Ctrl-C: stop the gradings at once, write the gradebook of what is done, say how to resume."""
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None  # a second Ctrl-C waits too
    try:
        stop.set()
        Sandbox.stop_all()
        pool.shutdown(wait=True, cancel_futures=True)
        progress.close()
        book = write_gradebook(out, assignment, list(subs), people)
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
    graded = sum((out / s / "results.json").exists() for s in subs)
    return BatchInterrupted(
        f"{graded} of {len(subs)} submissions have results; gradebook of those: {book}. "
        "Run the same command again to grade the rest (what is graded is kept)."
    )


def write_gradebook(
    out: Path, assignment: Assignment, students: list[str], people: dict[str, dict[str, str]] | None = None
) -> Path:
    """``out/gradebook.csv``: one row per submission: student, sid, email, id, a column per function,
    total, max and status (``missing`` where it has no results yet)."""
    names = list(assignment.functions)
    people = people or {}
    path = out / "gradebook.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["student", "sid", "email", "submission", *names, "total", "max_score", "status"])
        for student in students:
            res: dict[str, Any] = {}
            try:
                res = json.loads((out / student / "results.json").read_text())
            except (OSError, json.JSONDecodeError):
                pass
            extra = res.get("extra_data", {})
            per = extra.get("functions", {})
            who = people.get(student, {})
            w.writerow([who.get("student") or student, who.get("sid", ""), who.get("email", ""), student,
                        *[per.get(n, 0) for n in names], res.get("score", 0),
                        res.get("max_score", assignment.max_score), extra.get("status", "missing")])  # fmt: skip
    return path
