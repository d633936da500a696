"""The trust boundary: student code runs here, in a separate, limited, unprivileged process.

Everything about running untrusted code lives in this module:

* one child process per submission, in its own session: it runs the top-level code once and then
  every graded function (a fresh one takes over the functions after one whose process died).
  Children are forked by a small
  trusted *fork server* (started once per grading with ``python -B -E -s`` and a clean
  environment) that has imported numpy and kinlab but never runs student code, so a child starts
  in milliseconds and still begins from a state no submission has touched;
* limits set by the child on itself before any student code runs: address space
  (``RLIMIT_AS``), CPU seconds, no core dumps, file size, open files, and, when it drops to
  the sandbox user, a process count (fork bombs); no network (a seccomp filter refuses every
  socket but AF_UNIX); each case and the top-level code stop themselves at their own limits
  (:mod:`kinlab.grading.runner`), and the sums of those are enforced from outside;
* when the grader runs as root (Gradescope, CI), the fork server imports numpy, kinlab, the
  installed modules the submission's import statements name, the submodules those load lazily
  (``LAZY``) and those its attribute chains reach (``scipy.spatial`` after ``import scipy``):
  their files may be unreadable to the sandbox user (a Python under /root, said once to the
  instructor on stderr); the child reads its inputs, then drops to a
  uid of this grading only (``nobody``'s group, no others) before it runs the submission, so it
  cannot read the hidden cases, the reference outputs or the solution (root-only) and cannot
  write the results file; the grader checks those permissions before grading;
* the child gets only the inputs of the cases it grades, and hands back plain data
  (JSON and ``.npz`` read with ``allow_pickle=False``, opened without following links, only
  regular files owned by the sandbox user, size capped packed and unpacked), which the grader
  compares in its own process: nothing the child does to numpy, to kinlab or to its own
  interpreter reaches the grader;
* what it prints goes to a stream that keeps the first ``output_kb`` and drops the rest (printing
  never fails, so it never costs points); when it ends (or is killed), every process
  it started is killed too (as root by its uid, which is this grading's alone, else by a
  per-grading token in their environment) and reaped by the fork server (a child subreaper), so
  nothing outlives the grading.  The files exchanged are named in :mod:`kinlab.grading.protocol`.
"""

from __future__ import annotations

import ast
import ctypes
import dataclasses
import errno
import io
import json
import os
import platform
import pwd
import resource
import secrets
import select
import shutil
import signal
import socket
import stat
import subprocess
import sys
import sysconfig
import tempfile
import threading
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import kinlab

from ..errors import KinlabError
from .messages import say
from .protocol import DONE, IMPORTED, JOBS, OUTPUT, READY, Job, job_folder
from .spec import default

__all__ = ["ChildResult", "Limits", "Sandbox", "SandboxError"]

SANDBOX_USER = "nobody"
# Imported once by the fork server, so students can use them even where the sandbox user cannot
# read Python's own files (unittest: numpy < 2 pulls it in lazily through numpy.testing).
PRELOAD = [
    "numpy", "numpy.linalg", "numpy.random", "scipy.sparse", "kinlab", "kinlab.notebook.viz", "kinlab.grading.runner",
    "math", "cmath", "copy", "functools", "itertools", "collections", "json", "random", "typing",
    "dataclasses", "warnings", "numbers", "time", "fractions", "decimal", "statistics", "operator", "unittest",
]  # fmt: skip
# Submodules that a package imports only when first used (not when it is imported): where the sandbox
# user cannot read the package's files, such an import would fail in the child, so the fork server
# loads them with the package.  (Lazy *attribute* access in the submission itself, such as
# ``scipy.spatial.transform.Rotation`` after ``import scipy``, is found in its code: see attribute_modules.)
LAZY = {
    "matplotlib": ["matplotlib.pyplot", "matplotlib.backends.backend_agg"],  # the backend MPLBACKEND=Agg picks
    "scipy": ["scipy.spatial.transform", "scipy.optimize", "scipy.linalg", "scipy.interpolate",
              "scipy.linalg._matfuncs_inv_ssq", "scipy.linalg._matfuncs_sqrtm"],  # logm, sqrtm: imported in calls
}  # fmt: skip
ALLOWED = ["kinlab.rigs.demo.demo_rig", "kinlab.rigs.files.read_rig"]  # entry points students may call anywhere
_FILE_LIMIT = 32 << 20  # bytes per file the child writes (its output included)
_READ_LIMIT = 64 << 20
_BOOT_SECONDS = 30.0  # interpreter + numpy + kinlab start-up, before any student code
_TOKEN = "KINLAB_SANDBOX_TOKEN"
_CUT_NOTE = " cut) ...\n"  # ends the output when some of it was dropped
_UIDS = range(61000, 65000)  # as root, each grading runs student code as a uid of its own from these


class SandboxError(KinlabError, RuntimeError):
    """The sandbox itself could not run (not the student's fault): the grader fails."""


