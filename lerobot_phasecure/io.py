"""Writing outputs so that a crash never leaves a half-written file or folder behind."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path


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


@contextlib.contextmanager
def atomic_directory(output: Path) -> Iterator[Path]:
    """Yield a fresh temporary folder beside `output`; on success it replaces `output`
    in one rename (an existing `output` is moved aside first and removed after)."""
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=output.parent, prefix=f".{output.name}.tmp-"))
    # Tools such as LeRobotDatasetMetadata.create want to create the folder themselves.
    staging = tmp / "out"
    try:
        yield staging
        old = None
        if output.exists():
            old = tmp / "previous"
            os.replace(output, old)
        os.replace(staging, output)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
