"""One output-folder rule for every command, and atomic writes.

Every command that writes a folder claims its ``--out`` through :func:`claim_dir`; every
command that writes one file claims it through :func:`claim_file`. The rule:

- All checks run before anything is touched: ``--resume`` with ``--overwrite``, an ``--out``
  that is a file, an ``--out`` that is (or holds) one of the command's inputs, an occupied
  folder without ``--resume``/``--overwrite``.
- A folder a command writes gets a marker, ``.clutterkit.json``: the *kind* of command that
  wrote it (``dataset``, ``run``, ``predictions``, ``evaluation``, ``grasps``, ``fused``…) and
  the top-level names that command owns there.
- ``--overwrite`` replaces only a folder whose marker has the same kind, and only when every
  top-level entry in it is one the marker names; it then deletes exactly those entries. A
  folder holding anything else (a user's file, another command's output) is refused with the
  foreign names listed. Folders written before markers existed are recognised by their
  ``legacy`` signature file (e.g. ``dataset.json``) under the same all-entries-owned rule.
- ``--resume`` needs a folder of the same kind; the command checks its own resume state.
- A claimed folder is locked (``flock`` on the folder itself) for the life of the process
  and of its forked workers, so a second concurrent run into it fails in one line.

Atomic writes: :func:`atomic_write_bytes` / ``_text`` / ``_json`` and :func:`copy_file`
write a temp file in the same folder and rename it, so a reader never sees half a file. An
``OSError`` of any write becomes one :class:`UserError` line through :func:`write_error`
(a full disk: "no space left on the device"); other writers use it too. ``within=ROOT``
makes the folders between ``ROOT`` and the file but never ``ROOT`` itself, so a worker whose
output folder was removed meanwhile fails instead of bringing the folder back.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from clutterkit.errors import UserError

MARKER = ".clutterkit.json"


# ----------------------------------------------------------------------------- atomic I/O


def _file_mode() -> int:
    """The mode a plain ``open()`` would give a new file under the current umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


_FILE_MODE = _file_mode()  # read once: os.umask can only be read by setting it


def _make_parents(path: Path, within: Path | None) -> None:
    """Make ``path``'s missing parent folders: all of them, or (``within`` given) only those
    below ``within``, one level at a time, so a missing ``within`` raises FileNotFoundError."""
    if within is None:
        path.parent.mkdir(parents=True, exist_ok=True)
        return
    folder = Path(within)
    for name in path.parent.relative_to(folder).parts:
        folder = folder / name
        folder.mkdir(exist_ok=True)  # never parents=True: a removed `within` stays removed


def atomic_write(path: Path, write: Callable[[Path], None], *,
                 within: Path | None = None) -> None:
    """Call ``write(tmp)`` for a temp path beside ``path``, then rename it onto ``path``.

    The file gets the usual permissions (0666 less the umask), not mkstemp's 0600. Missing
    parent folders are made; with ``within``, only those below ``within`` (which must exist
    and is never created). A disk that is full or a folder that cannot be written raises
    :class:`UserError` naming ``path`` (:func:`write_error`).
    """
    path = Path(path)
    try:
        _make_parents(path, within)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as err:
        raise write_error(path, err) from None
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except OSError as err:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise write_error(path, err) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: Path, data: bytes, *, within: Path | None = None) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    atomic_write(path, lambda tmp: tmp.write_bytes(data), within=within)


def atomic_write_text(path: Path, text: str, *, within: Path | None = None) -> None:
    """Atomic UTF-8 text write (see :func:`atomic_write`)."""
    atomic_write_bytes(path, text.encode("utf-8"), within=within)


def copy_file(src: Path, dst: Path) -> None:
    """Copy the file ``src`` to ``dst`` atomically (see :func:`atomic_write`).

    A source that cannot be read raises :class:`UserError` naming ``src``; a destination
    that cannot be written (a full disk, a read-only folder) one naming ``dst``.
    """
    try:
        source = open(src, "rb")  # closed below, after the copy
    except OSError as err:
        raise UserError(f"{src}: cannot read it ({err.strerror or err})") from None

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as target:
            shutil.copyfileobj(source, target)

    with source:
        atomic_write(dst, write)


