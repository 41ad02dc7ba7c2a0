"""The result store of a batch: one JSON file per building, written atomically.

Layout under the store's root folder::

    manifest.json              the run configuration the results were made with
    buildings/<name>.json      one TaskOutcome per building
    detached/<name>.<pair>.json  the payload members a run keeps apart (``run_batch(detach=)``)

``<name>`` is the building id with every character outside ``[A-Za-z0-9._-]`` percent-
encoded (``"/"`` → ``%2F``, ``":"`` → ``%3A``; a leading ``"."`` → ``%2E``), so
``NL.IMBAG.Pand.0503100000013175`` stays readable; over-long names are shortened and
suffixed with a hash of the id. The id itself is stored inside the file, which is the
authority: a file whose id does not match its name is never mistaken for another building.

Every write goes through :func:`facadex.fileio.atomic_write_text`, so a file is complete
or absent; a run killed at any moment loses nothing it had finished. One run writes to a
store at a time.

A building's detached members (a bulky record that one reader needs, e.g. the LOD3 cut
the writer takes) are tied to the outcome they belong to: ``<pair>`` is the first 16 hex
digits of the SHA-256 of that outcome file's text, and readers take only the members file
named after the outcome file that stands now. A new outcome is stored in three steps: its
members file (a new name), then the outcome, then the old members file is removed. A run
killed (or a write that fails, e.g. a full disk) between any two steps leaves either the
old outcome with its own members or the new one with its own, never a mix; the leftover
is ignored by readers and deleted by :meth:`ResultStore.remove_stale_temp_files`.
Reading an outcome without them (``get(..., detached=False)``) parses only its own file.

The manifest fingerprints the options that shape the results (detector, camera model,
thresholds, input files...). Resuming into a store made with other options is refused
(:class:`ManifestMismatchError`) with a message that names the changed keys and says to
use a new folder or ``--no-resume``; mixing results from two configurations in one output
would be silently wrong.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path, PurePosixPath
from typing import Any, NamedTuple
from urllib.parse import quote

from facadex.errors import InputError, OutputError
from facadex.fileio import atomic_write_text, fetching_once, input_name, is_url, open_input, read_input_bytes
from facadex.pipeline.batch import OUTCOME_VERSION, BuildingStatus, TaskOutcome

__all__ = [
    "ManifestMismatchError",
    "ResultStore",
    "StoredStatus",
    "building_file_name",
    "input_fingerprint",
]

MANIFEST_VERSION = 1
_MAX_STEM = 160  # bytes; leaves room for the ".json" suffix and the temp-file affixes
_SAFE = re.compile(r"[A-Za-z0-9._-]")
_PAIR_DIGITS = 16  # hex digits of an outcome's hash in the name of its members file
_MEMBERS_NAME = re.compile(rf"(?P<stem>.+)\.(?P<pair>[0-9a-f]{{{_PAIR_DIGITS}}})\.json")


class ManifestMismatchError(InputError):
    """A store holds results made with other options than the ones asked for now."""


class StoredStatus(NamedTuple):
    """The status line of one stored outcome (what resuming needs, without the payload)."""

    status: BuildingStatus
    reason: str | None


def _unlinked(path: Path) -> int:
    """Remove ``path``; 1 when it was removed, 0 when it was already gone."""
    try:
        path.unlink()
        return 1
    except FileNotFoundError:
        return 0


def _removed(path: Path, what: str) -> bool:
    """Remove ``path`` (``what`` it holds, for the message); False when it was already gone.
    Raises :class:`OutputError` naming the file when it cannot be removed."""
    try:
        path.unlink()
        return True
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise OutputError(f"cannot remove {what} {path}: {exc.strerror or exc}; "
                          "check the folder's permissions, or delete the file by hand") from exc


def _id_in(text: str) -> str | None:
    """The building id an outcome file's text names, or ``None`` when it names none."""
    try:
        bid = json.loads(text).get("building_id")
    except (ValueError, AttributeError):
        return None
    return bid if isinstance(bid, str) else None


