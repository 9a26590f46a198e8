"""Where a dataset is written: a local folder, or any pyarrow / fsspec filesystem URI.

build-shards writes every file of a dataset (scene parts, done markers, shards, the
manifest) through a :class:`Store`, addressed by a POSIX path relative to the dataset
root. Writers produce a complete local file first and only then publish it:

* local folders (and ``file://``): written next to the target as
  ``<name>.<pid>-<random>.partial``, fsync'ed and renamed, so a reader never sees half a
  file (a kill can leave a ``.partial`` behind; :meth:`Store.remove_partials` sweeps them);
* other filesystems (``s3://``, ``gs://``, ``hdfs://`` through pyarrow; anything fsspec
  knows, e.g. ``az://`` or ``memory://``, when fsspec is installed): written to a local
  spool file, then uploaded in one stream. Object stores make an object visible only
  once its upload completes, so readers see whole files or nothing there too.

Credentials come from the environment as pyarrow / fsspec read them (AWS_* variables,
GOOGLE_APPLICATION_CREDENTIALS, ...); nothing here handles secrets.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path

import pyarrow as pa
import pyarrow.fs as pafs

from nova_data.errors import ConfigError

__all__ = ["Store", "redacted", "sha256_of", "shown_uri"]

_BLOCK = 1 << 20


def _sha256_stream(fh) -> str:
    digest = hashlib.sha256()
    for block in iter(lambda: fh.read(_BLOCK), b""):
        digest.update(block)
    return digest.hexdigest()


def sha256_of(path: Path) -> str:
    """Hex SHA-256 of a local file, read in 1 MiB blocks."""
    with open(path, "rb") as fh:
        return _sha256_stream(fh)


def shown_uri(uri: str) -> str:
    """A URI as messages show it: without its query, which may hold endpoint options or
    keys (``s3://bucket/ds?endpoint_override=...`` -> ``s3://bucket/ds``)."""
    return uri.partition("?")[0].rstrip("/")


def redacted(text: object, uri: str) -> str:
    """``text`` with ``uri``'s query left out wherever the URI appears in it (an error
    message of pyarrow or fsspec that quotes the URI it was given)."""
    text, query = str(text), uri.partition("?")[2]
    if not query:
        return text
    text = text.replace(uri, shown_uri(uri))
    return text.replace(query, "...")


def _filesystem(uri: str) -> tuple[pafs.FileSystem, str]:
    shown = shown_uri(uri)
    try:
        return pafs.FileSystem.from_uri(uri)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, ValueError) as arrow_error:
        try:
            import fsspec
        except ModuleNotFoundError:
            raise ConfigError(
                f"{shown}: pyarrow cannot open this URI ({redacted(arrow_error, uri)}) and "
                "fsspec is not installed; pip install fsspec (plus its backend, e.g. adlfs "
                "for az://)"
            ) from None
        try:
            fs, path = fsspec.core.url_to_fs(uri)
        except (ValueError, ImportError) as exc:
            raise ConfigError(
                f"{shown}: no filesystem for this URI ({redacted(exc, uri)})"
            ) from None
        return pafs.PyFileSystem(pafs.FSSpecHandler(fs)), path


