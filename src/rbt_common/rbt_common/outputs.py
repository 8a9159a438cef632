"""Outputs of the offline tools: never overwritten unless asked (``--force``), replaced cleanly.

Every tool that writes a bag, a report directory or a record file (``simulate --out``,
``estimate --out`` / ``--save-calibration``, ``fit --out``, ``recover --out``) goes through this
module:

* :func:`check_output` before any work: an existing output is refused (:class:`OutputError`, one
  line naming the path and ``--force``) unless ``force`` (an empty directory made for a report is
  taken without it; a bag directory must not exist, as with ``ros2 bag record``); with ``force``
  only an output of the same kind is replaced (:data:`KINDS`: a directory that is neither a bag
  nor a report, e.g. a home directory passed by mistake, is never removed), and never one that
  holds or is an input.
* :func:`staged_output` while writing: the tool writes to a staging path next to the output,
  ``<parent>/.<name>.partial-<pid>/<name>`` (the same base name: a bag's files are named after its
  directory), and only a complete output is moved into place. The previous output is replaced as
  a whole: no file of the previous run (a ``.tir`` of a fit that is not identified any more, a
  split of a longer bag) remains. A tool that fails leaves the previous output untouched and no
  staging directory behind.

ROS-free; raises :class:`~rbt_common.errors.OutputError` only.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from rbt_common.errors import OutputError

__all__ = ["KINDS", "check_output", "staged_output"]

#: output kinds and what an existing output of the kind must look like to be replaced with --force
KINDS: dict[str, str] = {
    "bag": "a bag directory (metadata.yaml or .mcap files)",
    "report": "a fit report directory (report.json)",
    "file": "a regular file",
}


def _looks_like(path: Path, kind: str) -> bool:
    if kind == "file":
        return path.is_file() or path.is_symlink()
    if not path.is_dir() or path.is_symlink():
        return False
    names = [p.name for p in path.iterdir()]
    if not names:
        return True  # an empty directory holds nothing to lose
    if kind == "bag":
        return "metadata.yaml" in names or all(n.endswith(".mcap") for n in names)
    return "report.json" in names


def _contains(outer: Path, inner: Path) -> bool:
    try:
        inner.relative_to(outer)
    except ValueError:
        return False
    return True


def check_output(path: str | os.PathLike[str], *, force: bool, kind: str, option: str = "--out",
                 inputs: Iterable[str | os.PathLike[str]] = ()) -> None:
    """Refuse an output path the tool must not write (see the module doc); return when it may.

    Raises:
        OutputError: ``path`` exists and ``force`` is false; or it exists but is not an output of
            ``kind``; or it is, holds or lies inside one of ``inputs``.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown output kind {kind!r}")
    p = Path(path)
    target = p.resolve()
    for i in inputs:
        src = Path(i).resolve()
        if _contains(target, src) or _contains(src, target):
            raise OutputError(f"{option} {p} would overwrite the input {i}: choose another {option}")
    if not (p.exists() or p.is_symlink()):
        return
    if kind == "report" and p.is_dir() and not p.is_symlink() and not any(p.iterdir()):
        return  # an empty directory made for the report: nothing to overwrite (a bag's never exists)
    if not force:
        raise OutputError(f"{option} {p} already exists: outputs are never overwritten; choose another "
                          f"{option} or pass --force to replace it")
    if not _looks_like(p, kind):
        raise OutputError(f"{option} {p} exists and is not {KINDS[kind]}: --force replaces only a previous "
                          "output of this tool; remove it yourself or choose another path")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


@contextmanager
def staged_output(path: str | os.PathLike[str], *, force: bool, kind: str, option: str = "--out",
                  inputs: Iterable[str | os.PathLike[str]] = ()) -> Iterator[Path]:
    """Yield the staging path to write the output to; on success move it into place (replacing
    the previous output as a whole when ``force``), on an exception remove it and re-raise.

    The staging path does not exist yet (a bag writer creates its directory itself); its parent
    does. Raises OutputError when the output may not be written (:func:`check_output`) or the
    staging directory cannot be created (the message carries the OS's reason).
    """
    p = Path(path)
    check_output(p, force=force, kind=kind, option=option, inputs=inputs)
    stage_dir = p.parent / f".{p.name}.partial-{os.getpid()}"
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        if stage_dir.exists():
            _remove(stage_dir)  # a leftover of a killed run of the same pid
        stage_dir.mkdir()
    except OSError as exc:
        raise OutputError(f"{option} {p}: cannot write there ({exc.strerror or exc})") from exc
    staged = stage_dir / p.name
    try:
        yield staged
    except BaseException:
        shutil.rmtree(stage_dir, ignore_errors=True)
        raise
    try:
        if not (staged.exists() or staged.is_symlink()):
            raise OutputError(f"{option} {p}: the tool wrote nothing")
        check_output(p, force=force, kind=kind, option=option)  # again: it may have appeared meanwhile
        if kind == "file":
            os.replace(staged, p)  # atomic: the old file or the new one, never half of either
        else:
            previous = stage_dir / ".previous"
            if p.exists() or p.is_symlink():
                os.rename(p, previous)  # removed with the staging directory below
            try:
                os.rename(staged, p)
            except OSError:
                if previous.exists() or previous.is_symlink():
                    os.rename(previous, p)  # the previous output stays as it was
                raise
    except OSError as exc:
        raise OutputError(f"{option} {p}: cannot write there ({exc.strerror or exc})") from exc
    finally:
        shutil.rmtree(stage_dir, ignore_errors=True)
