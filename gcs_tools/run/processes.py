"""Child processes of a run: start, watch, and always stop them.

Each child runs in its own session (so it is the leader of its own process
group and a terminal Ctrl-C reaches only the runner, which then stops the
children in order) with stdout and stderr in one log file in the run folder.
Stopping escalates SIGINT -> SIGTERM -> SIGKILL, each signal sent to the whole
process group so grandchildren go too.

Children die with their parent even when it cannot stop them (SIGKILL, a crash): every child
started here (:func:`popen`, :class:`ProcessGroup`) asks the kernel for SIGTERM when its
parent goes (``prctl(PR_SET_PDEATHSIG)``, Linux; :func:`die_with_parent`), and each of our
programs does the same for its own children, so a whole tree goes. The kernel sends it when
the *thread* that started the child exits: start children from the main thread, or from a
thread that waits for them (``subprocess.run`` in a pool thread is fine).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType, TracebackType
from typing import IO, Any

DEFAULT_SIGINT_TIMEOUT = 3.0
DEFAULT_SIGTERM_TIMEOUT = 2.0
TAIL_LINES = 15
PR_SET_PDEATHSIG = 1  # linux/prctl.h
_PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None


def die_with_parent(sig: int = signal.SIGTERM) -> Callable[[], None] | None:
    """A ``preexec_fn`` that makes the child receive ``sig`` when this process (the thread
    that forks it) ends; None where the kernel has no such thing (not Linux)."""
    prctl = _PRCTL
    if prctl is None:
        return None
    parent = os.getpid()

    def preexec() -> None:  # runs in the child between fork and exec: no allocation-heavy code
        prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:  # the parent died before the prctl: do not run orphaned
            os._exit(1)

    return preexec


def popen(argv: Sequence[str], **kwargs: Any) -> subprocess.Popen:
    """subprocess.Popen of a child that dies with this process (:func:`die_with_parent`)."""
    return subprocess.Popen(list(argv), preexec_fn=die_with_parent(), **kwargs)


def run(argv: Sequence[str], timeout: float | None = None, **kwargs: Any
        ) -> subprocess.CompletedProcess:
    """subprocess.run of a child that dies with this process; on any exception (a timeout,
    KeyboardInterrupt, :class:`Terminated`) its process group is stopped first, then it is
    re-raised. Output is captured as text if ``capture_output`` is given."""
    capture = kwargs.pop("capture_output", False)
    if capture:
        kwargs.setdefault("stdout", subprocess.PIPE)
        kwargs.setdefault("stderr", subprocess.PIPE)
    kwargs.setdefault("start_new_session", True)
    proc = popen(argv, **kwargs)
    try:
        out, err = proc.communicate(timeout=timeout)
    except BaseException:
        stop_tree(proc)
        raise
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def stop_tree(proc: subprocess.Popen, sigterm_timeout: float = 10.0) -> None:
    """Stop a child that leads its own process group: SIGTERM to the group, then SIGKILL."""
    for sig, timeout in ((signal.SIGTERM, sigterm_timeout), (signal.SIGKILL, 5.0)):
        if proc.poll() is not None:
            break
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)  # a grandchild left in the group
    with contextlib.suppress(ValueError, OSError):
        proc.communicate(timeout=1.0)  # close the pipes


def tail(path: Path, lines: int = TAIL_LINES) -> str:
    """The last ``lines`` lines of a text file ('' if it does not exist)."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return "".join(deque(f, maxlen=lines)).rstrip("\n")
    except OSError:
        return ""


def describe_returncode(code: int) -> str:
    """'exit code 3' or 'killed by SIGSEGV' (Popen reports a signal as -signum)."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


@dataclass
class ManagedProcess:
    """One child: its name, command line, log file and Popen handle."""

    name: str
    argv: list[str]
    log_path: Path
    popen: subprocess.Popen[bytes]
    _log: IO[bytes] = field(repr=False)
    stopping: bool = False  # set once we asked it to stop: its exit is then expected

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self) -> int | None:
        return self.popen.poll()

    @property
    def returncode(self) -> int | None:
        return self.popen.returncode

    def tail(self, lines: int = TAIL_LINES) -> str:
        self._log.flush()
        return tail(self.log_path, lines)

    def signal_group(self, sig: int) -> None:
        """Send ``sig`` to the child's process group (it is the group leader)."""
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.popen.pid, sig)

    def close_log(self) -> None:
        with contextlib.suppress(OSError):
            self._log.close()


