"""The model file: plain arrays in an ``.npz`` plus a versioned JSON header. Never pickled.

Layout of a model file (a zip archive written by :func:`numpy.savez`)::

    header            uint8 array: UTF-8 JSON (see below)
    <array name>      float64 arrays of the model, as listed in header["arrays"]

Header (JSON object)::

    format            "tp_gmm_core.model"
    format_version    1
    model_type        "TPGMM", "GPRTrajectoryModels", "MultiStreamGMR" or "ParametricGMM"
    n_components      K;  n_frames  P;  n_dims  D (time included)
    dim_names         list of D names, time first
    arrays            {name: shape} of every array in the file
    params            the estimator's options (reg_covar, max_iter, ...)
    fit               fitted scalars (converged, n_iter, lower_bound, ...); for TPGMM also
                      objective (what lower_bound is: tpgmm.OBJECTIVES[e_step], nats per
                      datapoint), best_iteration, log_likelihood_product and
                      log_likelihood_per_frame (training data, both in the data's
                      coordinates) and log_det_frames (mean sum_j log|det A_j|)
    training          free metadata (bags, dates, ...), JSON values only
    created           ISO 8601 time of writing;  library_version

Files are written atomically (temporary file in the same folder, fsync, rename), so a
reader sees either the old file or the new one, never a half-written one. The temporary file
``.<name>.<random>.tmp`` is locked (``flock``) while it is written; a writer killed before the
rename leaves it behind, and :func:`remove_stale_temporaries` removes such leftovers (those
no live writer holds). Loading reads a path only if it is a regular file
(:func:`read_model_file`), at most :data:`MAX_FILE_BYTES`; every member's ``.npy`` header
is checked against the JSON header and against the size its zip entry declares before its
data is inflated (never pickled objects, never more than declared); anything else is
rejected with a :class:`ValueError` of one line that names the file and the problem.
"""
from __future__ import annotations

import datetime as _dt
import io
import json
import os
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from .bounded_files import open_regular, read_at_most

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Windows: temporaries are then not locked
    fcntl = None  # type: ignore[assignment]

__all__ = [
    'FORMAT_NAME',
    'FORMAT_VERSION',
    'MAX_FILE_BYTES',
    'load_model',
    'model_from_bytes',
    'model_to_bytes',
    'read_header',
    'read_model_file',
    'register_model_type',
    'remove_stale_temporaries',
    'save_model',
]

FORMAT_NAME = 'tp_gmm_core.model'
FORMAT_VERSION = 1
MAX_FILE_BYTES = 256 * 1024 * 1024
"""Larger files are refused before being read (a model of K=100, P=10, D=20 is ~3 MB); so are
files that would expand beyond it (compressed members, declared array sizes)."""

_REGISTRY: dict[str, type] = {}


def register_model_type(cls: type) -> type:
    """Class decorator: make ``cls`` loadable by :func:`load_model` under ``cls.model_type``."""
    _REGISTRY[cls.model_type] = cls  # type: ignore[attr-defined]
    return cls


def _json_safe(value: Any, where: str) -> Any:
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{where} must hold JSON values only (finite numbers, strings, lists, '
                         f'dicts): {exc}') from None


def model_to_bytes(model: Any, *, training: Mapping[str, Any] | None = None) -> bytes:
    """The model file's bytes (what :func:`save_model` writes and the model topic carries)."""
    from . import __version__
    params, fit_info, arrays = model._get_state()
    k, p, d = model.dims
    header = {
        'format': FORMAT_NAME,
        'format_version': FORMAT_VERSION,
        'model_type': model.model_type,
        'n_components': int(k),
        'n_frames': int(p),
        'n_dims': int(d),
        'dim_names': list(model.dim_names_),
        'arrays': {name: list(np.shape(a)) for name, a in arrays.items()},
        'params': _json_safe(params, 'params'),
        'fit': _json_safe(fit_info, 'fit'),
        'training': _json_safe(dict(training or getattr(model, 'training_metadata_', {}) or {}),
                               'training metadata'),
        'created': _dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds'),
        'library_version': __version__,
    }
    if 'header' in arrays:
        raise ValueError("'header' is reserved and cannot be an array name")
    buf = io.BytesIO()
    header_json = json.dumps(header, sort_keys=True).encode('utf-8')
    header_bytes = np.frombuffer(header_json, dtype=np.uint8)
    np.savez(buf, header=header_bytes,
             **{name: np.ascontiguousarray(a, dtype=np.float64) for name, a in arrays.items()})
    return buf.getvalue()


