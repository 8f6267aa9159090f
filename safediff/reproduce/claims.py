"""Claims on results not yet written, so that processes working into one folder share the work.

A claim on `<result>` is the file `<result>.claim`, held with an exclusive `flock` by the process
that computes the result, from before it starts until the result is written (or the work fails or
is interrupted): then the claim file is removed and the lock let go. Another process that finds
the lock held leaves the result to its holder. The rules:

- The lock decides, not the file: the kernel drops a process's locks when it ends, however it
  ends, so a claim can never outlive its process's work. A claim file that nobody holds was left
  by a process that ended before removing it (killed, crashed): it is taken over with a warning
  that names the process (host, pid, start) written in it.
- Claims from another host (a shared file system) follow the same rule, with the file system's
  locks: NFS (v4, or v3 with lockd) carries `flock` between hosts and drops a crashed host's locks
  when its lease ends. On a file system without locks (`flock` fails with ENOLCK or EOPNOTSUPP)
  the claim is taken without one, after a warning: runs into such a folder at once may then
  compute a result twice (the same result: the later write replaces the earlier, atomically).
- A result's writer writes the result before it releases the claim, so whoever takes a claim
  looks for the result first (`take` is the start, not the proof, of the work being needed).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import time
import warnings
from pathlib import Path

NO_LOCKS = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP, errno.ENOSYS}


class Claim:
    """This process's claim on one result, held until `release`."""

    def __init__(self, path: Path, descriptor: int):
        self.path, self._descriptor = path, descriptor

    @staticmethod
    def file(result: Path) -> Path:
        return result.with_name(f"{result.name}.claim")

    @classmethod
    def take(cls, result: Path) -> Claim | None:
        """The claim on `result`, or None while another process holds it."""
        path = cls.file(result)
        while True:
            descriptor = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(descriptor)
                return None
            except OSError as error:
                if error.errno not in NO_LOCKS:
                    os.close(descriptor)
                    raise
                warnings.warn(
                    f"{path.parent} has no file locks ({error.strerror}): another run into this folder at the same "
                    "time may evaluate this result too",
                    stacklevel=2,
                )
            if _names(descriptor, path):
                break
            os.close(descriptor)  # its holder finished and removed it after this process opened it: open anew
        left = _read(descriptor)
        if left:
            warnings.warn(
                f"{path}: taking over the claim of {left}, which ended before writing {result.name}", stacklevel=2
            )
        holder = {"host": socket.gethostname(), "pid": os.getpid(), "since": time.strftime("%Y-%m-%d %H:%M:%S")}
        os.ftruncate(descriptor, 0)
        os.pwrite(descriptor, json.dumps(holder).encode(), 0)
        return cls(path, descriptor)

    def release(self) -> None:
        """Removes the claim file and lets go of the lock; again: nothing."""
        if self._descriptor is None:
            return
        if _names(self._descriptor, self.path):
            self.path.unlink()
        os.close(self._descriptor)
        self._descriptor = None

    @classmethod
    def holder(cls, result: Path) -> str:
        """Who holds the claim on `result`, for messages."""
        try:
            descriptor = os.open(cls.file(result), os.O_RDONLY)
        except FileNotFoundError:
            return "a process that has just finished"
        try:
            return _read(descriptor) or "a process that is starting on it"
        finally:
            os.close(descriptor)


def _names(descriptor: int, path: Path) -> bool:
    """Whether `path` is still the file open at `descriptor`."""
    try:
        found, opened = os.stat(path), os.fstat(descriptor)
    except FileNotFoundError:
        return False
    return (found.st_dev, found.st_ino) == (opened.st_dev, opened.st_ino)


def _read(descriptor: int) -> str:
    """The holder a claim file names ('' for an empty one, being written or never written)."""
    text = os.pread(descriptor, 4096, 0).decode(errors="replace")
    try:
        holder = json.loads(text)
        return f"pid {holder['pid']} on host {holder['host']} (since {holder['since']})"
    except (ValueError, TypeError, KeyError):
        return f"an unknown process ({text!r})" if text.strip() else ""