def building_file_name(building_id: str) -> str:
    """The file name (``<stem>.json``) that holds a building's outcome.

    Examples
    --------
    >>> building_file_name("NL.IMBAG.Pand.0503100000013175")
    'NL.IMBAG.Pand.0503100000013175.json'
    >>> building_file_name("tile/12:b 3")
    'tile%2F12%3Ab%203.json'
    >>> building_file_name(".hidden")
    '%2Ehidden.json'
    >>> len(building_file_name("x" * 1000)) <= _MAX_STEM + 5
    True
    """
    if not isinstance(building_id, str) or not building_id:
        raise InputError(f"a building id must be a non-empty string, got {building_id!r}")
    stem = quote(building_id, safe="-._~").replace("~", "%7E")
    if stem.startswith("."):
        stem = "%2E" + stem[1:]
    if len(stem) > _MAX_STEM:
        digest = hashlib.sha256(building_id.encode("utf-8")).hexdigest()[:16]
        stem = f"{stem[: _MAX_STEM - 17]}~{digest}"
    return stem + ".json"


_READ_BLOCK = 1 << 20  # what a fingerprint holds of a file at a time


def input_fingerprint(path: str | os.PathLike, *, content: bool = True) -> dict[str, Any]:
    """Identity of an input file for the run configuration: name, size and SHA-256.

    Put it in the ``config`` of :func:`~facadex.pipeline.batch.run_batch` (e.g.
    ``{"city_model": input_fingerprint(model_path)}``) so that resuming after the input
    changed is refused. The folder is left out, so moving the data keeps the results valid.
    ``content=False`` skips the hash (size only) for very large files. Fingerprint tables,
    not folders of thousands of images.

    ``path`` may be an fsspec URL (:mod:`facadex.fileio`), read block by block (its size
    from the store where ``content=False``); inside :func:`~facadex.fileio.fetched_once`
    a URL is read whole, once, for the parse that follows. Raises :class:`InputError`
    naming the file when it cannot be read.
    """
    path = input_name(path)
    name = PurePosixPath(str(path)).name if is_url(path) else Path(path).name
    try:
        if is_url(path) and fetching_once():  # the run parses it next: fetched once, held for the block
            data = read_input_bytes(path)
            whole: dict[str, Any] = {"name": name, "size": len(data)}
            if content:
                whole["sha256"] = hashlib.sha256(data).hexdigest()
            return whole
        with open_input(path) as fh:
            size = fh.seek(0, os.SEEK_END) if not is_url(path) else getattr(fh, "size", None)
            if not content and isinstance(size, int):
                return {"name": name, "size": size}
            if not is_url(path):
                fh.seek(0)
            # block by block, never seeked (a streamed HTTP file cannot seek, nor tell its size)
            digest, counted = hashlib.sha256(), 0
            for block in iter(lambda: fh.read(_READ_BLOCK), b""):
                counted += len(block)
                if content:
                    digest.update(block)
    except OSError as exc:
        raise InputError(f"cannot read input {path}: {exc.strerror or exc}") from exc
    out: dict[str, Any] = {"name": name, "size": counted}
    if content:
        out["sha256"] = digest.hexdigest()
    return out


