"""Safe file writes: whole files or none, never over a device or an input, errors in one line.

Every output goes to a temporary file in the destination's folder (``.<name>.<pid>-<random>.tmp``),
is fsynced, and is moved into place with `os.replace`, which is atomic on POSIX and Windows
file systems; the folder is fsynced after the rename. So an interrupted run leaves the
previous file or the new one, never half of one, and a full disk leaves the previous file.

- `check_output` refuses, before any long job, a target that exists and is not a regular
  file (``/dev/full``, a folder), that is one of the command's inputs, or whose folder cannot
  be written; `check_room`, one whose disk has no room for it.
- `OutputError` (an `InputError`: exit code 2, one line) names the path and the reason
  (``ENOSPC``, ``EROFS``, ``EACCES``, ...); temporary files are removed on every error.
- `StagedFiles` writes several files that belong together (a detector's ``.pt`` and
  ``.json``; ``extract``'s detectors and specs) as temporary files first and renames them
  together at the end, with Ctrl-C deferred during the renames, restoring the previous files
  if a rename fails.
- `remove_stale_temps` deletes the temporary files of processes that were killed (SIGKILL
  cannot clean up after itself).
- `file_lock` serialises the processes that want to produce the same file.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import re
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO, Any

from lfd_nemo.errors import InputError

logger = logging.getLogger(__name__)

# errno values that mean "the environment refuses this write or read", not a bug.
ENVIRONMENT_ERRNOS = frozenset(
    getattr(errno, name)
    for name in (
        "ENOSPC",
        "EDQUOT",
        "EROFS",
        "EACCES",
        "EPERM",
        "EFBIG",
        "ENOENT",
        "ENOTDIR",
        "EISDIR",
        "EEXIST",
        "ENAMETOOLONG",
        "ENXIO",
        "ETXTBSY",
        "EIO",
        "EMFILE",
        "ENFILE",
        "ELOOP",
    )
    if hasattr(errno, name)
)
_TEMP = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)-[^.]+\.tmp$")


class OutputError(InputError):
    """An output cannot be written (full disk, read-only folder, no permission, ...).

    An `InputError`, so the CLI prints it as one line and exits with code 2.
    """


def describe_os_error(err: OSError) -> str:
    """``"No space left on device (ENOSPC)"`` for an `OSError`."""
    code = errno.errorcode.get(err.errno or -1)
    reason = err.strerror or str(err) or type(err).__name__
    return f"{reason} ({code})" if code else reason


def _hint(err: OSError) -> str:
    if err.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1), errno.EFBIG):
        return "free some space or choose another folder"
    if err.errno in (errno.EACCES, errno.EPERM):
        return "make it writable (chmod u+w) or choose another path"
    return "choose a writable path"


def output_error(path: str | Path, err: OSError, what: str = "output") -> OutputError:
    """The one-line `OutputError` for a failed write of `path`."""
    return OutputError(f"cannot write {what} '{path}': {describe_os_error(err)}; {_hint(err)}")


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a pipe"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def refuse_special(path: str | Path, what: str = "output") -> None:
    """Raise `InputError` when `path` exists and is not a regular file (a device, a folder).

    `os.replace` would otherwise swap a device node such as ``/dev/full`` for a file, or fail
    late on a folder.
    """
    try:
        st = os.stat(path)  # follows symlinks: a link to /dev/null is a device too
    except (FileNotFoundError, NotADirectoryError):
        return  # nothing there (`check_folder` reports a parent that is not a folder)
    except OSError as err:
        raise output_error(path, err, what) from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError(
            f"{what} '{path}' exists and is {_kind(st.st_mode)}: give the path of a regular file"
        )


def refuse_special_input(
    path: str | Path, what: str, folder_ok: bool = False, fix: str | None = None
) -> None:
    """Raise `InputError` when the input `path` exists and is a pipe, socket or device (or a
    folder, unless `folder_ok`).

    Reading a pipe blocks until something writes to it, a device such as
    ``/dev/zero`` or a camera never ends, and an ``is_file()`` check would call either
    missing. A symbolic link that leads nowhere (to a missing file, or round a loop) is
    refused too, naming the link: an ``exists()`` check would call it "not found" while
    ``ls`` lists it. A missing or unreadable path passes: the caller's own check says which.
    `fix`: what the message tells the user to do (default: save it to a regular file).
    """
    try:
        st = os.stat(path)
    except OSError as err:
        _refuse_dead_link(path, what, err, fix)
        return
    if stat.S_ISREG(st.st_mode) or (folder_ok and stat.S_ISDIR(st.st_mode)):
        return
    if fix is None:
        fix = (
            "give the path of a file in it"
            if stat.S_ISDIR(st.st_mode)
            else "save what it holds to a regular file and pass that"
        )
    raise InputError(f"{what} '{path}' is {_kind(st.st_mode)}, not a file: {fix}")


def check_readable(path: str | Path, what: str) -> None:
    """Raise `InputError` when the file `path` cannot be opened for reading (no permission,
    an I/O error), naming it and the errno: OpenCV and torch would call it undecodable or
    not a detector instead, with the wrong fix."""
    try:
        with open(path, "rb"):
            pass
    except OSError as err:
        if err.errno not in ENVIRONMENT_ERRNOS:
            raise
        fix = (
            "check its permissions (ls -l)"
            if err.errno in (errno.EACCES, errno.EPERM)
            else "check the file and its disk"
        )
        reason = describe_os_error(err)
        raise InputError(f"{what} '{path}' cannot be read: {reason}: {fix}") from None


def _refuse_dead_link(path: str | Path, what: str, err: OSError, fix: str | None) -> None:
    """Raise `InputError` when `path` could not be followed because of a symbolic link: it
    leads to something missing (through any chain of links), or a link on the way loops
    (``ELOOP``). `fix`: the caller's, else "point the link at the file"."""
    fix = fix or "point the link at the file, or give the file's own path"
    if err.errno == errno.ELOOP:
        raise InputError(f"{what} '{path}' goes round a loop of symbolic links: {fix}")
    try:
        is_link = stat.S_ISLNK(os.lstat(path).st_mode)
    except OSError:
        return
    if is_link and err.errno in (errno.ENOENT, errno.ENOTDIR):
        raise InputError(
            f"{what} '{path}' is a symbolic link that leads to '{os.path.realpath(path)}', "
            f"which does not exist: {fix}"
        )


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)  # hard links and symlinks included
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


