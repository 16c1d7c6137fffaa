"""Image files on disk: `<data>/images/<submission id>/<attempt>/<scene>/<kind>.png`, written before the database row
that points at them is committed (so a row never points at a missing file)."""

from __future__ import annotations

import os
import re
import shutil
import threading
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class StoredImage:
    scene: str
    kind: str
    path: str          # relative to the data folder
    result_path: str   # relative to the submission's folder, as the result object's `images` give it
    size_bytes: int


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", name).lstrip(".") or "_"


class ImageStore:
    def __init__(self, data_dir: Path) -> None:
        self.data_dir = data_dir
        self.root = data_dir / "images"

    def write(self, submission_id: str, attempt: int, images: dict[str, dict[str, bytes]]) -> list[StoredImage]:
        """Write one grading attempt's PNGs (replacing what an interrupted run of it left) and fsync them."""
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

    def write_beside(self, sibling: Path, kind: str, data: bytes) -> str:
        """Write one more PNG of a scene into the folder of its stored image `sibling` (a path from `path()`);
        return the new image's path relative to the data folder."""
        target = sibling.with_name(f"{_safe(kind)}.png")
        _write_whole(target, data)
        return str(target.relative_to(self.data_dir.resolve()))

    def remove(self, submission_id: str) -> None:
        """Delete every image of a submission (for one whose result never committed)."""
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
