"""Write outputs atomically: no half-written file is ever left behind.

Also the small file helpers every stage shares: :func:`write_json` (atomic JSON
summaries), :func:`read_json` (stage JSON with a clear error) and :func:`sha256_of`
(checksums recorded in run metadata).
"""

from __future__ import annotations

import contextlib
import errno
import glob
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

from hydrorisk_gis.errors import DataFileError, HydroriskError


#: errno values of a write that failed for lack of space: ENOSPC, EDQUOT, EFBIG (a file-size limit).
DISK_FULL_ERRNOS = frozenset(getattr(errno, name) for name in ("ENOSPC", "EDQUOT", "EFBIG") if hasattr(errno, name))


def disk_full_message(exc: OSError, path: str | os.PathLike | None = None, *, certain: bool = True) -> str:
    """One line for a write that ran out of space: what, where (*path*, else the error's file), how to fix.

    *certain* False: the error does not say why (GDAL's "Write failed"); a full disk is the likely cause.
    """
    target = path if path is not None else exc.filename
    where = f" '{target}'" if target else ""
    folder = f" in '{Path(target).parent}'" if target else ""
    why = ("the disk is full, or a quota or file-size limit was reached" if certain
           else "most often a full disk, a quota or a file-size limit")
    return (f"cannot write{where}: {exc.strerror or exc} ({why}); nothing was left half-written; free "
            f"space{folder} or give an output folder on another disk, and run again")


#: Free space (bytes) below which a failed write is put down to a full disk.
LOW_SPACE_BYTES = 16 << 20


def _out_of_space(folder: Path) -> bool:
    """True when *folder*'s file system has less than :data:`LOW_SPACE_BYTES` free, or a
    file-size limit (``RLIMIT_FSIZE``, ``ulimit -f``) is set for this process."""
    try:
        stat = os.statvfs(folder)
        if stat.f_bavail * stat.f_frsize < LOW_SPACE_BYTES:
            return True
    except OSError:
        pass
    try:
        import resource

        return resource.getrlimit(resource.RLIMIT_FSIZE)[0] != resource.RLIM_INFINITY
    except (ImportError, ValueError, OSError):  # not POSIX
        return False