@dataclass(frozen=True)
class Limits:
    """The limits of one child; the defaults are those of assignment.toml (:data:`kinlab.grading.spec.KEYS`)."""

    wall: float = default("time_limit")  # wall-clock seconds per case (a guard: cpu is the limit)
    import_wall: float = default("import_time_limit")  # seconds for the submission's top-level code
    cpu: float = default("time_limit")  # CPU seconds per case (the process and its threads)
    memory_mb: int = default("memory_limit_mb")  # address space
    output_kb: int = default("output_limit_kb")  # captured output kept


@dataclass(frozen=True)
class _Totals:
    """The limits of one job as a whole, from its per-case :class:`Limits`."""

    wall: float
    cpu: float


def _job_totals(job: Job, limits: Limits) -> _Totals:
    """Each case stops itself at its own limits; the job's are the sum, past which it is killed."""
    runs = max(len(job.cases) * (2 if job.calls and job.cascade else 1), 1)
    return _Totals(limits.wall * runs + _GRACE, limits.cpu * runs)


_GRACE = 5.0  # seconds past the child's own alarms before it is killed from outside


@dataclass
class ChildResult:
    """What came back from one child: its files (plain data), its output and why it stopped."""

    stopped: str | None  # None when the child finished; else a sentence for the feedback
    phase: str  # "boot", "import" or "run": where it was when it stopped
    files: dict[str, Any] = field(default_factory=dict)  # name -> dict (JSON) or {name: array}
    output: str = ""
    seconds: float = 0.0
    output_cut: bool = False  # whether output was dropped (beyond output_kb)


_LIVE: set[Sandbox] = set()  # sandboxes in use, so an interrupted batch can stop them all
_LIVE_LOCK = threading.Lock()