def atomic_write_json(path: Path, obj: Any, *, compact: bool = False,
                      within: Path | None = None) -> None:
    """Atomic JSON write, keys in insertion order, indented for people (``compact``: for
    machines, no whitespace). NaN and infinity are refused (they are not JSON).
    ``within``: see :func:`atomic_write`."""
    try:
        text = (json.dumps(obj, separators=(",", ":"), allow_nan=False) if compact
                else json.dumps(obj, indent=1, allow_nan=False))
    except ValueError as err:
        raise UserError(f"{path}: refusing to write a non-finite number ({err})") from None
    atomic_write_text(path, text + "\n", within=within)


def write_error(path: Path, err: OSError) -> UserError:
    """The one-line :class:`UserError` for ``err``, raised while writing ``path`` (the one
    place that words a full disk, a read-only folder, a removed parent)."""
    if err.errno == errno.ENOSPC:
        return UserError(f"{path}: no space left on the device")
    if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return UserError(f"{path}: permission denied (read-only or not yours)")
    if err.errno in (errno.ENOTDIR, errno.ENOENT):
        return UserError(f"{path}: cannot be written (a parent is not a folder, or was removed)")
    return UserError(f"{path}: cannot be written ({err.strerror})")


# ----------------------------------------------------------------------------- claims