def _inside(path: Path, folder: Path) -> bool:
    try:
        Path(os.path.realpath(path)).relative_to(os.path.realpath(folder))
    except ValueError:
        return False
    return True


def refuse_link(path: str | Path, what: str = "output") -> None:
    """Raise `InputError` when the output `path` is a symbolic link.

    The rename that writes it would replace the link with a file and leave its target as it
    was; writing through it instead would split a detector's ``.pt`` from its ``.json``
    (named after the link) and let two outputs land on one file. So neither: the user names
    the file itself.
    """
    p = Path(path)
    if p.is_symlink():
        raise InputError(
            f"{what} '{p}' is a symbolic link (to '{os.readlink(p)}'): give the path of the "
            f"file itself, or remove the link"
        )


def _refuse_unwritable(p: Path, what: str) -> None:
    """Raise `OutputError` when the existing file `p` cannot be opened for writing (a
    read-only file, a read-only mount): the rename would replace it all the same."""
    if not p.is_file():
        return
    try:
        os.close(_open_for_writing(p))
    except OSError as err:
        raise output_error(p, err, what) from None


def _open_for_writing(p: Path) -> int:
    """A descriptor of `p` opened for writing, without truncating or blocking."""
    return os.open(p, os.O_WRONLY | getattr(os, "O_NONBLOCK", 0))


def check_output(
    path: str | Path, *, inputs: Iterable[str | Path] = (), what: str = "output"
) -> Path:
    """Refuse an output path that would destroy data, before any long job starts.

    Args:
        path: The file that will be written.
        inputs: Files (or frame folders) the command reads; the output may be none of them
            and may not lie inside an input folder.
        what: What the file is, for the message (``"output"``, ``"detector"``, ...).

    Returns:
        `path` as a `Path`.

    Raises:
        InputError: `path` is a folder, a device or another special file, a symbolic link,
            or is an input.
        OutputError: Its folder cannot be created or written, or it is a file that cannot
            be written (read-only).
    """
    p = Path(path)
    refuse_special(p, what)
    for inp in inputs:
        q = Path(inp)
        if _same_file(p, q):
            raise InputError(
                f"{what} '{p}' is also an input of this command ('{q}'): writing it would "
                f"destroy that input; choose another output path"
            )
        if q.is_dir() and _inside(p, q):
            raise InputError(
                f"{what} '{p}' lies inside the input folder '{q}': choose an output path outside it"
            )
    refuse_link(p, what)
    _refuse_unwritable(p, what)
    check_folder(p.parent, what=f"{what} folder")
    _refuse_long_name(p, what)
    return p


def _refuse_long_name(p: Path, what: str) -> None:
    """Create and remove the temporary file `_new_temp` will write `p` through: its name is
    longer than `p`'s, and a file system's limit on names (255 bytes) would otherwise be met
    only by the write at the end of the work (issue 18: nothing computed is lost)."""
    try:
        os.unlink(_new_temp(p))
    except OSError as err:
        if err.errno == errno.ENAMETOOLONG:
            raise InputError(
                f"{what} '{p}': its file name is too long for the file system once the "
                f"temporary file written first adds about 20 characters: choose a shorter name"
            ) from None
        raise output_error(p, err, what) from None


