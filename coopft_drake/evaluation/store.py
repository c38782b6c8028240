"""A campaign directory: its parameters and one small file per finished run, written as each run ends.

    DIR/campaign.json            the parameters the runs were made with (refused if a rerun differs)
    DIR/runs/set1/run0000.json   {"format", "sha256", "record"}: one finished run, written atomically

A run file is written to a temporary file in the same folder, flushed to disk and moved into place with
``os.replace``, so a killed campaign leaves either the whole file or none. On reading, a file that does
not parse, whose checksum (SHA-256 of the record's canonical JSON) does not match, or whose record is not
the run expected at that place (set, run number, seed, fault) is reported and the run is done again; so
is an unreadable file (permissions, I/O error). Something other than a regular file in a run file's place
(a directory, a FIFO, a dangling link) is moved aside to ``runNNNN.json.aside-K`` (kept, never read again;
logged) and the run is done again; if it cannot be moved, the campaign is refused (CampaignParamsError:
one line naming it) before any run starts.
"""

import hashlib
import json
import logging
import os
from pathlib import Path

log = logging.getLogger("coopft_drake")

FORMAT = 1


class CampaignParamsError(ValueError):
    """The campaign directory holds runs made with other parameters."""


class CorruptRecord(ValueError):
    """A run file that cannot be trusted (unreadable, checksum mismatch, another run's record)."""


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def checksum(record: dict) -> str:
    return hashlib.sha256(canonical_json(record).encode()).hexdigest()


def write_atomic(path: Path, text: str) -> None:
    """Writes ``text`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def encode_record(record: dict) -> str:
    return json.dumps({"format": FORMAT, "sha256": checksum(record), "record": record}, allow_nan=True) + "\n"


def decode_record(text: str) -> dict:
    """The record in a run file's text; raises CorruptRecord when it cannot be trusted."""
    try:
        data = json.loads(text)
    except ValueError as e:
        raise CorruptRecord(f"not valid JSON ({e})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("record"), dict):
        raise CorruptRecord("not a run file of this format")
    if checksum(data["record"]) != data.get("sha256"):
        raise CorruptRecord("checksum mismatch")
    return data["record"]


_PROCESS_LOCKS: dict = {}
"""Campaign directories this process holds the lock of (path -> open descriptor)."""


class CampaignStore:
    """The run files of one campaign directory whose parameters are ``params`` (a JSON-able dict)."""

    def __init__(self, out_dir, params: dict):
        self.root = Path(out_dir)
        self.params = params
        self.runs_dir = self.root / "runs"

    def open(self) -> None:
        """Creates the directory and its campaign.json, or checks that the one there has the same
        parameters (raises CampaignParamsError naming the differences)."""
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock()
        manifest = self.root / "campaign.json"
        if manifest.exists():
            try:
                there = json.loads(manifest.read_text())
            except (ValueError, OSError):  # not JSON, a directory, unreadable
                raise CampaignParamsError(f"{manifest} is unreadable; use another --out or remove the directory") from None
            if there != self.params:
                keys = sorted(set(there) | set(self.params))
                diff = [
                    f"{k} {there.get(k)!r} there, {self.params.get(k)!r} now"
                    for k in keys
                    if there.get(k) != self.params.get(k)
                ]
                raise CampaignParamsError(
                    f"--out {self.root} holds a campaign with other parameters ({'; '.join(diff)}): "
                    "use another --out, or the same parameters to continue it"
                )
        elif self.runs_dir.exists() and any(self.runs_dir.rglob("*.json")):
            raise CampaignParamsError(f"--out {self.root} holds run files but no campaign.json: use another --out")
        else:
            write_atomic(manifest, json.dumps(self.params, indent=2) + "\n")
        for tmp in self.runs_dir.rglob(".*.tmp") if self.runs_dir.exists() else ():
            if tmp.is_file() or tmp.is_symlink():
                tmp.unlink(missing_ok=True)  # left by a killed campaign: never renamed, so never counted

    def _lock(self) -> None:
        """An exclusive lock on DIR/.lock for as long as this process lives: two campaigns writing one
        directory from two processes would break each other's files. The lock goes with the process (even
        a killed one); within one process, stores of one directory share it (``_PROCESS_LOCKS``)."""
        import fcntl

        key = str((self.root / ".lock").resolve())
        if key in _PROCESS_LOCKS:
            return
        fd = os.open(key, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise CampaignParamsError(f"--out {self.root} is in use by another coopft evaluate (lock {key})") from None
        _PROCESS_LOCKS[key] = fd  # kept open: closing it would release the lock

    def path(self, set_id: int, run: int) -> Path:
        return self.runs_dir / f"set{set_id}" / f"run{run:04d}.json"

    def save(self, record: dict) -> None:
        write_atomic(self.path(record["set"], record["run"]), encode_record(record))

    def read(self, set_id: int, run: int, expected: dict) -> dict:
        """The finished record of (set, run), without touching the directory; raises CorruptRecord (its
        message: why) when there is none, it is not a regular file or it cannot be trusted. ``expected``
        holds fields the record must have (e.g. seed and fault of the run's spec)."""
        p = self.path(set_id, run)
        if not os.path.lexists(p):
            raise CorruptRecord("missing")
        if not p.is_file():
            raise CorruptRecord("not a run file (a directory or another non-regular file)")
        try:
            text = p.read_text(encoding="utf-8", errors="replace")
        except OSError as e:
            raise CorruptRecord(f"unreadable ({e.strerror or e})") from None
        record = decode_record(text)
        want = {"set": set_id, "run": run, **expected}
        wrong = [k for k, v in want.items() if canonical_json(record.get(k)) != canonical_json(v)]
        if wrong:
            raise CorruptRecord(f"holds another run ({', '.join(wrong)} differ)")
        return record

    def load(self, set_id: int, run: int, expected: dict) -> dict | None:
        """:meth:`read`, for a campaign that goes on: None when there is no record or it cannot be trusted
        (logged: the run is done again); something other than a regular file in its place is moved aside."""
        p = self.path(set_id, run)
        if not os.path.lexists(p):
            return None
        if not p.is_file():
            aside = self._move_aside(p)
            log.warning(
                "%s is not a run file (a directory or another non-regular file): moved to %s; the run is done again", p, aside
            )
            return None
        try:
            return self.read(set_id, run, expected)
        except CorruptRecord as e:
            log.warning("%s: %s; the run is done again", p, e)
            return None

    def _move_aside(self, p: Path) -> Path:
        """Renames the non-file at a run file's place to the first free ``NAME.aside-K``; raises
        CampaignParamsError (one line) when it cannot."""
        k = 1
        while os.path.lexists(p.with_name(f"{p.name}.aside-{k}")):
            k += 1
        aside = p.with_name(f"{p.name}.aside-{k}")
        try:
            os.rename(p, aside)
        except OSError as e:
            raise CampaignParamsError(
                f"{p} is not a run file (a directory or another non-regular file) and cannot be moved aside "
                f"({e.strerror or e}): remove it and run the same command again"
            ) from None
        return aside
