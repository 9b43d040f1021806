"""Reading and writing the files a user names: the checks every read needs, and the one way
somik writes its outputs (``--out``, ``--metrics``, ``--save-config``, ``--table``, figures).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import stat
import sys
from pathlib import Path

from somik.errors import ConfigError, SomikError

MAX_NAME_BYTES = 255
"""Longest file or folder name accepted, bytes (the limit of Linux and macOS file systems)."""

MAX_PATH_BYTES = 4096
"""Longest path accepted, bytes (Linux's PATH_MAX)."""


def check_path_name(
    path: str | os.PathLike[str], what: str, error: type[SomikError] = ConfigError
) -> Path:
    """``path`` as a :class:`Path` once it is a name the system can open: no NUL character, no
    part longer than :data:`MAX_NAME_BYTES` bytes, at most :data:`MAX_PATH_BYTES` bytes in all
    (each failure a one-line ``error`` naming ``what`` it was)."""
    text = os.fspath(path)
    if "\0" in text:
        raise error(f"{what} path {text!r} contains a NUL character; give a file name")
    try:
        raw = os.fsencode(text)
        longest = max((len(os.fsencode(part)) for part in Path(text).parts), default=0)
    except UnicodeEncodeError:
        raise error(f"{what} path {text!r} cannot be encoded as a file name") from None
    if len(raw) > MAX_PATH_BYTES:
        raise error(f"{what} path is {len(raw)} bytes long; at most {MAX_PATH_BYTES}: {text}")
    if longest > MAX_NAME_BYTES:
        raise error(
            f"{what} path {text} has a name of {longest} bytes; a file or folder name can have "
            f"at most {MAX_NAME_BYTES}"
        )
    return Path(text)


def read_user_file(
    path: str | os.PathLike[str],
    *,
    what: str,
    kind: str,
    limit: int,
    error: type[SomikError] = ConfigError,
) -> bytes:
    """Read a file a user named (config, URDF, trajectory) with the checks every such read needs:
    no NUL in the name, a regular file (a device or FIFO such as /dev/zero would be read without
    end), at most ``limit`` bytes. Each failure is a one-line ``error`` naming ``what`` it was.

    Args:
        what: what the file is, for the messages ("config", "URDF", "trajectory").
        kind: what a valid one is, for a directory given instead ("a TOML file").
    """
    p = check_path_name(path, what, error)
    try:
        size = p.stat().st_size
    except FileNotFoundError:
        raise error(f"{what} file {p} does not exist") from None
    except OSError as exc:
        raise error(f"cannot read {what} {p}: {exc.strerror}") from None
    if p.is_dir():
        raise error(f"{what} {p} is a directory, not {kind}")
    if not p.is_file():
        raise error(f"{what} {p} is not a regular file")
    if size > limit:
        raise error(f"{what} {p} is {size} bytes; at most {limit} are read")
    try:
        return p.read_bytes()
    except OSError as exc:
        raise error(f"cannot read {what} {p}: {exc.strerror}") from None


def decode_text(raw: bytes, what: str, error: type[SomikError] = ConfigError) -> str:
    """``raw`` decoded as UTF-8 text; a leading byte-order mark (as some Windows editors and
    spreadsheets write) is dropped. Bytes that are not UTF-8 are a one-line ``error``."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{what} is not UTF-8 text (byte {exc.start} is not)") from None


_DESCRIPTOR_LINK = re.compile(r"/(?:proc/(self|\d+)/fd|dev/fd)/(\d+)$")


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "directory"), (stat.S_ISFIFO, "FIFO"),
                       (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
                       (stat.S_ISSOCK, "socket")):
        if test(mode):
            return name
    return "regular file" if stat.S_ISREG(mode) else "special file"


def _descriptor_link(path: Path) -> tuple[bool, int | None]:
    """Whether ``path`` reaches its file through an open descriptor's link (``/dev/stdout``,
    ``/dev/fd/N``, ``/proc/self/fd/N``, a shell's ``>(...)``), and that descriptor's number if
    it is one of this process's."""
    p = os.path.abspath(path)
    for _ in range(40):
        match = _DESCRIPTOR_LINK.match(p)
        if match:
            mine = match.group(1) in (None, "self", str(os.getpid()))
            return True, int(match.group(2)) if mine else None
        if not os.path.islink(p):
            return False, None
        p = os.path.normpath(os.path.join(os.path.dirname(p), os.readlink(p)))
    return False, None


def check_output(path: str | os.PathLike[str], what: str = "output") -> Path:
    """``path`` once it is somewhere :func:`write_output` can write (checked before a run, so
    that a long run is not lost to a bad name): a valid name, not a directory, not a block
    device or socket. Each failure is a one-line :class:`SomikError` naming ``what``."""
    p = check_path_name(path, what, SomikError)
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        return p
    except OSError as exc:
        raise SomikError(f"cannot write {what} {p}: {exc.strerror}") from None
    if stat.S_ISDIR(mode):
        raise SomikError(f"{what} {p} is a directory; give a file name")
    if not (stat.S_ISREG(mode) or stat.S_ISFIFO(mode) or stat.S_ISCHR(mode)):
        raise SomikError(
            f"{what} {p} is a {_kind(mode)}; somik writes regular files, FIFOs and character "
            "devices only"
        )
    return p


def _identity(path: str | os.PathLike[str]) -> tuple[object, ...] | None:
    """What names the same file: (device, inode) of an existing regular file, else the resolved
    path of one that does not exist yet; None for a special file (two outputs may share
    /dev/null)."""
    try:
        st = os.stat(path)
    except OSError:
        return ("path", os.path.realpath(path))
    return (st.st_dev, st.st_ino) if stat.S_ISREG(st.st_mode) else None


def check_outputs(
    outputs: dict[str, str | os.PathLike[str] | None],
    inputs: dict[str, str | os.PathLike[str] | None] | None = None,
) -> None:
    """Check every output as :func:`check_output` does, and refuse an output that is the same
    file as an input or as another output (``track --trajectory in.csv --out in.csv`` would
    replace its own input). Keys are the option names used in the messages; None is skipped."""
    seen: list[tuple[str, tuple[object, ...]]] = []
    for name, path in (inputs or {}).items():
        if path is not None and os.fspath(path) != "":
            key = _identity(check_path_name(path, name, SomikError))
            if key is not None:
                seen.append((name, key))
    for name, path in outputs.items():
        if path is None:
            continue
        key = _identity(check_output(path, name))
        for other, other_key in seen:
            if key is not None and key == other_key:
                raise SomikError(
                    f"{name} {path} is the same file as {other}; give another name (it would "
                    f"be overwritten)"
                )
        if key is not None:
            seen.append((name, key))


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _replace(target: Path, data: bytes, old: os.stat_result | None) -> None:
    """Atomic replace of a regular file: a new file in the same folder, then a rename. It gets
    the old file's mode (and owner, where permitted); a new file gets 0666 less the umask."""
    target.parent.mkdir(parents=True, exist_ok=True)
    if old is not None and not os.access(target, os.W_OK):
        raise PermissionError(errno.EACCES, "Permission denied (the file is read-only)")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    while True:
        tmp = target.parent / f".somik-{secrets.token_hex(8)}.tmp"
        try:
            fd = os.open(tmp, flags, 0o600 if old is not None else 0o666)
            break
        except FileExistsError:
            continue
        except PermissionError as exc:
            raise PermissionError(
                exc.errno, f"{exc.strerror} (its folder {target.parent} is not writable)"
            ) from None
    try:
        try:
            if old is not None:
                with contextlib.suppress(PermissionError):
                    os.fchown(fd, old.st_uid, old.st_gid)
                os.fchmod(fd, stat.S_IMODE(old.st_mode))
            _write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _write_through(path: Path, data: bytes, mode: int, descriptor: int | None) -> None:
    """Write into an existing FIFO, character device or descriptor link without replacing it.
    A FIFO must have a reader. One of this process's descriptors (``/dev/stdout``) is written
    to directly, after what ``print`` has buffered, so that the output keeps its order; any
    other regular file behind a descriptor link is appended to."""
    if descriptor is not None:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        _write_all(descriptor, data)
        return
    fifo = stat.S_ISFIFO(mode)
    flags = os.O_WRONLY | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOCTTY", 0)
    flags |= os.O_NONBLOCK if fifo else 0
    flags |= os.O_APPEND if stat.S_ISREG(mode) else 0
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        if fifo and exc.errno == errno.ENXIO:
            raise SomikError(
                f"{path} is a FIFO that no process is reading; start its reader first"
            ) from None
        raise
    try:
        if fifo:
            os.set_blocking(fd, True)
        _write_all(fd, data)
    finally:
        os.close(fd)


def write_output(path: str | os.PathLike[str], data: str | bytes, what: str = "output") -> Path:
    """Write ``data`` (text is written as UTF-8) to a file the user named; the one way somik
    writes its outputs.

    - A regular file (new or existing) is replaced atomically, so a crash never leaves half a
      file; an existing one keeps its mode (and owner where permitted), a new one follows the
      umask, and a missing folder is created. A symlink is followed: its target is written.
    - A FIFO, a character device (``/dev/null``) or a descriptor link (``/dev/stdout``,
      ``/dev/fd/N``) is written through and never replaced; a FIFO needs a reader.
    - A directory, block device or socket is refused (:func:`check_output`).

    Every failure (read-only file or folder, a full disk, ...) is a one-line
    :class:`SomikError` that names ``what`` and ``path``.
    """
    p = check_output(path, what)
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    try:
        try:
            old: os.stat_result | None = os.stat(p)
        except FileNotFoundError:
            old = None
        linked, descriptor = _descriptor_link(p)
        if old is not None and (linked or not stat.S_ISREG(old.st_mode)):
            _write_through(p, payload, old.st_mode, descriptor)
        else:
            _replace(Path(os.path.realpath(p)), payload, old)
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        raise SomikError(f"cannot write {what} {p}: {reason}") from None
    return p