def ensure_writable_dir(folder: str | os.PathLike, *, what: str = "output folder") -> Path:
    """Create *folder* (with parents) and check that a file can be written in it.

    Raises
    ------
    DataFileError
        When the folder cannot be created (a parent is a file, read-only file
        system, no permission) or a file cannot be created in it; the message
        names the folder, says why and how to fix it.
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".hydrorisk-write-test.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise DataFileError(
            f"{what} '{folder}' cannot be written ({reason}); choose a folder you can write to"
            " or fix its permissions"
        ) from None
    return folder


def check_writable(*paths: str | os.PathLike | None) -> None:
    """Check, before any work, that each output file in *paths* can be written.

    ``None`` entries (optional outputs not asked for) are skipped; an existing
    folder at a file path is an error.  Creates missing parent folders.
    """
    for path in paths:
        if path is None:
            continue
        path = Path(path)
        if path.is_dir():
            raise DataFileError(f"output '{path}' is a folder; give a file name, e.g. '{path / 'out.tif'}'")
        ensure_writable_dir(path.parent, what=f"folder of output '{path.name}'")


def _remove_stale_temporaries(path: Path, suffix: str) -> None:
    """Remove what a killed writer of *path* left (``.<stem>.<random>.partial<suffix>``, its
    ``.aux.xml`` and SQLite journals): a SIGKILL skips the clean-up below, and a rerun writes *path* again."""
    pattern = f".{glob.escape(path.stem)}.*.partial{glob.escape(suffix)}"
    extras = (".aux.xml", "-journal", "-wal", "-shm")  # GDAL's sidecar, SQLite's (GeoPackage) journals
    for leftover in [*path.parent.glob(pattern), *(p for x in extras for p in path.parent.glob(pattern + x))]:
        if leftover.is_dir():
            shutil.rmtree(leftover, ignore_errors=True)
        else:
            leftover.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, *, suffix: str | None = None):
    """Yield a temporary path beside *path*; move it into place only on success.

    The temporary file keeps *path*'s suffix (GDAL picks drivers by extension).
    On any exception the temporary file (or folder) is removed and *path* is left
    as it was (the temporaries of an earlier writer that was killed are removed first); a write that runs out of space (:data:`DISK_FULL_ERRNOS`) becomes one
    :class:`DataFileError` line naming *path*.
    """
    path = Path(path)
    ensure_writable_dir(path.parent, what=f"folder of output '{path.name}'")
    suffix = path.suffix if suffix is None else suffix
    _remove_stale_temporaries(path, suffix)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".partial{suffix}", dir=path.parent)
    os.close(fd)
    os.unlink(tmp_name)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        if exc.errno in DISK_FULL_ERRNOS:
            raise DataFileError(disk_full_message(exc, path)) from None
        if exc.errno is None and "write failed" in str(exc).lower():  # GDAL's (rasterio's) write error
            raise DataFileError(disk_full_message(OSError(None, f"GDAL's write failed ({exc})"), path,
                                                  certain=False)) from None
        raise
    except HydroriskError:
        raise
    except Exception as exc:
        # a writer (GDAL through pyogrio, SQLite) that hit a full disk or a file-size
        # limit reports it in its own words ("no such table", "disk I/O error"): when
        # the folder has no space left or a file-size limit is set, say so
        if _out_of_space(path.parent):
            first = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
            raise DataFileError(disk_full_message(OSError(None, f"the write failed ({first})"), path,
                                                  certain=False)) from None
        raise
    finally:
        for leftover in (tmp, Path(str(tmp) + ".aux.xml")):
            if leftover.is_dir():
                shutil.rmtree(leftover, ignore_errors=True)
            elif leftover.exists():
                leftover.unlink()


@contextlib.contextmanager
def output_set():
    """Yield a list for the paths of a stage's outputs; remove them all if the block fails.

    Each output is atomic on its own; this makes the set all-or-nothing, so a failure
    part-way (disk full, interrupt) leaves no mixed set of old and new outputs.
    """
    written: list = []
    try:
        yield written
    except BaseException:
        for path in written:
            Path(path).unlink(missing_ok=True)
        raise


def write_json(path: str | os.PathLike, data, *, sort_keys: bool = False, default=None) -> Path:
    """Write *data* as indented JSON (UTF-8, trailing newline) to *path*, atomically.

    *sort_keys* and *default* are passed to :func:`json.dumps`.
    """
    path = Path(path)
    text = json.dumps(data, indent=2, sort_keys=sort_keys, default=default) + "\n"
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def read_json(path: str | os.PathLike, what: str = "JSON file"):
    """Parsed JSON of *path*; :class:`DataFileError` (naming *what*) when missing or invalid."""
    path = Path(path)
    if not path.is_file():
        raise DataFileError(f"{what} '{path}' does not exist; run the stage that writes it first")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataFileError(f"{what} '{path}' is not valid JSON ({exc})") from None


def sha256_of(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def host_name() -> str:
    """This host's name, as a file-name field (letters, digits, ``-`` and ``.``)."""
    import socket

    return "".join(ch if ch.isalnum() or ch in "-." else "-" for ch in socket.gethostname()) or "host"


def remove_dead_run_folders(parent: str | os.PathLike, prefix: str) -> None:
    """Remove the folders ``<prefix><host>_<pid>_<random>`` in *parent* of runs on this host whose
    process is gone (a SIGKILL skips the clean-up); a live run's folder, or one of another host, stays."""
    host = host_name()
    for folder in Path(parent).glob(f"{glob.escape(prefix)}*"):
        fields = folder.name[len(prefix):].rsplit("_", 2)
        if len(fields) != 3 or fields[0] != host or not fields[1].isdigit():
            continue
        try:
            os.kill(int(fields[1]), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except PermissionError:  # a live process of another user
            pass


@contextlib.contextmanager
def run_folder(parent: str | os.PathLike, prefix: str):
    """A private temporary folder ``<prefix><host>_<pid>_<random>`` in *parent*, removed on exit.

    Removed whatever ends the block (an error, or SIGTERM, which the CLI turns into
    SystemExit); the folders with *prefix* that killed runs on this host left are removed
    first (:func:`remove_dead_run_folders`), never a live run's.
    """
    parent = Path(parent)
    remove_dead_run_folders(parent, prefix)
    folder = Path(tempfile.mkdtemp(prefix=f"{prefix}{host_name()}_{os.getpid()}_", dir=parent))
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)