class ProcessExited(RuntimeError):
    """A child exited while it was meant to be running."""

    def __init__(self, proc: ManagedProcess) -> None:
        self.name = proc.name
        self.returncode = proc.returncode if proc.returncode is not None else 0
        self.log_path = proc.log_path
        self.log_tail = proc.tail()
        super().__init__(self.describe())

    def headline(self) -> str:
        return f"{self.name} exited unexpectedly ({describe_returncode(self.returncode)})"

    def details(self) -> str:
        """The tail of its log, indented, or a note that the log is empty."""
        if not self.log_tail:
            return f"  {self.log_path} is empty"
        indented = "\n".join("    " + line for line in self.log_tail.splitlines())
        return f"  last lines of {self.log_path}:\n{indented}"

    def describe(self) -> str:
        return f"{self.headline()}\n{self.details()}"


class ProcessGroup:
    """Starts children and guarantees they are stopped when the block exits.

    Use as a context manager; the exit (normal, exception or KeyboardInterrupt)
    stops every child still running.
    """

    def __init__(
        self,
        log_dir: Path,
        *,
        cwd: Path | None = None,
        env: Mapping[str, str] | None = None,
        sigint_timeout: float = DEFAULT_SIGINT_TIMEOUT,
        sigterm_timeout: float = DEFAULT_SIGTERM_TIMEOUT,
    ) -> None:
        self.log_dir = Path(log_dir)
        self.cwd = cwd
        # Unbuffered children: a crash leaves its last words in the log for tail().
        self.env = {**os.environ, **(env or {}), "PYTHONUNBUFFERED": "1"}
        self.sigint_timeout = sigint_timeout
        self.sigterm_timeout = sigterm_timeout
        self.processes: list[ManagedProcess] = []

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop_all()

    def start(self, name: str, argv: Sequence[str], log_name: str | None = None) -> ManagedProcess:
        """Start ``argv`` with stdout+stderr written to ``log_dir/<log_name or name>.log``."""
        log_path = self.log_dir / (log_name or f"{name}.log")
        log = open(log_path, "wb")  # closed by stop_all()
        try:
            popen = subprocess.Popen(
                list(argv),
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                cwd=self.cwd,
                env=self.env,
                start_new_session=True,
                preexec_fn=die_with_parent(),
            )
        except BaseException:
            log.close()
            raise
        proc = ManagedProcess(name, list(argv), log_path, popen, log)
        self.processes.append(proc)
        return proc

    def get(self, name: str) -> ManagedProcess:
        for proc in self.processes:
            if proc.name == name:
                return proc
        raise KeyError(name)

    def unexpected_exits(self) -> list[ManagedProcess]:
        """Children that exited although nobody asked them to stop."""
        return [p for p in self.processes if not p.stopping and p.poll() is not None]

    def check(self) -> None:
        """Raise :class:`ProcessExited` for the first child that exited unexpectedly."""
        exited = self.unexpected_exits()
        if exited:
            raise ProcessExited(exited[0])

    def alive(self) -> list[ManagedProcess]:
        return [p for p in self.processes if p.poll() is None]

    def stop(self, procs: Sequence[ManagedProcess] | None = None) -> None:
        """Stop ``procs`` (default: all): SIGINT, then SIGTERM, then SIGKILL."""
        targets = list(self.processes if procs is None else procs)
        for proc in targets:
            proc.stopping = True
        for sig, timeout in (
            (signal.SIGINT, self.sigint_timeout),
            (signal.SIGTERM, self.sigterm_timeout),
            (signal.SIGKILL, 5.0),
        ):
            running = [p for p in targets if p.poll() is None]
            if not running:
                break
            for proc in running:
                proc.signal_group(sig)
            _wait_all(running, timeout)
        for proc in targets:
            # The leader may be gone while a grandchild still holds the group.
            proc.signal_group(signal.SIGKILL)
            proc.close_log()

    def stop_all(self) -> None:
        """Stop every child still running and close every log (idempotent)."""
        # Signals arriving during cleanup must not cut it short.
        with _deferred_signals():
            self.stop()


def _wait_all(procs: Sequence[ManagedProcess], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    for proc in procs:
        remaining = max(0.0, deadline - time.monotonic())
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.popen.wait(remaining)


@contextlib.contextmanager
def _deferred_signals() -> Iterator[None]:
    """Ignore SIGINT/SIGTERM while the block runs (main thread only)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


class Terminated(Exception):
    """Raised in the main thread when the runner receives SIGTERM."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"received {signal.Signals(signum).name}")


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated(signum)


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Turn SIGTERM into a :class:`Terminated` exception so ``with`` blocks clean up."""
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