class Store:
    """A dataset root. ``local`` is the folder when the root is on a local disk, else None."""

    def __init__(self, target: str | os.PathLike) -> None:
        text = os.fspath(target)
        self.uri = text
        if "://" not in text or text.startswith("file://"):
            self.local: Path | None = Path(text.removeprefix("file://")).absolute()
            self.fs: pafs.FileSystem = pafs.LocalFileSystem()
            self.base = self.local.as_posix()
        else:
            self.local = None
            self.fs, base = _filesystem(text)
            self.base = base.rstrip("/")

    def __repr__(self) -> str:
        return f"Store({shown_uri(self.uri)!r})"

    def path(self, rel: str) -> str:
        """The filesystem path of ``rel`` (for ``self.fs``)."""
        return f"{self.base}/{rel}" if rel else self.base

    def exists(self, rel: str) -> bool:
        return self.fs.get_file_info(self.path(rel)).type == pafs.FileType.File

    def size(self, rel: str) -> int:
        """Bytes of ``rel``, or -1 when it is missing."""
        info = self.fs.get_file_info(self.path(rel))
        return info.size if info.type == pafs.FileType.File else -1

    def read_bytes(self, rel: str) -> bytes:
        with self.fs.open_input_stream(self.path(rel)) as fh:
            return fh.read()

    def read_text(self, rel: str) -> str:
        return self.read_bytes(rel).decode()

    def open_input(self, rel: str) -> pa.NativeFile:
        """A seekable file for pyarrow readers (``pq.ParquetFile(store.open_input(rel))``)."""
        return self.fs.open_input_file(self.path(rel))

    def files(self, rel_dir: str, suffix: str = "") -> list[str]:
        """Relative paths of the files directly in ``rel_dir`` ending in ``suffix``, sorted."""
        selector = pafs.FileSelector(self.path(rel_dir), allow_not_found=True)
        prefix = self.base + "/"
        return sorted(
            info.path.removeprefix(prefix)
            for info in self.fs.get_file_info(selector)
            if info.type == pafs.FileType.File and info.path.endswith(suffix)
        )

    def dirs(self, rel_dir: str = "") -> list[str]:
        """Relative paths of the folders directly in ``rel_dir``, sorted."""
        selector = pafs.FileSelector(self.path(rel_dir), allow_not_found=True)
        prefix = self.base + "/"
        return sorted(
            info.path.removeprefix(prefix)
            for info in self.fs.get_file_info(selector)
            if info.type == pafs.FileType.Directory
        )

    def remove_partials(self, rel_dir: str) -> int:
        """Delete the ``*.partial`` files left in ``rel_dir`` by killed writers; how many."""
        stale = self.files(rel_dir, ".partial")
        for rel in stale:
            self.delete(rel)
        return len(stale)

    def delete(self, rel: str) -> None:
        if self.exists(rel):
            self.fs.delete_file(self.path(rel))

    @contextlib.contextmanager
    def writing(self, rel: str) -> Iterator[Path]:
        """Yield a local path to write ``rel`` into; it is published whole on exit.

        On an exception nothing is published and the temporary file is removed.
        """
        if self.local is not None:
            final = self.local / rel
            final.parent.mkdir(parents=True, exist_ok=True)
            # A name of its own: a task orphaned by a killed driver may still be writing
            # the same file while its rerun does.
            tmp = final.with_name(f"{final.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.partial")
        else:
            handle, name = tempfile.mkstemp(prefix="nova-data-spool-", suffix=Path(rel).suffix)
            os.close(handle)
            tmp = Path(name)
        try:
            yield tmp
            if self.local is not None:
                with open(tmp, "rb+") as fh:
                    os.fsync(fh.fileno())
                os.replace(tmp, final)
            else:
                self._upload(tmp, rel)
        finally:
            tmp.unlink(missing_ok=True)

    def _upload(self, local: Path, rel: str) -> None:
        parent = self.path(rel).rsplit("/", 1)[0]
        self.fs.create_dir(parent, recursive=True)
        try:
            with open(local, "rb") as src, self.fs.open_output_stream(self.path(rel)) as dst:
                for block in iter(lambda: src.read(_BLOCK), b""):
                    dst.write(block)
        except BaseException:
            # Closing a stream after a failed write may still publish what was sent
            # (S3 completes the upload on close): take it down again.
            with contextlib.suppress(OSError):
                self.fs.delete_file(self.path(rel))
            raise

    def write_bytes(self, rel: str, data: bytes) -> None:
        with self.writing(rel) as tmp:
            tmp.write_bytes(data)

    def write_text(self, rel: str, text: str) -> None:
        self.write_bytes(rel, text.encode())

    def sha256(self, rel: str) -> str:
        with self.fs.open_input_stream(self.path(rel)) as fh:
            return _sha256_stream(fh)