@dataclass
class Claim:
    """A claimed output folder: ``state`` is ``"new"``, ``"resumed"`` or ``"replaced"``.

    The folder stays locked until :meth:`release` or the process (and its forked children)
    ends.
    """

    path: Path
    kind: str
    state: str
    owned: tuple[str, ...]
    made_folder: bool = False  # the claim created ``path`` (it did not exist before)
    _fd: int | None = field(default=None, repr=False)

    def release(self) -> None:
        """Drop the lock (the folder stays)."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None

    def discard(self) -> None:
        """Undo a fresh claim after its command failed: delete what the command wrote there
        (only the ``owned`` names and the marker), and the folder itself when the claim made
        it and it is now empty. A claim that resumed or replaced something is left alone.

        For commands that cannot resume (``synth merge``, ``augment``, ``fuse``): a bad input
        found half-way through leaves no half output that would block the next try.
        """
        if self.state != "new":
            return
        for name in (*self.owned, MARKER):
            path = self.path / name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            elif path.exists() or path.is_symlink():
                path.unlink(missing_ok=True)
        if self.made_folder:
            with contextlib.suppress(OSError):
                self.path.rmdir()  # only when empty: anything else there stays


def _resolved(path: Path) -> Path:
    return Path(os.path.abspath(os.path.expanduser(path))).resolve()


def _check_inputs(out: Path, inputs: Iterable[Path | str], flag: str) -> None:
    target = _resolved(out)
    for item in inputs:
        src = _resolved(Path(item))
        if target == src or target in src.parents:
            raise UserError(f"{flag} {out}: is or holds the input {item}; choose another folder")


def read_marker(folder: Path) -> dict | None:
    """The marker of ``folder`` (a dict with ``kind`` and ``owned``), or None."""
    path = Path(folder) / MARKER
    if not path.is_file():
        return None
    try:
        marker = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(marker, dict) or not isinstance(marker.get("kind"), str):
        return None
    if not isinstance(marker.get("owned"), list):
        return None
    return marker


def written_kind(folder: Path) -> str | None:
    """The kind of command that wrote ``folder`` (from its marker), or None."""
    marker = read_marker(folder)
    return marker["kind"] if marker else None


def _owned_names(folder: Path, kind: str, owned: Sequence[str], legacy: str | None) -> set | None:
    """Names this kind may delete in ``folder``, or None when ``folder`` is not of ``kind``."""
    marker = read_marker(folder)
    if marker is not None:
        if marker["kind"] != kind:
            return None
        return {str(n) for n in marker["owned"]} | set(owned) | {MARKER}
    if legacy is not None and (folder / legacy).exists():
        return set(owned) | {MARKER}
    return None


def check_dir(out: Path | str, kind: str, *, owned: Sequence[str], resume: bool | None = None,
              overwrite: bool = False, inputs: Iterable[Path | str] = (),
              legacy: str | None = None, flag: str = "--out") -> str:
    """Check (without touching anything) that ``out`` may be claimed; return the state the
    claim would have (``"new"``, ``"resumed"``, ``"replaced"``) or raise :class:`UserError`.

    ``owned``: the top-level names this command writes in ``out`` (files and folders).
    ``resume``: the command's ``--resume`` flag; None for a command that has none (its
    refusal of a non-empty folder then offers only ``--overwrite``).
    ``legacy``: a file whose presence marks an output of this kind written before markers.
    """
    out = Path(out)
    offer_resume = resume is not None
    resume = bool(resume)
    if resume and overwrite:
        raise UserError("--resume and --overwrite exclude each other: pick one")
    _check_inputs(out, inputs, flag)
    if out.exists() and not out.is_dir():
        raise UserError(f"{flag} {out}: exists and is not a folder")
    try:
        entries = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    except OSError as err:
        raise write_error(out, err) from None
    if not entries:
        if resume:
            raise UserError(f"--resume: {out} holds nothing to resume")
        return "new"
    names = _owned_names(out, kind, owned, legacy)
    found = written_kind(out)
    if not resume and not overwrite:
        raise UserError(f"{flag} {out}: folder exists and is not empty; pass --overwrite to "
                        "replace it" + (" or --resume to continue it" if found == kind and offer_resume
                           else "")
                        + " (or choose another folder)")
    if names is None:
        what = f"a clutterkit {found} folder" if found else "not a folder clutterkit wrote"
        action = "resume" if resume else "replace"
        raise UserError(f"{flag} {out}: {what}, not a {kind} folder; refusing to {action} it "
                        "(choose another folder)")
    if resume:
        return "resumed"
    foreign = [n for n in entries if n not in names and not n.startswith(f".{MARKER}.")]
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise UserError(f"--overwrite: {out} also holds files clutterkit did not write there "
                        f"({shown}); refusing to delete anything (move them or choose another "
                        "folder)")
    return "replaced"


def claim_dir(out: Path | str, kind: str, *, owned: Sequence[str], resume: bool | None = None,
              overwrite: bool = False, inputs: Iterable[Path | str] = (),
              legacy: str | None = None, flag: str = "--out") -> Claim:
    """Claim ``out`` for a command of ``kind`` (see the module doc): check, then lock, then
    delete what ``--overwrite`` replaces, then write the marker. Returns the :class:`Claim`.

    Run every other check of the command first: this is the first step that touches disk.
    """
    out = Path(out)
    state = check_dir(out, kind, owned=owned, resume=resume, overwrite=overwrite,
                      inputs=inputs, legacy=legacy, flag=flag)
    made_folder = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out, os.O_RDONLY)
    except OSError as err:
        raise write_error(out, err) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise UserError(f"{flag} {out}: another clutterkit process is writing there; wait for "
                        "it to finish or choose another folder") from None
    claim = Claim(out, kind, state, tuple(owned), made_folder, fd)
    try:
        if state == "replaced":
            keep = {MARKER}
            for entry in sorted(out.iterdir()):
                if entry.name in keep:
                    continue
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                else:
                    entry.unlink()
        owned_now = set(owned)
        previous = read_marker(out)
        if state == "resumed" and previous:
            owned_now |= {str(n) for n in previous["owned"]}
        atomic_write_json(out / MARKER, {"kind": kind, "owned": sorted(owned_now)})
    except OSError as err:
        claim.release()
        raise write_error(out, err) from None
    except BaseException:
        claim.release()
        raise
    return claim


def inside_output(path: Path | str) -> tuple[Path, str] | None:
    """The nearest folder at or above ``path`` that clutterkit wrote (marker or a dataset
    manifest), with its kind; None when there is none."""
    here = _resolved(Path(path))
    for folder in (here, *here.parents):
        kind = written_kind(folder)
        if kind is not None:
            return folder, kind
        if (folder / "dataset.json").is_file() and (folder / "annotations").is_dir():
            return folder, "dataset"
    return None


def claim_file(path: Path | str, *, overwrite: bool = False,
               inputs: Iterable[Path | str] = (), flag: str = "--out") -> Path:
    """Check that one output file may be written at ``path`` and make its folder.

    Refused: a folder at ``path``; a path inside a folder another clutterkit command wrote
    (a dataset's images, a run); an input; an existing file without ``overwrite``. Returns
    ``path``. Write it with :func:`atomic_write` afterwards.
    """
    path = Path(path)
    _check_inputs(path, inputs, flag)
    if path.is_dir():
        raise UserError(f"{flag} {path}: is a folder; name a file")
    owner = inside_output(path.parent)
    if owner is not None:
        raise UserError(f"{flag} {path}: inside the clutterkit {owner[1]} folder {owner[0]}; "
                        "write it elsewhere")
    if path.exists() and not overwrite:
        raise UserError(f"{flag} {path}: file exists; pass --overwrite to replace it")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise write_error(path.parent, err) from None
    return path