def check_room(folder: str | Path, need: int, what: str) -> None:
    """Refuse, before a long job, to write `what` into a `folder` whose file system has less
    than `need` bytes free (a disk already full would take the job's result at its end)."""
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return  # check_folder has said what is wrong with the folder
    if free < need:
        raise OutputError(
            f"no room for {what} in '{folder}': {free / 1024:.0f} KiB free there, it needs "
            f"about {need / 1024:.0f} KiB; free some space or choose another folder"
        )


def check_folder(folder: str | Path, what: str = "output folder", create: bool = True) -> Path:
    """Create `folder` if needed and prove that a file can be created in it.

    ``create=False`` creates nothing: a folder that does not exist yet is proved creatable
    by a file created (and removed) in its nearest existing ancestor, so a check that comes
    before another one leaves no empty folder behind when the other one fails.

    Raises:
        InputError: `folder` exists and is not a folder (with ``create=False``: nor is its
            nearest existing ancestor, or that is a link to nowhere).
        OutputError: It cannot be created or written (read-only, no permission, full).
    """
    f = Path(folder)
    if f.exists() and not f.is_dir():
        raise InputError(
            f"cannot write into {what} '{f}': it exists and is not a folder; choose a folder path"
        )
    try:
        if create or f.is_dir():
            f.mkdir(parents=True, exist_ok=True)
            probed = f
        else:  # the nearest ancestor there is (a link to nowhere counts: it is in the way)
            where = f.absolute()
            probed = next(a for a in (where, *where.parents) if os.path.lexists(a))
            if not probed.is_dir():  # a file or a dangling link where a folder would go
                kind = "not a folder" if probed.exists() else "a link to nowhere"
                raise InputError(
                    f"cannot write into {what} '{f}': '{probed}' is {kind}; choose a folder path"
                )
        fd, probe = tempfile.mkstemp(prefix=f".probe.{os.getpid()}-", suffix=".tmp", dir=probed)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise OutputError(
            f"cannot write into {what} '{f}': {describe_os_error(err)}; {_hint(err)}"
        ) from None
    return f


