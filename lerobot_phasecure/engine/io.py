"""Writing outputs so that a crash never leaves a half-written file or folder behind."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

logger = logging.getLogger(__name__)

# Written into every staging folder of `atomic_directory`: who owns it.
STAGING_OWNER_FILE = "owner.json"


def _public(path: str) -> None:
    """mkstemp creates files readable by the owner only; give them the usual mode."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def _atomic_write(path: Path, write: Callable[[str], None]) -> None:
    """Call write(tmp) for a temporary file beside `path`, then rename it onto `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        _public(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write `text` to `path` through a temporary file in the same folder and a rename."""

    def write(tmp: str) -> None:
        with open(tmp, "w") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())

    _atomic_write(path, write)


def atomic_write_frame(frame, path: Path) -> None:
    """Write a pandas DataFrame as parquet or CSV (by suffix), atomically."""
    path = Path(path)
    if path.suffix == ".parquet":
        _atomic_write(path, lambda tmp: frame.to_parquet(tmp, index=False))
    elif path.suffix == ".csv":
        _atomic_write(path, lambda tmp: frame.to_csv(tmp, index=False))
    else:
        raise ValueError(f"Cannot write a table to {path}: use a .parquet or .csv file name.")


def check_output_root(output: Path, *, sources: list[Path] = (), overwrite: bool = False) -> Path:
    """Refuse an output folder that is, contains or lies inside a source, or that exists
    without `overwrite`. Returns the resolved path."""
    output = Path(output).expanduser().resolve()
    for source in sources:
        source = Path(source).resolve()
        if output == source or source in output.parents or output in source.parents:
            raise FileExistsError(
                f"Output root {output} overlaps the source dataset {source}; the source is never "
                "modified. Choose an output root outside it."
            )
    if output.exists() and not overwrite:
        raise FileExistsError(f"Output root {output} already exists. Choose another or pass --overwrite=true.")
    return output


def _process_start_time(pid: int) -> str | None:
    """The kernel's start time of process `pid` (Linux /proc), to tell a reused pid apart."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            stat = handle.read()
    except OSError:
        return None
    # Field 22; the command name (field 2) is in parentheses and may hold spaces.
    return stat.rsplit(")", 1)[-1].split()[19]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _owner_record() -> dict:
    pid = os.getpid()
    return {
        "pid": pid,
        "hostname": socket.gethostname(),
        "start_time": _process_start_time(pid),
        "created": time.time(),
    }


def staging_owner_alive(owner: dict) -> bool | None:
    """True if the process that wrote `owner` still runs, False if it is gone, None when
    this machine cannot tell (another host)."""
    if owner.get("hostname") != socket.gethostname():
        return None
    pid = int(owner["pid"])
    if not _pid_alive(pid):
        return False
    recorded = owner.get("start_time")
    current = _process_start_time(pid)
    if recorded is not None and current is not None and recorded != current:
        return False  # the pid now belongs to another process
    return True


def staging_folders(output: Path) -> list[Path]:
    """The staging folders of `atomic_directory(output)` that exist beside it."""
    output = Path(output)
    if not output.parent.is_dir():
        return []
    return sorted(p for p in output.parent.glob(f".{output.name}.tmp-*") if p.is_dir())


def clean_stale_staging(output: Path) -> tuple[list[Path], list[Path]]:
    """Remove the staging folders beside `output` left by runs that died (their owner's pid
    is gone on this host); log, and leave, those whose owner cannot be judged (another host,
    or no owner record). A folder whose owner still runs is left alone.

    Returns:
        (removed, reported) folders.
    """
    removed, reported = [], []
    for folder in staging_folders(output):
        try:
            owner = json.loads((folder / STAGING_OWNER_FILE).read_text())
            alive = staging_owner_alive(owner)
        except (OSError, ValueError, KeyError, TypeError):
            owner, alive = None, None
        if alive is False:
            shutil.rmtree(folder, ignore_errors=True)
            if not folder.exists():
                removed.append(folder)
                logger.warning("Removed %s, the staging folder of a run that died (pid %s).", folder, owner["pid"])
                continue
        if alive is not True:  # another host's, no owner record, or could not be removed
            reported.append(folder)
            who = f"pid {owner.get('pid')} on {owner.get('hostname')}" if owner else "an unknown run"
            logger.warning("Left %s, a staging folder of %s; remove it by hand if that run is over.", folder, who)
    return removed, reported


@contextlib.contextmanager
def atomic_directory(output: Path) -> Iterator[Path]:
    """Yield a fresh temporary folder beside `output`; on success it replaces `output`
    in one rename (an existing `output` is moved aside first and removed after).

    The staging folder records its owner (pid, host); staging folders of earlier runs
    that died (e.g. killed) are removed first, those of runs still going are left."""
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_staging(output)
    tmp = Path(tempfile.mkdtemp(dir=output.parent, prefix=f".{output.name}.tmp-"))
    try:
        (tmp / STAGING_OWNER_FILE).write_text(json.dumps(_owner_record()))
        # Tools such as LeRobotDatasetMetadata.create want to create the folder themselves.
        staging = tmp / "out"
        yield staging
        old = None
        if output.exists():
            old = tmp / "previous"
            os.replace(output, old)
        os.replace(staging, output)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