class Sandbox:
    """Runs jobs in child processes; one instance per grading, with a private temporary folder."""

    def __init__(self) -> None:
        """As root, the grading claims a uid of its own (concurrent gradings cannot touch each other)."""
        self.uid = self.gid = None
        self.who = pwd.getpwuid(os.geteuid()).pw_name
        if os.geteuid() == 0:
            try:
                user = pwd.getpwnam(SANDBOX_USER)
            except KeyError:
                raise SandboxError(
                    f"running as root but there is no user {SANDBOX_USER!r} to run student code as; "
                    f"create it (useradd --system {SANDBOX_USER}) or run the grader as an ordinary user"
                ) from None
            self.uid, self._uid_lock = _claim_uid()
            self.gid, self.who = user.pw_gid, f"the sandbox user (uid {self.uid})"
        self.base = Path(tempfile.mkdtemp(prefix="kinlab-grade-"))
        os.chmod(self.base, 0o711)  # the child may pass through to its own folder, not list others
        self._server: subprocess.Popen | None = None
        self._buf = b""
        self._token = secrets.token_hex(16)
        self.imports: list[str] = []  # what the submission imports (set by the first run)
        self.attributes: list[str] = []  # dotted attribute chains on those (lazily loaded submodules)
        self.import_failures: dict[str, str] = {}  # of those, what the fork server could not load
        self.stopped = False
        self._child: int | None = None
        with _LIVE_LOCK:
            _LIVE.add(self)

    @staticmethod
    def stop_all() -> None:
        """Stop every sandbox in use (Ctrl-C in a batch): kill their processes by PID, refuse new runs."""
        with _LIVE_LOCK:
            live = list(_LIVE)
        for sb in live:
            sb.stopped = True
            for pid in (sb._child, sb._server.pid if sb._server else None):
                if pid is not None:
                    _kill_group(pid)
            _kill_all(sb._token, keep=None)

    def __enter__(self) -> Sandbox:
        return self

    def __exit__(self, *exc: object) -> None:
        with _LIVE_LOCK:
            _LIVE.discard(self)
        try:
            self._exit()
        finally:
            if self.uid is not None:
                _kill_uid(self.uid)
                os.close(self._uid_lock)  # the uid is free for another grading

    def _exit(self) -> None:
        if self._server is not None:
            _kill_all(self._token, keep=self._server.pid)
            try:  # let the server reap what was killed, then stop it
                self._server.stdin.write(json.dumps({"quit": True}) + "\n")
                self._server.stdin.close()
                self._server.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired):
                _kill_group(self._server.pid)
                self._server.wait()
        _kill_all(self._token, keep=None)
        shutil.rmtree(self.base, ignore_errors=True)

    # ------------------------------------------------------------------ what is protected
    def protection_report(self, protected: list[Path]) -> tuple[str, list[str]]:
        """A sentence on what the sandbox protects, and problems with protected paths (as root)."""
        if self.uid is None:
            return (
                f"Sandbox: not running as root, so student code runs as {self.who!r} (you): each function runs in "
                "its own process with time, memory and output limits, and results come back as plain data, "
                "but student code CAN read the hidden cases, the reference outputs and the solution, and can "
                "write any file you can. Grade as root (as Gradescope does) for full protection.",
                [],
            )
        problems = []
        for root in protected:
            for path in [root, *root.rglob("*")]:
                mode = path.lstat().st_mode
                if mode & 0o007 or path.stat().st_uid != 0:
                    problems.append(f"{path} (mode {stat.filemode(mode)})")
        return (
            "Sandbox: running as root; student code runs as a uid of each grading's own (one of "
            f"{_UIDS.start}-{_UIDS.stop - 1}, {SANDBOX_USER}'s group, no others), in a process of its own "
            "(one per submission, a fresh one after a crash), with time, memory, process and output limits and "
            "no network; it cannot read the hidden cases, reference outputs or solution (root-only), nor write "
            "the results, and nothing it starts outlives its grading.",
            problems,
        )

    def import_note(self) -> str | None:
        """For the instructor: modules the submission imports that the sandbox user cannot load."""
        if self.uid is None or not self.import_failures:
            return None
        blocked = _closed_python()
        failed = "; ".join(f"{k}: {v}" for k, v in sorted(self.import_failures.items()))
        fix = f"`chmod o+rx {blocked}`, or " if blocked else ""
        return (
            f"Note for the instructor: the submission imports modules the grader has but could not load "
            f"for the sandbox user ({failed}); {fix}install them where {self.who} can read them."
        )

    def closed_note(self) -> str | None:
        """For the instructor, when the sandbox user cannot read this Python's own files (None when it can)."""
        blocked = _closed_python() if self.uid is not None else None
        if blocked is None:
            return None
        mode = stat.filemode(blocked.stat().st_mode)
        return (
            f"Note for the instructor: {blocked} is closed to the sandbox user (mode {mode}), so student code can "
            "import only what the grader loads before it drops privileges (numpy, kinlab, common standard "
            "modules, the installed modules the submission's import statements name and the submodules they "
            f"load lazily); `chmod o+rx {blocked}` opens the rest."
        )

    # ------------------------------------------------------------------ running one job
    def run(
        self, job: Job, cases: dict[str, dict[str, np.ndarray]], chunks: list[dict[str, Any]], limits: Limits
    ) -> ChildResult:
        """Run one ``job`` on ``cases`` in a fresh child: :meth:`run_many` of one job."""
        return self.run_many([job], cases, chunks, [limits])[0]

    def run_many(
        self,
        jobs: list[Job],
        cases: dict[str, dict[str, np.ndarray]],
        chunks: list[dict[str, Any]],
        limits: list[Limits],
    ) -> list[ChildResult]:
        """Run ``jobs`` (see :func:`kinlab.grading.runner.run_jobs`) in one fresh child, the
        submission's top-level code once, each job with its ``limits``.

        returns  a result per job that the child reached, in order: when it stopped in job ``k``
                 (a crash, a kill), the list ends with ``k``'s result (the jobs after it can be run
                 again in a fresh child); when the top-level code stopped it, every job gets that
        """
        if self.stopped:
            raise SandboxError("the grading was stopped")
        work = Path(tempfile.mkdtemp(dir=self.base))
        os.chmod(work, 0o711)
        out = work / "out"
        out.mkdir(mode=0o700)
        totals = [_job_totals(job, lim) for job, lim in zip(jobs, limits, strict=True)]
        import_wall = limits[0].import_wall
        # Each case stops itself at its own limits (runner.call_case); the process's limits are only
        # the sum of all of them, against code that never returns to Python (a long C call).
        cpu = sum(t.cpu for t in totals) + import_wall
        jobs = [
            dataclasses.replace(job, allowed=ALLOWED, memory_mb=lim.memory_mb, cpu=cpu, output_kb=lim.output_kb,
                                case_cpu=lim.cpu, case_wall=lim.wall, import_wall=import_wall,
                                user=None if self.uid is None else [self.uid, self.gid])
            for job, lim in zip(jobs, limits, strict=True)
        ]  # fmt: skip
        (work / JOBS).write_text(json.dumps([job.to_json() for job in jobs]))
        (work / "chunks.json").write_text(json.dumps(chunks))
        np.savez(work / "inputs.npz", **{f"{k}::{n}": a for k, arrays in cases.items() for n, a in arrays.items()})
        for p in (JOBS, "chunks.json", "inputs.npz"):
            os.chmod(work / p, 0o600)  # read by the child before it drops to the sandbox user
        if self.uid is not None:
            os.chown(out, self.uid, self.gid)
        env = {
            "PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": str(out), "TMPDIR": str(out), "LANG": "C.UTF-8",
            "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
            "NUMEXPR_NUM_THREADS": "1", "MPLBACKEND": "Agg", _TOKEN: self._token,
            # matplotlib's font cache, built once by the fork server where it can write
            "MPLCONFIGDIR": os.environ.get("MPLCONFIGDIR", str(Path.home() / ".config" / "matplotlib")),
        }  # fmt: skip
        (work / "log").touch(mode=0o600)
        t0 = time.monotonic()
        if not self.imports:
            self.imports = submission_imports(chunks)
            self.attributes = attribute_modules(chunks)
        server = self._fork_server(env)
        server.stdin.write(json.dumps({"work": str(work), "out": str(out), "env": env}) + "\n")
        server.stdin.flush()
        pid = self._child = self._read_message(t0 + _BOOT_SECONDS).get("pid")
        if self.stopped:
            raise SandboxError("the grading was stopped")
        if pid is None:
            raise SandboxError(f"the sandbox's fork server did not start a child:\n{_server_log(self.base)}")
        stopped, phase, reached = self._wait(pid, out, import_wall, totals, limits[0].memory_mb, t0)
        _kill_all(self._token, keep=server.pid)
        if self.uid is not None:  # what shed the token (setsid, an empty environment) still has the uid
            _kill_uid(self.uid)
        kb = limits[0].output_kb
        top = _truncate(_read_capped(work / "log", None, kb * 1024 + 4096), kb * 1024)
        seconds = time.monotonic() - t0
        common = self._collect(out)
        results = []
        for k in range(len(jobs) if phase == "import" else min(reached + 1, len(jobs))):
            folder = out / job_folder(k)
            files = {**common, **self._collect(folder)}
            done = DONE in files or (stopped is None and phase == "run")
            printed = _truncate(_read_capped(folder / OUTPUT, self.uid, kb * 1024 + 4096), kb * 1024)
            cut = top.endswith(_CUT_NOTE) or printed.endswith(_CUT_NOTE)
            results.append(ChildResult(None if done else stopped, phase, files, top + printed, seconds, cut))
        shutil.rmtree(work, ignore_errors=True)
        if phase == "boot":
            raise SandboxError(f"the student process could not start (before any student code ran): {stopped}\n{top}")
        return results

    def _read_message(self, until: float) -> dict[str, Any]:
        """One JSON line from the fork server, ``{}`` if none came by ``until``, ``{"eof": True}`` if it died."""
        fd = self._server.stdout.fileno()
        while b"\n" not in self._buf:
            ready, _, _ = select.select([fd], [], [], max(until - time.monotonic(), 0))
            if not ready:
                return {}
            chunk = os.read(fd, 4096)
            if not chunk:
                return {"eof": True}
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return json.loads(line)

    def _fork_server(self, env: dict[str, str]) -> subprocess.Popen:
        """The fork server, started on first use (again if a child managed to kill it)."""
        if self._server is not None and self._server.poll() is None:
            return self._server
        boot = (
            f"import sys; sys.path.insert(0, {str(Path(kinlab.__file__).resolve().parents[1])!r}); "
            "from kinlab.grading.sandbox import _server_main; _server_main()"
        )
        with open(self.base / "server.log", "wb") as log:
            self._server = subprocess.Popen(
                [sys.executable, "-B", "-E", "-s", "-c", boot, json.dumps(PRELOAD), json.dumps(self.imports),
                 json.dumps(self.attributes)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, text=True, bufsize=0,
                cwd=self.base, env=env, start_new_session=True, close_fds=True,
            )  # fmt: skip
        self._buf = b""
        hello = self._read_message(time.monotonic() + _BOOT_SECONDS)
        if "failed" not in hello:
            raise SandboxError(f"the sandbox's fork server did not start:\n{_server_log(self.base)}")
        self.import_failures = hello["failed"]
        return self._server

    def _wait(
        self, pid: int, out: Path, import_wall: float, totals: list[_Totals], memory_mb: int, t0: float
    ) -> tuple[str | None, str, int]:
        """Wait through the phases boot -> import -> run, and in the run through each job, each
        with its own deadline; returns why it stopped (None: it finished), the phase and the job
        it was in (``len(totals)`` when all were done)."""
        phase, deadline, job = "boot", t0 + _BOOT_SECONDS, 0
        while True:
            msg = self._read_message(time.monotonic() + 0.01)
            rc = msg.get("rc")
            if phase == "boot" and (out / READY).exists():
                phase, deadline = "import", time.monotonic() + import_wall + _GRACE  # past the child's own alarm
            if phase == "import" and (out / IMPORTED).exists():
                phase, deadline = "run", time.monotonic() + totals[0].wall
            while phase == "run" and job < len(totals) and (out / job_folder(job) / DONE).exists():
                job += 1
                deadline = time.monotonic() + (totals[job].wall if job < len(totals) else _GRACE)
            if self.stopped:
                return say("stop_interrupted"), phase, job
            if msg.get("eof"):
                return say("stop_server_died"), phase, job
            if rc is not None:
                if rc == 0 and phase == "run":
                    return None, phase, job
                return _exit_reason(rc, sum(t.cpu for t in totals) + import_wall, memory_mb), phase, job
            if time.monotonic() > deadline:
                _kill_group(pid)
                self._read_message(time.monotonic() + 10)  # the server's note of the exit status
                limit = {"boot": _BOOT_SECONDS, "import": import_wall}.get(phase)
                limit = limit if limit is not None else totals[min(job, len(totals) - 1)].wall - _GRACE
                return say("stop_wall", limit=limit), phase, job

    def _collect(self, out: Path) -> dict[str, Any]:
        """The child's result files, as plain data; anything odd (links, huge, not ours) is ignored."""
        files: dict[str, Any] = {}
        uid = self.uid
        try:
            names = os.listdir(out)
        except OSError:
            return files
        for name in names:
            if not name.endswith((".json", ".npz")):
                continue
            data = _read_capped(out / name, uid, _READ_LIMIT)
            if data is None:
                continue
            try:
                if name.endswith(".json"):
                    files[name] = json.loads(data)
                else:
                    with zipfile.ZipFile(io.BytesIO(data)) as zf:  # no zip bombs: cap the unpacked size
                        if sum(i.file_size for i in zf.infolist()) > _READ_LIMIT:
                            continue
                    with np.load(io.BytesIO(data), allow_pickle=False) as npz:
                        files[name] = {k: npz[k] for k in npz.files}
            except Exception:  # a malformed file counts as a missing one
                continue
        return files


# ---------------------------------------------------------------------- parent-side helpers
def submission_imports(chunks: list[dict[str, Any]]) -> list[str]:
    """Dotted module names the submission's import statements name (anywhere in its code).

    ``from a.b import c`` gives ``a.b`` and ``a.b.c`` (``c`` may be a submodule); relative
    imports are left out.  Chunks that do not parse are skipped (they fail in the child anyway).
    """
    names: dict[str, None] = {}
    for chunk in chunks:
        try:
            tree = ast.parse(chunk["source"])
        except (SyntaxError, ValueError):
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update((a.name, None) for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names[node.module] = None
                names.update((f"{node.module}.{a.name}", None) for a in node.names if a.name != "*")
    return list(names)


def attribute_modules(chunks: list[dict[str, Any]]) -> list[str]:
    """Dotted attribute chains on imported names, as modules they may be: ``sp.linalg.expm`` after
    ``import scipy as sp`` gives ``scipy.linalg.expm`` (the fork server loads its longest module prefix).

    Packages such as scipy load a submodule when its attribute is first read; where the sandbox user
    cannot read the package, that must happen in the fork server, before the child drops privileges.
    """
    trees = []
    for chunk in chunks:
        try:
            trees.append(ast.parse(chunk["source"]))
        except (SyntaxError, ValueError):
            continue
    alias: dict[str, str] = {}  # local name -> the module (or module attribute) it is bound to
    for node in (n for tree in trees for n in ast.walk(tree)):
        if isinstance(node, ast.Import):
            for a in node.names:
                alias[a.asname or a.name.partition(".")[0]] = a.name if a.asname else a.name.partition(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            alias.update((a.asname or a.name, f"{node.module}.{a.name}") for a in node.names if a.name != "*")
    chains: dict[str, None] = {}
    for node in (n for tree in trees for n in ast.walk(tree)):
        parts = []
        while isinstance(node, ast.Attribute):
            parts.append(node.attr)
            node = node.value
        if parts and isinstance(node, ast.Name) and node.id in alias:
            chains[".".join([alias[node.id], *reversed(parts)])] = None
    return [c for c in chains if not any(d.startswith(c + ".") for d in chains)]  # the longest chains only


def _closed_python() -> Path | None:
    """The first folder closed to others on the way to this Python's files (its venv or its base), or None."""
    return next(filter(None, map(_first_closed_dir, {Path(sys.base_prefix), Path(sys.prefix)})), None)


def _first_closed_dir(path: Path) -> Path | None:
    """The first folder on the way to ``path`` that others cannot enter, or None."""
    for p in [*reversed(path.parents), path]:
        try:
            if not p.stat().st_mode & 0o001:
                return p
        except OSError:
            return p
    return None


def _read_capped(path: Path, uid: int | None, limit: int) -> bytes | None:
    """A regular file's bytes, not following links, at most ``limit`` (None if refused)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:
        return None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1 or (uid is not None and st.st_uid != uid):
            return None
        if st.st_size > limit:
            return fh.read(limit) if path.name in ("log", OUTPUT) else None  # output: what fits is kept
        return fh.read(limit)


def _truncate(data: bytes | None, limit: int) -> str:
    """The first ``limit`` characters of the output (the child already dropped the rest)."""
    if not data:
        return ""
    text = data.decode("utf-8", errors="replace")
    if len(text) <= limit + 200:  # room for the child's own note of what it dropped
        return text
    return f"{text[:limit]}\n... (more output{_CUT_NOTE}"


def _exit_reason(rc: int, cpu: float, memory_mb: int) -> str:
    if rc < 0:
        sig = -rc
        if sig == signal.SIGXCPU:
            return say("stop_cpu", limit=cpu)
        if sig == signal.SIGSEGV:
            return say("stop_segfault")
        if sig == signal.SIGKILL:
            return say("stop_killed", memory_mb=memory_mb)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = f"signal {sig}"
        return say("stop_signal", signal=name)
    return say("stop_exit", status=rc)


def _kill_group(pid: int) -> None:
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _kill_all(token: str, keep: int | None) -> None:
    """Kill every process that carries this grading's token (children, their children), but ``keep``."""
    needle = f"{_TOKEN}={token}".encode()
    for _ in range(5):
        found = False
        for entry in os.listdir("/proc") if os.path.isdir("/proc") else []:
            if not entry.isdigit() or int(entry) == keep:
                continue
            try:
                with open(f"/proc/{entry}/environ", "rb") as fh:
                    env = fh.read()
            except OSError:
                continue
            if needle in env.split(b"\0"):
                found = True
                try:
                    os.kill(int(entry), signal.SIGKILL)
                except OSError:
                    pass
        if not found:
            return
        time.sleep(0.01)


def _uid_taken(uid: int) -> bool:
    try:
        pwd.getpwuid(uid)
    except KeyError:
        return False
    return True


def _claim_uid() -> tuple[int, int]:
    """A uid no user has and no other grading holds, with the open lock that holds it (as root).

    Student code cannot shed its uid, so killing every process of that uid after each function
    kills everything it started, however it detached (setsid, double fork, exec with an empty
    environment).  The lock (``flock`` on a root-owned file) is released when the grading ends or
    its process dies, so a crashed grading never keeps its uid.
    """
    import fcntl

    lock_dir = Path(tempfile.gettempdir()) / "kinlab-sandbox-uids"
    lock_dir.mkdir(mode=0o700, exist_ok=True)
    start = secrets.randbelow(len(_UIDS))
    for k in range(len(_UIDS)):
        uid = _UIDS[(start + k) % len(_UIDS)]
        if _uid_taken(uid):
            continue
        fd = os.open(lock_dir / str(uid), os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _kill_uid(uid)  # leftovers of a grading that died without cleaning up
        return uid, fd
    raise SandboxError(f"no free uid in {_UIDS.start}..{_UIDS.stop - 1} to run student code as")


def _kill_uid(uid: int) -> None:
    """Kill every process running as ``uid`` (the grading's own sandbox uid), until none is left."""
    for _ in range(50):
        found = False
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                if os.stat(f"/proc/{entry}").st_uid != uid:
                    continue
                with open(f"/proc/{entry}/stat", "rb") as fh:
                    if fh.read().rpartition(b")")[2].split()[0] == b"Z":
                        continue  # dead already: its parent (the fork server, a subreaper) reaps it
                found = True
                os.kill(int(entry), signal.SIGKILL)
            except (OSError, IndexError):
                continue
        if not found:
            return
        time.sleep(0.01)


def _server_log(base: Path) -> str:
    return _truncate(_read_capped(base / "server.log", None, 1 << 20), 8192)


# ---------------------------------------------------------------------- the child
def _server_main() -> None:
    """The fork server: preload, then for each request fork a child that runs :func:`_child_main`.

    It runs no student code itself: every child starts from this clean, preloaded state.  Its first
    line on stdout says which of the submission's imports it could not load.
    """
    import contextlib

    sys.path[:] = [p for p in sys.path if p not in ("", ".")]  # the cwd holds children's folders
    with contextlib.redirect_stdout(sys.stderr):  # stdout is the grader's pipe: no module may print there
        for name in json.loads(sys.argv[1]):
            _preload(name)
        imports = json.loads(sys.argv[2])
        failed = {name: why for name in imports if (why := _preload(name, installed_only=True))}
        loaded = {name.partition(".")[0] for name in imports} & set(sys.modules)
        for name in [n for top in sorted(loaded) for n in LAZY.get(top, [])]:
            _preload(name, installed_only=True)  # quietly: a lazy submodule the grader lacks is the student's error
        for chain in json.loads(sys.argv[3]):
            if chain.partition(".")[0] in loaded:
                _preload_chain(chain)
    print(json.dumps({"failed": failed}), flush=True)
    try:  # orphaned descendants of a child become ours, so they can be reaped (no zombies left)
        ctypes.CDLL(None).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER
    except (OSError, AttributeError):
        pass
    for line in sys.stdin:
        req = json.loads(line)
        _reap_zombies()
        if req.get("quit"):
            break
        sys.stdout.flush()
        pid = os.fork()
        if pid == 0:
            try:
                os.setsid()
                log = os.open(Path(req["work"]) / "log", os.O_WRONLY | os.O_APPEND)
                null = os.open(os.devnull, os.O_RDONLY)
                os.dup2(null, 0)
                os.dup2(log, 1)
                os.dup2(log, 2)
                os.close(log)
                os.close(null)
                # Python-level streams on the new descriptors (the server's pipes are gone).
                sys.stdin = open(0, closefd=False)
                sys.stdout = open(1, "w", closefd=False)
                sys.stderr = open(2, "w", closefd=False)
                os.chdir(req["out"])
                os.environ.clear()
                os.environ.update(req["env"])
                _child_main(req["work"])
            except BaseException:
                import traceback

                traceback.print_exc()
            finally:
                os._exit(70)
        print(json.dumps({"pid": pid}), flush=True)
        _, status = os.waitpid(pid, 0)
        print(json.dumps({"rc": os.waitstatus_to_exitcode(status)}), flush=True)


_NEVER = {"antigravity", "this", "__hello__", "__phello__"}  # modules that act when imported


def _preload(name: str, installed_only: bool = False) -> str | None:
    """Import ``name`` in the fork server; None when loaded (or not worth reporting), else why not.

    installed_only  (the submission's own imports) only modules installed with this Python or kinlab,
                    never one found in a working folder (that could be a file a student wrote)
    """
    import importlib
    import importlib.util

    top = name.partition(".")[0]
    if installed_only:
        try:
            spec = importlib.util.find_spec(top)
        except (ImportError, ValueError):
            return None
        if spec is None or top in _NEVER or not _installed(spec):
            return None  # unknown here: the student's own error when the child imports it
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as exc:
        # `from a import b` where b is an attribute, not a submodule: nothing to report
        return None if exc.name == name or not installed_only else f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # a library that fails to import as the grader: the instructor must know
        return f"{type(exc).__name__}: {exc}" if installed_only else None
    return None


def _preload_chain(chain: str) -> None:
    """Import the longest prefix of ``chain`` that names a module (``scipy.linalg`` of ``scipy.linalg.expm``)."""
    import importlib.util

    parts = chain.split(".")
    for k in range(2, len(parts) + 1):
        try:
            if importlib.util.find_spec(".".join(parts[:k])) is None:  # an attribute, not a submodule
                return
        except (ImportError, ValueError):
            return
        _preload(".".join(parts[:k]), installed_only=True)


def _installed(spec: Any) -> bool:
    """Whether a module spec lies in this Python's library folders (or is kinlab itself)."""
    import site

    if spec.origin in ("built-in", "frozen") or spec.name == "kinlab":
        return True
    roots = [p for k, p in sysconfig.get_paths().items() if k.endswith(("stdlib", "lib"))] + site.getsitepackages()
    roots = {Path(p).resolve() for p in roots}
    places = [spec.origin] if spec.origin else list(spec.submodule_search_locations or [])
    return bool(places) and all(any(Path(p).resolve().is_relative_to(r) for r in roots) for p in places)


def _reap_zombies(patience: float = 1.0) -> None:
    """Collect the exit status of every finished descendant (killed leftovers of the last job)."""
    until = time.monotonic() + patience
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            if time.monotonic() > until:
                return
            time.sleep(0.005)


class _CappedStream(io.TextIOBase):
    """stdout and stderr of the student process: the first ``limit`` characters are written to
    ``fd``, the rest counted and dropped, so printing never fails (no "File too large")."""

    def __init__(self, fd: int, limit: int) -> None:
        self.fd, self.room, self.dropped = fd, limit, 0

    def write(self, text: str) -> int:
        keep, rest = text[: self.room], len(text) - min(len(text), self.room)
        if keep:
            self.room -= len(keep)
            data = keep.encode("utf-8", errors="replace")
            while data:
                data = data[os.write(self.fd, data) :]
        self.dropped += rest
        return len(text)

    def writable(self) -> bool:
        return True

    def fileno(self) -> int:
        return self.fd

    def close_note(self) -> None:
        if self.dropped:
            self.room = 200
            self.write(f"\n... ({self.dropped} characters of output{_CUT_NOTE}")


# seccomp: (audit arch, socket(), io_uring_setup()) numbers of the machines Gradescope and laptops run
_SYSCALLS = {"x86_64": (0xC000003E, 41, 425), "aarch64": (0xC00000B7, 198, 425)}


def _cut_network() -> None:
    """Refuse ``socket()`` for every address family but AF_UNIX, in this process and all it starts.

    A seccomp filter, installed with ``prctl`` through ctypes: it needs no privilege (only
    ``no_new_privs``), works in containers, and needs nothing installed: libseccomp's Python
    bindings come from Debian's ``python3-seccomp``, not from a plain pip install in the
    Gradescope bundle's venv, so the ten instructions of classic BPF are written here.  Pipes and
    AF_UNIX sockets (multiprocessing) still work; io_uring (which can open sockets too), the x32
    ABI and other architectures' system calls are refused.  The refusal is EACCES, which Python's
    ``socket.socket`` reports in a sentence the student understands.
    """
    numbers = _SYSCALLS.get(platform.machine())
    if numbers is None:  # an architecture without a table here: no filter rather than a wrong one
        print(f"kinlab sandbox: no seccomp table for {platform.machine()}; network not cut", file=sys.stderr)
        return
    arch, nr_socket, nr_io_uring = numbers
    ld, jeq, jge, ret = 0x20, 0x15, 0x35, 0x06  # BPF_LD|W|ABS, BPF_JMP|JEQ|K, BPF_JMP|JGE|K, BPF_RET|K
    allow, refuse = 0x7FFF0000, 0x00050000 | errno.EACCES  # SECCOMP_RET_ALLOW, SECCOMP_RET_ERRNO
    program = [  # (code, jump if true, jump if false, k); jumps count instructions after this one
        (ld, 0, 0, 4),  # 0: the arch
        (jeq, 0, 7, arch),  # 1: another arch's system calls: refuse
        (ld, 0, 0, 0),  # 2: the system call number
        (jge, 5, 0, 0x40000000),  # 3: the x32 ABI: refuse
        (jeq, 4, 0, nr_io_uring),  # 4: io_uring_setup: refuse
        (jeq, 0, 2, nr_socket),  # 5: not socket(): allow
        (ld, 0, 0, 16),  # 6: socket()'s family (args[0], low 32 bits)
        (jeq, 0, 1, socket.AF_UNIX),  # 7
        (ret, 0, 0, allow),  # 8
        (ret, 0, 0, refuse),  # 9
    ]

    class Filter(ctypes.Structure):
        _fields_ = [("code", ctypes.c_ushort), ("jt", ctypes.c_ubyte), ("jf", ctypes.c_ubyte), ("k", ctypes.c_uint)]

    class Program(ctypes.Structure):
        _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.POINTER(Filter))]

    filters = (Filter * len(program))(*[Filter(*ins) for ins in program])
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_void_p, ctypes.c_ulong, ctypes.c_ulong]
    no_new_privs = libc.prctl(38, 1, None, 0, 0)  # PR_SET_NO_NEW_PRIVS
    prog = Program(len(program), filters)
    if no_new_privs != 0 or libc.prctl(22, 2, ctypes.byref(prog), 0, 0) != 0:  # PR_SET_SECCOMP, MODE_FILTER
        print(f"kinlab sandbox: seccomp refused ({os.strerror(ctypes.get_errno())}); network not cut", file=sys.stderr)
        return
    opened = socket.socket.__init__

    def refused_in_words(self, family=-1, type=-1, proto=-1, fileno=None):  # socket.socket's own signature
        try:
            opened(self, family, type, proto, fileno)
        except PermissionError:
            raise PermissionError(errno.EACCES, say("no_network")) from None

    socket.socket.__init__ = refused_in_words


def _child_main(work: str) -> None:
    """The student process, forked by the fork server (trusted until it calls :func:`run_jobs`)."""
    work_dir = Path(work)
    jobs = [Job.from_json(j) for j in json.loads((work_dir / JOBS).read_text())]
    chunks = json.loads((work_dir / "chunks.json").read_text())
    cases: dict[str, dict[str, np.ndarray]] = {}
    with np.load(work_dir / "inputs.npz", allow_pickle=False) as npz:
        for k in npz.files:
            key, name = k.split("::", 1)
            cases.setdefault(key, {})[name] = npz[k]
    first = jobs[0]  # the process's own limits are the same in every job
    used = sum(resource.getrusage(resource.RUSAGE_SELF)[:2])
    cpu = int(used + first.cpu) + 1
    memory = first.memory_mb << 20
    limits = [
        (resource.RLIMIT_AS, memory, memory),
        (resource.RLIMIT_CPU, cpu, cpu + 1),
        (resource.RLIMIT_CORE, 0, 0),
        (resource.RLIMIT_FSIZE, _FILE_LIMIT, _FILE_LIMIT),
        (resource.RLIMIT_NOFILE, 256, 256),
    ]
    if first.user is not None:
        limits.append((resource.RLIMIT_NPROC, 64, 64))
    for which, soft, hard in limits:
        resource.setrlimit(which, (soft, hard))
    # Everything this process imports from here on is imported before the drop: the sandbox user
    # may not be able to read the interpreter's own library (a Python in root's home folder).
    from .runner import run_jobs

    if first.user is not None:
        uid, gid = first.user
        os.setgroups([])
        os.setgid(gid)
        os.setuid(uid)
        if os.getuid() != uid or os.geteuid() != uid:
            raise SystemExit("could not drop to the sandbox user")
    _cut_network()
    Path(READY).write_text("1")
    stream = _CappedStream(1, first.output_kb << 10)  # the top-level code's output: the log
    sys.stdout = sys.stderr = stream

    def start_job(folder: Path) -> None:
        """Point stdout and stderr (Python's and the descriptors) at the job's own output file."""
        nonlocal stream
        stream.close_note()
        fd = os.open(folder / OUTPUT, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        stream = _CappedStream(1, first.output_kb << 10)  # each job its own share of the output limit
        sys.stdout = sys.stderr = stream

    run_jobs(jobs, cases, chunks, Path.cwd(), start_job)
    stream.close_note()
    os._exit(0)  # no atexit hooks, no finalizers: nothing student code registered runs after this