def _fsync_dir(folder: Path) -> None:
    """Make a rename durable; not every platform can open a folder, which is fine."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _new_temp(final: Path) -> Path:
    """An empty temporary file next to `final` with the permissions of a normal file."""
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{final.name}.{os.getpid()}-", suffix=".tmp", dir=final.parent
    )
    try:
        # mkstemp makes the file private (0600); give it the permissions of a normal file.
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
    finally:
        os.close(fd)
    return Path(tmp)


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Hold Ctrl-C (SIGINT) until the block is done, then raise `KeyboardInterrupt`.

    For the few renames that must all happen or none. A no-op outside the main thread,
    where Python delivers no signals anyway.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    try:
        previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    except ValueError:  # not the main interpreter
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


class StagedFiles:
    """Files that belong together: written as temporary files, then moved into place together.

    ``with StagedFiles() as stage: write(stage.path(final))`` gives each final path a
    temporary file in the same folder; when the block ends without an exception, every
    temporary file is fsynced and renamed onto its final path, in the order the paths were
    asked for, with Ctrl-C deferred until the last rename. If a rename fails, the files already
    renamed are put back as they were. On an exception in the block, the temporary files are
    removed and nothing final is touched.
    """

    def __init__(self, what: str = "output") -> None:
        self.what = what
        self._items: list[tuple[Path, Path]] = []  # (temporary, final)

    def path(self, final: str | Path) -> Path:
        """A temporary file (existing, empty) that becomes `final` on commit.

        Raises:
            InputError: `final` exists and is not a regular file, or is a symbolic link.
            OutputError: The temporary file cannot be created.
        """
        f = Path(final)
        refuse_special(f, self.what)
        refuse_link(f, self.what)
        try:
            tmp = _new_temp(f)
        except OSError as err:
            raise output_error(f, err, self.what) from None
        self._items.append((tmp, f))
        return tmp

    def discard(self) -> None:
        """Remove every temporary file; final paths are untouched."""
        for tmp, _ in self._items:
            with contextlib.suppress(OSError):
                tmp.unlink()
        self._items.clear()

    def commit(self) -> None:
        """Rename every temporary file onto its final path (see the class doc).

        Raises:
            OutputError: A file could not be synced or renamed; the final paths are as before.
        """
        items, self._items = self._items, []
        try:
            for tmp, final in items:
                try:
                    _fsync_file(tmp)
                except OSError as err:
                    raise output_error(final, err, self.what) from None
                refuse_special(final, self.what)  # it may have appeared since `path`
        except BaseException:
            self._items = items
            self.discard()
            raise
        done: list[tuple[Path, Path | None, bool]] = []  # (final, backup, existed before)
        backups: list[Path] = []  # hard links to the previous files, removed at the end
        current = items[0][1] if items else Path()
        with interrupts_deferred():
            try:
                for tmp, final in items:
                    current = final
                    existed, backup = final.is_file(), None
                    if existed:
                        backup = final.with_name(f".{final.name}.{os.getpid()}-bak.tmp")
                        try:
                            backup.unlink(missing_ok=True)
                            os.link(final, backup)
                            backups.append(backup)
                        except OSError:
                            backup = None  # no hard links here: no rollback for this one
                    os.replace(tmp, final)
                    done.append((final, backup, existed))
            except BaseException as err:
                for final, backup, existed in reversed(done):  # put the previous files back
                    with contextlib.suppress(OSError):
                        if backup is not None:
                            os.replace(backup, final)
                        elif not existed:
                            final.unlink()
                for tmp, _ in items:
                    with contextlib.suppress(OSError):
                        tmp.unlink()
                if isinstance(err, OSError):
                    raise output_error(current, err, self.what) from None
                raise
            finally:
                for backup in backups:
                    with contextlib.suppress(OSError):
                        backup.unlink()
        for folder in {final.parent for _, final in items}:
            _fsync_dir(folder)

    def __enter__(self) -> StagedFiles:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


@contextlib.contextmanager
def atomic_target(path: str | Path, what: str = "output") -> Iterator[Path]:
    """A temporary path next to `path` that replaces `path` when the block succeeds.

    For writers that want a file name. On any exception, Ctrl-C included, the temporary
    file is removed and `path` is left as it was.

    Raises:
        InputError: `path` exists and is not a regular file.
        OutputError: The temporary file cannot be created, synced or renamed.
    """
    with StagedFiles(what) as stage:
        yield stage.path(path)


def write_bytes_atomic(
    path: str | Path, write: Callable[[IO[bytes]], Any], what: str = "output"
) -> None:
    """Call ``write(fh)`` on a binary file handle and move the result to `path` atomically.

    Raises:
        InputError: `path` exists and is not a regular file.
        OutputError: The file cannot be written (full disk, read-only folder, ...); nothing
            is left behind and `path` is unchanged.
    """
    with atomic_target(path, what) as tmp:
        try:
            with open(tmp, "wb") as fh:
                write(fh)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as err:
            raise output_error(path, err, what) from None


def write_text_atomic(path: str | Path, text: str, what: str = "output") -> None:
    """Write `text` (UTF-8) to `path` atomically."""
    write_bytes_atomic(path, lambda fh: fh.write(text.encode("utf-8")), what)


def write_json_atomic(path: str | Path, data: Any, what: str = "output") -> None:
    """Write `data` as indented JSON to `path` atomically; NaN and infinity are refused."""
    write_text_atomic(path, json.dumps(data, indent=2, allow_nan=False) + "\n", what)


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. EPERM: it exists, it is someone else's
        return True
    return True


def remove_stale_temps(folder: str | Path) -> list[Path]:
    """Delete the temporary files that killed processes left in `folder` (not recursive).

    Only files named like this module's temporary files whose process is gone are removed.

    Returns:
        The files removed.
    """
    removed: list[Path] = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for p in entries:
        m = _TEMP.match(p.name)
        if m is None or _pid_alive(int(m["pid"])):
            continue
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            continue
    if removed:
        logger.info("removed %d temporary file(s) of interrupted runs in %s", len(removed), folder)
    return removed


@contextlib.contextmanager
def file_lock(path: str | Path, on_wait: Callable[[], None] | None = None) -> Iterator[bool]:
    """Hold an exclusive lock on `path` (created if missing) for the block.

    Processes that lock the same path run the block one at a time (``fcntl.flock``; the lock
    goes away with the process, so a killed process never leaves it held). Where no lock file
    can be created (a read-only folder, whose files no one can replace anyway) or the platform
    has no ``flock``, the block runs unlocked.

    Args:
        path: The lock file.
        on_wait: Called once when another process holds the lock, before waiting for it.

    Yields:
        Whether the lock is held.
    """
    try:
        import fcntl
    except ImportError:  # Windows
        yield False
        return
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        yield False
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if on_wait is not None:
                on_wait()
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield True
    finally:
        os.close(fd)  # releases the lock


def metadata_path(path: str | Path) -> Path:
    """``DET.json`` next to ``DET.pt`` (here, not in `lfd_nemo.detector`: no torch needed)."""
    return Path(path).with_suffix(".json")
