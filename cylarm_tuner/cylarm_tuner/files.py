"""Files the tools write: whole or not at all, dated, and checked writable before a run."""
from __future__ import annotations

import datetime as _dt
import os
import tempfile
from pathlib import Path


_UMASK = os.umask(0o022)   # read once, at import: os.umask can only be read by setting it
os.umask(_UMASK)


def atomic_write(path, text: str) -> None:
    """Write `text` to `path` whole or not at all: a temporary file beside it, flushed to disk,
    then renamed over it (its folder is created if missing)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)   # mkstemp's file is private (0600): not the result
        with os.fdopen(fd, 'w') as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def now() -> str:
    """The date a file carries: UTC now to the second, ISO 8601 (``SOURCE_DATE_EPOCH``
    overrides the clock, for reproducible files)."""
    epoch = os.environ.get('SOURCE_DATE_EPOCH')
    t = _dt.datetime.fromtimestamp(int(epoch), _dt.timezone.utc) if epoch else \
        _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0)
    return t.isoformat()


def check_writable(path) -> str | None:
    """Why ``path`` cannot be written (None if it can): its folder is created if missing and a
    temporary file is made and removed there, so a run never ends on an unwritable output."""
    p = Path(path)
    if p.is_dir():
        return f'{path} is a directory'
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f'.{p.name}.', suffix='.probe', dir=p.parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        return f'cannot write {path}: {exc.strerror or exc}'
    return None