def _pair_of(text: str) -> str:
    """The tag that names an outcome text's members file (a hash of the text)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:_PAIR_DIGITS]


def _canonical(config: Mapping[str, Any]) -> Any:
    try:
        return json.loads(json.dumps(dict(config), sort_keys=True, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise InputError(f"the run configuration must be JSON-serialisable: {exc}") from exc


def _fingerprint(canonical: Any) -> str:
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _changed_keys(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    lines = []
    for key in sorted(set(old) | set(new)):
        if key not in old:
            lines.append(f"{key}: (absent) -> {json.dumps(new[key])}")
        elif key not in new:
            lines.append(f"{key}: {json.dumps(old[key])} -> (absent)")
        elif old[key] != new[key]:
            lines.append(f"{key}: {json.dumps(old[key])} -> {json.dumps(new[key])}")
    return lines


class ResultStore:
    """One JSON file per building under ``root``; see the module docstring for the layout.

    Constructing a store touches nothing on disk; :meth:`prepare` (called by
    :func:`~facadex.pipeline.batch.run_batch`) creates the folders.
    """

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        self.buildings_dir = self.root / "buildings"
        self.detached_dir = self.root / "detached"
        self.manifest_path = self.root / "manifest.json"

    def __repr__(self) -> str:
        return f"ResultStore({str(self.root)!r})"

    # ----------------------------------------------------------------- set-up

    def prepare(self) -> None:
        """Create the folders, or raise :class:`OutputError` naming the unwritable path."""
        try:
            self.buildings_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create the result store {self.root}: {exc.strerror or exc}") from exc
        if not os.access(self.buildings_dir, os.W_OK):
            raise OutputError(f"cannot write to the result store {self.buildings_dir}: permission denied")

    def remove_stale_temp_files(self) -> int:
        """Delete what a process killed mid-write (or a failed write) left; returns how many.

        That is temporary files, and detached members files that belong to no stored
        outcome (written before an outcome that never was, or left beside a newer one).
        Only safe when no other run writes to this store at the same time.
        """
        removed = 0
        for folder in (self.root, self.buildings_dir, self.detached_dir):
            if not folder.is_dir():
                continue
            for path in folder.glob(".*.tmp"):
                removed += _unlinked(path)
        if self.detached_dir.is_dir():
            pairs: dict[str, str | None] = {}  # outcome file stem -> its pair tag (None: no outcome)
            for path in self.detached_dir.glob("*.json"):
                name = _MEMBERS_NAME.fullmatch(path.name)
                if name is None:
                    continue
                stem = name["stem"]
                if stem not in pairs:
                    text = self._read_text(self.buildings_dir / f"{stem}.json")
                    pairs[stem] = None if text is None else _pair_of(text)
                if pairs[stem] != name["pair"]:
                    removed += _unlinked(path)
        return removed

    # ----------------------------------------------------------------- outcomes

    def path_for(self, building_id: str) -> Path:
        """The file that holds (or will hold) a building's outcome."""
        return self.buildings_dir / building_file_name(building_id)

    def put(self, outcome: TaskOutcome) -> Path:
        """Store ``outcome`` atomically, replacing any earlier outcome of that building."""
        return self.put_json(outcome.building_id, outcome.to_json())

    def detached_path_for(self, building_id: str, text: str | None = None) -> Path | None:
        """The file that holds (or will hold) the detached payload members of a building's
        outcome: the one whose text is ``text``, by default the outcome stored now
        (``None`` when none is stored)."""
        if text is None:
            text = self._read_text(self.path_for(building_id))
            if text is None:
                return None
        return self.detached_dir / f"{building_file_name(building_id)[:-5]}.{_pair_of(text)}.json"

    @staticmethod
    def _drop_members(path: Path) -> None:
        """Remove a members file that no outcome is paired with any more."""
        try:
            path.unlink(missing_ok=True)
        except OSError:
            pass  # ignored by readers, and removed by remove_stale_temp_files

    def put_json(self, building_id: str, text: str, *, detached: str | None = None) -> Path:
        """Store an outcome already serialised with :meth:`TaskOutcome.to_json`, and its
        detached members (:func:`~facadex.pipeline.batch.detached_json`), if any.

        The batch runner uses this: workers serialise, the main process only writes.
        The members file first (named after ``text``'s hash), the outcome next, the old
        outcome's members file last (module docstring). Raises :class:`OutputError` when
        the file cannot be written, or when the file of this name already holds a
        *different* building (ids that differ only in case on a case-insensitive file
        system).
        """
        path = self.path_for(building_id)
        old_text = self._read_text(path)
        if old_text is not None:
            other = _id_in(old_text)
            if other is not None and other != building_id:
                raise OutputError(
                    f"cannot store building {building_id!r}: {path} already holds building "
                    f"{other!r} (ids that differ only in case on a case-insensitive file system?)"
                )
        apart = None if detached is None else self.detached_path_for(building_id, text)
        if apart is not None:  # first: an outcome on disk has its detached members
            atomic_write_text(apart, detached)
        written = atomic_write_text(path, text)
        if old_text is not None:  # last: until now they were the old outcome's
            old_apart = self.detached_path_for(building_id, old_text)
            if old_apart != apart:
                self._drop_members(old_apart)
        return written

    def get(self, building_id: str, *, detached: bool = True) -> TaskOutcome | None:
        """The stored outcome of a building, or ``None`` when there is none (or it is unreadable).

        ``detached=False``: without its detached members (only its own file is read)."""
        text = self._read_text(self.path_for(building_id))
        outcome = None if text is None else self._parse(text)
        if outcome is None or outcome.building_id != building_id:
            return None
        return self._joined(outcome, text) if detached else outcome

    def _joined(self, outcome: TaskOutcome, text: str) -> TaskOutcome:
        """``outcome`` (parsed from ``text``) with the detached members paired with it."""
        members = self._members(outcome.building_id, self.detached_path_for(outcome.building_id, text))
        if not members:
            return outcome
        return TaskOutcome(outcome.building_id, outcome.status, outcome.reason,
                           {**(outcome.payload or {}), **members}, outcome.seconds)

    def detached(self, building_id: str) -> dict[str, Any]:
        """The detached payload members of a building's stored outcome (``{}`` when it has
        none, or the file is unreadable or holds another building's). Reads the outcome's
        own file (small) to find which members file is its."""
        return self._members(building_id, self.detached_path_for(building_id))

    @staticmethod
    def _members(building_id: str, path: Path | None) -> dict[str, Any]:
        if path is None:
            return {}
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}
        if (not isinstance(data, dict) or data.get("facadex_detached") != OUTCOME_VERSION
                or data.get("building_id") != building_id or not isinstance(data.get("payload"), dict)):
            return {}
        return data["payload"]

    def __contains__(self, building_id: str) -> bool:
        return self.get(building_id, detached=False) is not None

    def delete(self, building_id: str) -> bool:
        """Remove a building's outcome and its detached members; returns whether there was one.

        The outcome goes first: a run killed in between leaves members that belong to no
        outcome (ignored, and removed by :meth:`remove_stale_temp_files`). Raises
        :class:`OutputError` naming the file that cannot be removed.
        """
        path = self.path_for(building_id)
        members = self.detached_path_for(building_id)
        if not _removed(path, "the stored result"):
            return False
        if members is not None:
            _removed(members, "the detached members")
        return True

    def clear(self) -> int:
        """Remove every stored outcome and the manifest; returns how many outcomes went."""
        removed = 0
        if self.buildings_dir.is_dir():
            for path in self.buildings_dir.glob("*.json"):
                path.unlink(missing_ok=True)
                removed += 1
        if self.detached_dir.is_dir():
            for path in self.detached_dir.glob("*.json"):
                path.unlink(missing_ok=True)
        self.manifest_path.unlink(missing_ok=True)
        self.remove_stale_temp_files()
        return removed

    def _files(self) -> Iterator[Path]:
        if not self.buildings_dir.is_dir():
            return iter(())
        return (p for p in sorted(self.buildings_dir.glob("*.json")) if not p.name.startswith("."))

    @staticmethod
    def _read_text(path: Path) -> str | None:
        try:
            return path.read_text(encoding="utf-8")
        except (OSError, ValueError):  # ValueError: not UTF-8
            return None

    @staticmethod
    def _parse(text: str) -> TaskOutcome | None:
        try:
            return TaskOutcome.from_json(text)
        except (ValueError, TypeError, KeyError):
            return None

    @classmethod
    def _read(cls, path: Path) -> TaskOutcome | None:
        text = cls._read_text(path)
        return None if text is None else cls._parse(text)


    def iter_outcomes(self, ids: Iterable[str] | None = None, *, detached: bool = True) -> Iterator[TaskOutcome]:
        """Stored outcomes, one at a time (payloads are never all held at once); with
        ``detached=False``, without their detached members.

        With ``ids``: the outcomes of those buildings in that order (ids without a readable
        outcome are passed over), e.g. to write the LOD3 model in request order. Without:
        every readable outcome, in file-name order. Unreadable files (hand-edited, or from
        another program) are passed over; see :meth:`scan` to find them.
        """
        if ids is not None:
            for bid in ids:
                outcome = self.get(bid, detached=detached)
                if outcome is not None:
                    yield outcome
            return
        for path in self._files():
            text = self._read_text(path)
            outcome = None if text is None else self._parse(text)
            if outcome is not None:
                yield self._joined(outcome, text) if detached else outcome

    def scan(self) -> tuple[dict[str, StoredStatus], list[Path]]:
        """Status and reason of every stored building, and the files that could not be read."""
        statuses: dict[str, StoredStatus] = {}
        unreadable: list[Path] = []
        for path in self._files():
            outcome = self._read(path)
            if outcome is None or building_file_name(outcome.building_id) != path.name:
                unreadable.append(path)
                continue
            statuses[outcome.building_id] = StoredStatus(outcome.status, outcome.reason)
        return statuses, unreadable

    def statuses(self) -> dict[str, StoredStatus]:
        """``{building_id: (status, reason)}`` for every readable stored outcome."""
        return self.scan()[0]

    def done_ids(self) -> set[str]:
        """Ids whose stored status is ``"done"``."""
        return {bid for bid, s in self.statuses().items() if s.status == "done"}

    def finished_ids(self) -> set[str]:
        """Ids that a resumed run does not redo: status ``"done"`` or ``"skipped"``.

        A skip (no panorama within reach, ...) follows from the inputs and options, which the
        manifest pins, so redoing it would give the same answer; failures are retried.
        """
        return {bid for bid, s in self.statuses().items() if s.status != "failed"}

    def __len__(self) -> int:
        return sum(1 for _ in self._files())

    # ----------------------------------------------------------------- manifest

    def read_manifest(self) -> dict[str, Any] | None:
        """The stored run configuration, or ``None`` when there is no manifest."""
        try:
            data = json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except NotADirectoryError:
            raise OutputError(f"cannot use {self.root} as the result store: a file stands where its folder "
                              "should be; move the file or choose another output") from None
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read the store manifest {self.manifest_path}: {exc}") from exc
        if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
            raise InputError(f"{self.manifest_path} is not a facadex store manifest")
        return data["config"]

    def write_manifest(self, config: Mapping[str, Any]) -> Path:
        """Record the run configuration (JSON-serialisable mapping) and its fingerprint."""
        canonical = _canonical(config)
        text = json.dumps(
            {
                "facadex_store": MANIFEST_VERSION,
                "fingerprint": _fingerprint(canonical),
                "config": canonical,
            },
            indent=2,
            sort_keys=True,
        )
        return atomic_write_text(self.manifest_path, text + "\n")

    def check_manifest(self, config: Mapping[str, Any]) -> str | None:
        """Check that results in this store were made with ``config``.

        Returns
        -------
        str or None
            ``None`` when the manifest matches; a note when the store has no manifest and no
            results yet (a fresh store: the caller writes the manifest).

        Raises
        ------
        ManifestMismatchError
            When the manifest differs (the message lists each changed key, old → new), or
            when results exist without a manifest. The message says what to do: use a new
            output folder, or run with ``--no-resume`` to redo everything in this one.
        """
        canonical = _canonical(config)
        stored = self.read_manifest()
        advice = (
            "use a new output folder, or run with --no-resume to discard them and start over "
            "in this one"
        )
        if stored is None:
            n = len(self)
            if n:
                raise ManifestMismatchError(
                    f"the result store {self.root} holds {n} building result(s) but no "
                    f"manifest, so the options they were made with are unknown; {advice}"
                )
            return f"new result store at {self.root}"
        if stored == canonical:
            return None
        changes = "; ".join(_changed_keys(stored, canonical))
        raise ManifestMismatchError(
            f"the results in {self.root} were made with other options ({changes}); {advice}"
        )
