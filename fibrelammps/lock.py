"""A lock file that stops two processes from writing one run directory.

The lock ``.<run>.lock`` beside the run directory holds ``host pid``. Under mpirun the ranks of
one job share their launcher as parent, and that pid stands for the job: rank 0 takes the lock,
the other ranks wait until it names their job. A lock whose process is gone (same host) is
stale and taken over with a note.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path


class RunLocked(RuntimeError):
    """Another live process writes this run directory."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # a killed process that its parent has not reaped yet (a zombie) holds nothing any more
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


def read_host_pid(path: Path) -> tuple[str, int] | None:
    """The ``host pid`` a lock or pid file names (None: no such file, or not that form)."""
    try:
        host, pid = Path(path).read_text().split()[:2]
        return host, int(pid)
    except (OSError, ValueError):
        return None


def live_local_pid(path: Path) -> int | None:
    """The pid a ``host pid`` file names when it is a live process of this host, else None."""
    named = read_host_pid(path)
    return named[1] if named is not None and named[0] == socket.gethostname() and _alive(named[1]) else None


class RunLock:
    """The lock of one run directory.

    Parameters
    ----------
    run_dir : path
        The run's final directory; the lock is ``.<name>.lock`` beside it.
    rank, size : int
        This process's MPI rank and the number of ranks.
    """

    def __init__(self, run_dir: Path, rank: int = 0, size: int = 1):
        run_dir = Path(run_dir).absolute()
        self.path = run_dir.with_name(f".{run_dir.name}.lock")
        self.rank, self.size = rank, size
        self.owner = f"{socket.gethostname()} {os.getppid() if size > 1 else os.getpid()}"
        self.note = None  # set when a stale lock was taken over
        self.held = False

    def _holder(self) -> tuple[str, int] | None:
        return read_host_pid(self.path)

    def mark_ready(self) -> None:
        """Rank 0: the run directory is in place; the other ranks may enter it."""
        if self.rank == 0 and self.size > 1:
            tmp = self.path.with_name(self.path.name + f".{os.getpid()}")
            tmp.write_text(self.owner + " ready\n")
            os.replace(tmp, self.path)

    def wait_ready(self, timeout: float = 120.0) -> None:
        """Other ranks: wait for :meth:`mark_ready`."""
        end = time.monotonic() + timeout
        while self.rank != 0 and time.monotonic() < end:
            try:
                if self.path.read_text().split()[2:3] == ["ready"]:
                    return
            except OSError:
                pass
            time.sleep(0.05)
        if self.rank != 0:
            raise RunLocked(f"{self.path}: rank 0 did not prepare the run directory within {timeout:g} s")

    def _refuse(self, holder) -> RunLocked:
        return RunLocked(f"{self.path.with_name(self.path.name[1:-5])}: another fibrelammps run (pid {holder[1]} on "
                         f"{holder[0]}) is writing this run directory; wait for it or stop it "
                         f"(lock file {self.path})")

    def acquire(self, timeout: float = 60.0) -> "RunLock":
        """Take the lock, or raise :class:`RunLocked` naming the holder."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.rank != 0:
            return self._wait_for_root(timeout)
        while True:
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._holder()
                if holder is None:  # being written, or garbage: look again
                    time.sleep(0.05)
                    if self._holder() is None:
                        self._take_over("unreadable")
                        break
                    continue
                if f"{holder[0]} {holder[1]}" == self.owner:
                    break
                if holder[0] == socket.gethostname() and not _alive(holder[1]):
                    self._take_over(f"pid {holder[1]} is gone")
                    break
                raise self._refuse(holder)
            else:
                with os.fdopen(fd, "w") as fh:
                    fh.write(self.owner + "\n")
                break
        self.held = True
        return self

    def _take_over(self, why: str) -> None:
        tmp = self.path.with_name(self.path.name + f".{os.getpid()}")
        tmp.write_text(self.owner + "\n")
        os.replace(tmp, self.path)
        self.note = f"took over a stale lock ({why}): {self.path}"

    def _wait_for_root(self, timeout: float) -> "RunLock":
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            holder = self._holder()
            if holder is not None and f"{holder[0]} {holder[1]}" == self.owner:
                self.held = True
                return self
            if holder is not None and holder[0] == socket.gethostname() and _alive(holder[1]) \
                    and not self._same_job(holder[1]):
                raise self._refuse(holder)
            time.sleep(0.05)
        raise RunLocked(f"{self.path}: rank 0 did not take the run lock within {timeout:g} s")

    @staticmethod
    def _same_job(pid: int) -> bool:
        return pid == os.getppid()

    def release(self) -> None:
        if self.held and self.rank == 0 and self._holder() is not None \
                and f"{self._holder()[0]} {self._holder()[1]}" == self.owner:
            self.path.unlink(missing_ok=True)
        self.held = False


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(stat.parent.name))
        except (OSError, ValueError, IndexError):
            continue
    return out


def _is_run_process(pid: int) -> bool:
    """A ``python -m fibrelammps.cli`` or ``fibrelammps`` process (not the launcher above it)."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
    except OSError:
        return False
    return "fibrelammps.cli" in argv or any(Path(a).name == "fibrelammps" for a in argv[:2])


def signal_holder(run_dir: Path, sig: int) -> list[int]:
    """Send ``sig`` once to the job that holds a run directory's lock on this host: the run
    process itself, or under mpirun each of its ranks (the lock names their launcher, which
    would end the ranks without their checkpoint). Returns the pids signalled (none when the
    lock is free, stale or held on another host)."""
    pid = live_local_pid(RunLock(run_dir).path)
    if pid is None:
        return []
    targets = [pid] if _is_run_process(pid) else [c for c in _children(pid) if _is_run_process(c)]
    sent = []
    for t in targets:
        try:
            os.kill(t, sig)
            sent.append(t)
        except ProcessLookupError:
            pass
    return sent


def held(run_dir: Path) -> bool:
    """Whether a live job holds the run directory's lock (one held on another host counts)."""
    holder = read_host_pid(RunLock(run_dir).path)
    return holder is not None and (holder[0] != socket.gethostname() or _alive(holder[1]))