def save_model(model: Any, path: str | os.PathLike[str], *,
               training: Mapping[str, Any] | None = None) -> Path:
    """Write ``model`` to ``path`` atomically; returns the path.

    The bytes go to a temporary file in the destination folder, are flushed to disk, then
    the file is renamed over ``path``: a crash leaves the previous file intact.
    """
    path = Path(path)
    data = model_to_bytes(model, training=training)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        if fcntl is not None:
            # a live write: remove_stale_temporaries leaves it alone
            fcntl.flock(fd, fcntl.LOCK_EX)
        with os.fdopen(fd, 'wb') as tmp:
            tmp.write(data)
            tmp.flush()
            os.fsync(tmp.fileno())
            os.replace(tmp_name, path)       # still locked: never taken for a stale leftover
    except BaseException:
        try:
            os.unlink(tmp_name)
        except FileNotFoundError:
            pass
        raise
    try:
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:  # pragma: no cover - fsync of a folder is not supported everywhere
        pass
    return path


def remove_stale_temporaries(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files an interrupted :func:`save_model` of ``path`` left behind.

    A writer killed between creating ``.<name>.<random>.tmp`` and the rename leaves that
    partial file next to the model (the model itself is intact). Files still locked by a live
    writer are kept. Returns the removed paths; errors (missing folder, permissions) are
    ignored, nothing else is touched.
    """
    path = Path(path)
    removed: list[Path] = []
    try:
        candidates = sorted(path.parent.glob(f'.{path.name}.*.tmp'))
    except OSError:
        return removed
    for tmp in candidates:
        try:
            fd = os.open(tmp, os.O_RDONLY)
        except OSError:
            continue
        try:
            if fcntl is not None:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    continue                     # being written right now
            try:
                os.unlink(tmp)
                removed.append(tmp)
            except OSError:
                pass
        finally:
            os.close(fd)
    return removed


def read_model_file(path: str | os.PathLike[str]) -> bytes:
    """The bytes of a model file: a regular file of at most :data:`MAX_FILE_BYTES`.

    A FIFO, a device, a socket or a folder is refused without being opened blocking or read
    (:func:`tp_gmm_core.bounded_files.open_regular`); the size limit holds while reading.

    Raises
    ------
    ValueError
        ``"model file '<path>': not a regular file (a FIFO); refused"``, ``cannot read``
        (missing, permissions) or larger than the limit.
    """
    what = f'model file {os.fspath(path)!r}'
    with open_regular(path, what) as f:
        size = os.fstat(f.fileno()).st_size
        if size > MAX_FILE_BYTES:
            raise ValueError(f'{what}: {size} bytes is larger than the {MAX_FILE_BYTES} accepted')
        data = read_at_most(f, MAX_FILE_BYTES, what)
    return data


def _open(source: str | os.PathLike[str] | bytes, what: str) -> IO[bytes]:
    data = (bytes(source) if isinstance(source, (bytes, bytearray, memoryview))
            else read_model_file(source))
    if len(data) > MAX_FILE_BYTES:
        raise ValueError(f'{what}: {len(data)} bytes is larger than the {MAX_FILE_BYTES} accepted')
    if not data.startswith(b'PK'):
        raise ValueError(f'{what}: not a model file (not an .npz archive; pickled or other '
                         'content is never loaded)')
    return io.BytesIO(data)


def _members(archive: zipfile.ZipFile, what: str) -> dict[str, zipfile.ZipInfo]:
    """The archive's members by array name; ValueError if they would expand beyond the limit.

    A compressed member can expand a thousandfold: the sizes the entries declare are summed
    before anything is inflated (and :func:`_read_npy` never reads past them).
    """
    infos = archive.infolist()
    expanded = sum(info.file_size for info in infos)
    if expanded > MAX_FILE_BYTES:
        raise ValueError(f'{what}: expands to {expanded} bytes when decompressed, '
                         f'more than the {MAX_FILE_BYTES} accepted')
    members: dict[str, zipfile.ZipInfo] = {}
    for info in infos:
        name = info.filename[:-4] if info.filename.endswith('.npy') else info.filename
        if name in members:
            raise ValueError(f'{what}: array {name!r} is stored twice')
        members[name] = info
    return members


def _read_npy(archive: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, dtype: np.dtype,
              shape: list[int] | None) -> NDArray[Any]:
    """One member as an array of ``dtype`` (and ``shape`` if given), checked before its data.

    Its ``.npy`` header is read first (bounded by numpy's ``max_header_size``): a dtype
    holding objects (a pickle), another dtype or shape, or data longer than the size its
    zip entry declares is refused before a byte of data is inflated; the data is read
    into an array of exactly that size, never more.
    """
    with archive.open(info) as f:
        version = np.lib.format.read_magic(f)
        readers = {(1, 0): np.lib.format.read_array_header_1_0,
                   (2, 0): np.lib.format.read_array_header_2_0}
        if version not in readers:
            raise ValueError(f'array {name!r}: .npy format version {version} is not supported')
        stored_shape, fortran, stored = readers[version](f)
        if stored.hasobject:
            raise ValueError(f'array {name!r} holds Python objects (pickled); never loaded')
        if stored != dtype:
            raise ValueError(f'array {name!r} has dtype {stored}, expected {dtype}')
        if shape is not None and list(stored_shape) != list(shape):
            raise ValueError(f'array {name!r} has shape {stored_shape} by its .npy header, '
                             f'the header says {tuple(shape)}')
        nbytes = int(np.prod(stored_shape, dtype=object)) * stored.itemsize
        if f.tell() + nbytes != info.file_size:
            raise ValueError(
                f'array {name!r}: its data ({nbytes} bytes by its .npy header) expands beyond '
                f'the {info.file_size} bytes its zip entry declares; refused before inflating it'
                if f.tell() + nbytes > info.file_size else
                f'array {name!r}: its zip entry declares {info.file_size} bytes, its .npy '
                f'header {f.tell() + nbytes}; damaged')
        data = bytearray(nbytes)
        view, got = memoryview(data), 0
        while got < nbytes and (n := f.readinto(view[got:])):     # CRC checked at the end
            got += n
    if got != nbytes:
        raise EOFError(f'array {name!r}: {got} of its {nbytes} bytes of data')
    return np.frombuffer(data, dtype=stored).reshape(stored_shape, order='F' if fortran else 'C')


def _read_json_header(archive: zipfile.ZipFile, members: dict[str, zipfile.ZipInfo],
                      what: str) -> dict[str, Any]:
    if 'header' not in members:
        raise ValueError(f'{what}: no header; not a tp_gmm_core model file')
    try:
        raw = _read_npy(archive, members['header'], 'header', np.dtype(np.uint8), None)
    except ValueError as exc:
        raise ValueError(f'{what}: the header must be a 1-D uint8 array of JSON text '
                         f'({exc})') from None
    if raw.ndim != 1:
        raise ValueError(f'{what}: the header must be a 1-D uint8 array of JSON text')
    try:
        header = json.loads(raw.tobytes().decode('utf-8'))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f'{what}: the header is not valid JSON ({exc})') from None
    _check_header(header, what)
    return header


def _read_arrays(archive: zipfile.ZipFile, members: dict[str, zipfile.ZipInfo],
                 header: dict[str, Any], what: str) -> dict[str, NDArray[np.float64]]:
    declared = header['arrays']
    n_values = sum(int(np.prod(shape, dtype=object)) for shape in declared.values())
    if 8 * n_values > MAX_FILE_BYTES:
        raise ValueError(f'{what}: the header declares arrays of {8 * n_values} bytes, '
                         f'more than the {MAX_FILE_BYTES} accepted')
    extra = sorted(set(members) - set(declared) - {'header'})
    missing = sorted(set(declared) - set(members))
    if extra or missing:
        raise ValueError(f'{what}: arrays do not match the header (missing {missing}, '
                         f'unexpected {extra})')
    arrays: dict[str, NDArray[np.float64]] = {}
    for name, shape in declared.items():
        arr = _read_npy(archive, members[name], name, np.dtype(np.float64), shape)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f'{what}: array {name!r} contains NaN or infinite values')
        arrays[name] = arr
    return arrays


def _read(source: str | os.PathLike[str] | bytes
          ) -> tuple[dict[str, Any], dict[str, NDArray[np.float64]], str]:
    what = ('model bytes' if isinstance(source, (bytes, bytearray, memoryview))
            else f'model file {os.fspath(source)!r}')
    stream = _open(source, what)
    try:
        with zipfile.ZipFile(stream) as archive:
            members = _members(archive, what)
            header = _read_json_header(archive, members, what)
            arrays = _read_arrays(archive, members, header, what)
    except ValueError as exc:
        msg = ' '.join(str(exc).split())
        if not msg.startswith(what):
            msg = f'{what}: {msg}'
        raise ValueError(msg) from None
    except (zipfile.BadZipFile, EOFError, OSError, KeyError, MemoryError, RuntimeError,
            NotImplementedError, TypeError, AttributeError, OverflowError, IndexError,
            UnicodeDecodeError, SyntaxError, zipfile.LargeZipFile) as exc:
        detail = ' '.join(str(exc).split())[:200]
        raise ValueError(f'{what}: damaged or truncated ({type(exc).__name__}: {detail})') \
            from None
    return header, arrays, what


def _check_header(header: Any, what: str) -> None:
    if not isinstance(header, dict):
        raise ValueError(f'{what}: the header must be a JSON object')
    if header.get('format') != FORMAT_NAME:
        raise ValueError(f'{what}: format {header.get("format")!r} is not {FORMAT_NAME!r}')
    version = header.get('format_version')
    if version != FORMAT_VERSION:
        raise ValueError(f'{what}: format version {version!r} is not supported (this library '
                         f'reads version {FORMAT_VERSION}); retrain or convert the model')
    for key in ('n_components', 'n_frames', 'n_dims'):
        v = header.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1 or v > 100_000:
            raise ValueError(f'{what}: header field {key!r} must be a positive integer, got {v!r}')
    names = header.get('dim_names')
    if not isinstance(names, list) or len(names) != header['n_dims'] \
            or not all(isinstance(n, str) for n in names):
        raise ValueError(f'{what}: dim_names must list {header["n_dims"]} strings')
    arrays = header.get('arrays')
    if not isinstance(arrays, dict) or not all(
            isinstance(s, list)
            and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in s)
            for s in arrays.values()):
        raise ValueError(f'{what}: header field "arrays" must map names to shapes')
    for key in ('params', 'fit', 'training'):
        if not isinstance(header.get(key, {}), dict):
            raise ValueError(f'{what}: header field {key!r} must be a JSON object')
    if not isinstance(header.get('model_type'), str):
        raise ValueError(f'{what}: header field "model_type" is missing')


def read_header(source: str | os.PathLike[str] | bytes) -> dict[str, Any]:
    """The validated JSON header of a model file (arrays checked too)."""
    header, _, _ = _read(source)
    return header


def load_model(source: str | os.PathLike[str] | bytes, *,
               expected_type: type | None = None) -> Any:
    """Load any registered model from a file path or the file's bytes.

    Parameters
    ----------
    source : path or bytes
        A model file written by :func:`save_model`, or its bytes (the model topic).
    expected_type : type, optional
        Refuse a file holding another model type.

    Raises
    ------
    ValueError
        If the file is missing, truncated, pickled, of another format version, or holds
        arrays of the wrong shape, non-finite values or non-SPD covariances.
    """
    header, arrays, what = _read(source)
    model_type = header['model_type']
    cls = _REGISTRY.get(model_type)
    if cls is None:
        raise ValueError(f'{what}: unknown model type {model_type!r} (known: {sorted(_REGISTRY)})')
    if expected_type is not None and not issubclass(cls, expected_type):
        raise ValueError(f'{what}: holds a {model_type}, not a {expected_type.__name__}; '
                         'use tp_gmm_core.load_model to load any model type')
    try:
        model = cls._from_state(header, arrays)
    except ValueError as exc:
        raise ValueError(f'{what}: {exc}') from None
    except (TypeError, KeyError, IndexError, AttributeError, OverflowError) as exc:
        # e.g. "fit": {"n_iter": null}: valid JSON, not a value the model can take
        raise ValueError(f'{what}: the header holds a value of the wrong type or range '
                         f'({type(exc).__name__}: {exc})') from None
    return model


def model_from_bytes(data: bytes, *, expected_type: type | None = None) -> Any:
    """:func:`load_model` for the bytes of a model file (e.g. received on ``/tp_gmm/model``)."""
    return load_model(bytes(data), expected_type=expected_type)
