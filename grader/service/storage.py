"""Where the per-scene PNGs are kept, chosen by GRADER_IMAGE_STORE:

- `local` (default): files on disk, `<data>/images/<submission id>/<attempt>/<scene>/<kind>.png`, written before
  the database row that points at them is committed (so a row never points at a missing file). In scale-out mode
  only for machines that share that folder.
- `database`: rows of `image_blobs` (path `db:<submission id>/<attempt>/<scene>/<kind>.png`) added in the same
  transaction as their `image_files` rows: every API process and worker reaches them, nothing is written
  outside the transaction, an interrupted attempt leaves nothing behind.

Reading goes by the path's form, not the setting, so images stored before a change of setting stay readable.
"""

from __future__ import annotations

import os
import re
import shutil
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from sqlalchemy.orm import Session

from grader.service.models import ImageBlob

StoreKind = Literal["local", "database"]
#: Prefix of an image_files.path whose bytes are in image_blobs.
DB_PREFIX = "db:"


@dataclass(frozen=True)
class StoredImage:
    scene: str
    kind: str
    path: str          # relative to the data folder, or DB_PREFIX + the blob's key
    result_path: str   # relative to the submission's folder, as the result object's `images` give it
    size_bytes: int
    data: bytes | None = None  # the PNG, for the database store (added with the rows: `blobs`)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", name).lstrip(".") or "_"


class ImageStore:
    def __init__(self, data_dir: Path, kind: StoreKind = "local") -> None:
        self.data_dir = data_dir
        self.root = data_dir / "images"
        self.kind: StoreKind = kind

    def write(self, submission_id: str, attempt: int, images: dict[str, dict[str, bytes]]) -> list[StoredImage]:
        """Write one grading attempt's PNGs (replacing what an interrupted run of it left) and fsync them; for
        the database store, only name them (`blobs` gives the rows to add with the image_files rows)."""
        if self.kind == "database":
            prefix = f"{DB_PREFIX}{_safe(submission_id)}/{int(attempt)}"
            return [StoredImage(scene, kind, f"{prefix}/{_safe(scene)}/{_safe(kind)}.png",
                                f"{_safe(scene)}/{_safe(kind)}.png", len(data), data)
                    for scene, kinds in images.items() for kind, data in kinds.items()]
        folder = self.root / _safe(submission_id) / str(int(attempt))
        if folder.exists():
            shutil.rmtree(folder)
        stored = []
        for scene, kinds in images.items():
            _private_dirs(folder / _safe(scene), self.data_dir)
            for kind, data in kinds.items():
                relative = f"{_safe(scene)}/{_safe(kind)}.png"
                target = folder / relative
                _write_whole(target, data)
                stored.append(StoredImage(scene, kind, str(target.relative_to(self.data_dir)), relative, len(data)))
        return stored

    @staticmethod
    def blobs(stored: list[StoredImage]) -> list[ImageBlob]:
        """The image_blobs rows to add in the transaction that adds `stored`'s image_files rows (none for files)."""
        return [ImageBlob(path=i.path, data=i.data) for i in stored if i.path.startswith(DB_PREFIX) and i.data]

    def write_beside(self, sibling: str, kind: str, data: bytes) -> StoredImage:
        """One more PNG of a scene, beside its stored image `sibling` (an image_files path): a file written now,
        or (database) a blob to add with its row (`blobs`)."""
        if sibling.startswith(DB_PREFIX):
            path = f"{sibling.rsplit('/', 1)[0]}/{_safe(kind)}.png"
            return StoredImage("", kind, path, path.split("/", 2)[-1], len(data), data)
        target = self.path(sibling).with_name(f"{_safe(kind)}.png")
        _write_whole(target, data)
        relative = str(target.relative_to(self.data_dir.resolve()))
        return StoredImage("", kind, relative, relative, len(data))

    def read(self, session: Session, path: str) -> Path | bytes | None:
        """A stored image: its file (local), its bytes (database), None when it is not there."""
        if path.startswith(DB_PREFIX):
            blob = session.get(ImageBlob, path)
            return None if blob is None else blob.data
        file = self.path(path)
        return file if file.is_file() else None

    def remove(self, submission_id: str) -> None:
        """Delete every image file of a submission (for one whose result never committed; blobs never outlive
        a rolled-back transaction)."""
        shutil.rmtree(self.root / _safe(submission_id), ignore_errors=True)

    def path(self, relative: str) -> Path:
        """The absolute path of a stored image (always inside the data folder)."""
        path = (self.data_dir / relative).resolve()
        if not path.is_relative_to(self.data_dir.resolve()):
            raise ValueError(f"image path escapes the data folder: {relative}")
        return path


def _private_dirs(folder: Path, top: Path) -> None:
    """`folder` and its missing parents below `top`, each 0700 (made so whatever the umask); `top` itself is
    made (0700) if missing."""
    top.mkdir(mode=0o700, parents=True, exist_ok=True)
    missing = []
    while not folder.exists() and folder != top:
        missing.append(folder)
        folder = folder.parent
    for path in reversed(missing):
        path.mkdir(mode=0o700, exist_ok=True)
        os.chmod(path, 0o700)


def _write_whole(target: Path, data: bytes) -> None:
    """Write `target` (mode 0600) through a temporary file unique to this thread, fsynced and renamed over it:
    readers and concurrent writers of the same image only ever see a whole file."""
    tmp = target.with_name(f"{target.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    with os.fdopen(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, target)
