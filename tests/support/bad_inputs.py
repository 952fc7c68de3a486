"""The bad-input suite's cases: a table of generators, and what each case is checked by.

Every :class:`Case` makes one bad input from good files (:class:`Sources`) and names the
documented behaviour: ``reason``, a fragment of the one-line reason it gets, ``''`` for an
input that is accepted (a bag trained on, a model loaded, then checked to give no NaN), or
None where either is right (random damage that may miss everything that matters).
``kind`` says which check runs it (in a child bounded in time and memory,
:mod:`bounded_run`):

``'bag'``    the bag is ``<data_root>/bags/demo_bad`` (a folder or a ``.mcap``/``.db3``
             file) beside two good bags; :func:`train_case` trains on the folder. A bad bag
             must be skipped with its reason in the answer and in the header, the good ones
             trained on, the model finite.
``'numeric'`` ``bad_numerics.numeric_case``: Eq. 5, GMR and the retrievals on frames,
             times or stored numbers that are finite but odd: finite results or a one-line
             ``ValueError``, never a silent NaN.
``'model'``  :func:`load_model_case` loads the file by path and, if it is a regular file, by
             its bytes (the model topic): a one-line ``ValueError`` naming the file, or a
             model whose products are finite (and unit quaternions for a pose model).

To add a case, append a ``Case`` to :data:`CASES` (or a kind and its check function for a new
operation); ``tests/faults/test_bad_input.py`` runs each as its own test.
"""
from __future__ import annotations

import functools
import io
import json
import os
import pickle
import shutil
import socket
import sqlite3
import struct
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from bad_numerics import numeric_case, numeric_cases

__all__ = ['CASES', 'Case', 'Sources', 'load_model_case', 'make_sources', 'run_bad_folder',
           'run_case', 'train_case', 'warm']

BAD_BAG = 'demo_bad'
"""Name of the bad bag in ``<data_root>/bags`` (``bags/demo_bad`` in answers)."""

TRAINING = {'bag_dir': 'bags', 'output_path': 'models/m.npz', 'n_components': 2,
            'resample_rate': 20.0, 'min_datapoints': 20, 'max_iter': 30}
"""The trainer's parameters for the bag cases: small and fast (2 s demonstrations)."""


@dataclass(frozen=True)
class Sources:
    """Good files every case starts from, in ``folder`` (written once per test session by
    :func:`make_sources`)."""

    folder: Path

    @property
    def model(self) -> Path:
        return self.folder / 'model.npz'

    @property
    def pose_model(self) -> Path:
        return self.folder / 'pose_model.npz'

    @property
    def good_bags(self) -> Path:
        return self.folder / 'good'

    @property
    def demo(self) -> Any:
        """The demonstration bad bags are made of (a tp_gmm_core.tasks.Demonstration)."""
        return _demos()[2]


@functools.lru_cache(maxsize=1)
def _demos() -> list[Any]:
    from synthetic_bags import make_demos
    return make_demos(3, seed=23, duration=2.0, rate=50.0)


@dataclass(frozen=True)
class Case:
    """One bad input: how to make it, how it is checked, what it must get."""

    name: str
    kind: str
    make: Callable[[Sources, Path], Path]
    reason: str | None


# ------------------------------------------------------------------------- sources
def make_sources(folder: Path) -> Sources:
    """The good model files and bags, in ``folder``."""
    from tp_gmm_core import PoseTPGMM
    from tp_gmm_core.tasks import (
        approach_place_demo,
        demonstration_place_situations,
        place_dataset_from_demos,
    )

    from fault_helpers import small_model
    from synthetic_bags import write_demo_bag
    src = Sources(folder)
    folder.mkdir(parents=True, exist_ok=True)
    small_model(src.model, duration=2.0)
    rng = np.random.default_rng(3)
    demos = [approach_place_demo(s, rng=rng, rate=5.0)
             for s in demonstration_place_situations(rng, 4)]
    X, A, b, lengths = place_dataset_from_demos(demos)
    PoseTPGMM(3, max_iter=10).fit(X, A, b, lengths=lengths).save(src.pose_model)
    for i, demo in enumerate(_demos()[:2]):
        write_demo_bag(src.good_bags / f'demo_{i + 1:03d}', demo)
    return src


def warm() -> None:
    """One good training and model load, so that every lazy import and cache (the typestore,
    the YAML parser, the fits' modules) is made once in the worker, not in every child."""
    import tempfile

    from synthetic_bags import make_demos, write_demo_bag
    with tempfile.TemporaryDirectory(prefix='bad_input_warm_') as tmp:
        for i, demo in enumerate(make_demos(2, seed=1, duration=2.0, rate=50.0)):
            write_demo_bag(Path(tmp) / 'bags' / f'demo_{i}', demo,
                           storage=('mcap', 'sqlite3')[i])
        result = train_case(tmp)
        assert result['success'], result['message']
        load_model_case(os.path.join(tmp, 'models', 'm.npz'))


# ---------------------------------------------------------------- the check functions
def _products_finite(model: Any) -> bool:
    """No silent NaN: the model's products for frames it accepts are finite (and unit)."""
    from tp_gmm_core import PoseTPGMM
    from tp_gmm_core.tasks import Dough, task_frames
    if isinstance(model, PoseTPGMM):
        A = np.tile(np.eye(4), (model.n_frames_, 1, 1))
        b = np.zeros((model.n_frames_, 4))
        means = model.product(A, b).means
        norms = np.linalg.norm(means[:, 4:], axis=1)
        return bool(np.all(np.isfinite(means)) and np.allclose(norms, 1.0, atol=1e-12))
    A, b = task_frames(Dough(0.6, 0.1, 0.5), 1)
    product = model.product(A[0], b[0])
    return bool(np.all(np.isfinite(product.means)) and np.all(np.isfinite(product.covariances)))


def load_model_case(path: str) -> dict[str, Any]:
    """Load a model by path, then (a regular file) by bytes; what each gave."""
    from tp_gmm_core import load_model
    out: dict[str, Any] = {}
    sources: list[tuple[str, Any]] = [('path', path)]
    if os.path.isfile(path) and not os.path.islink(path) and os.path.getsize(path) < 1 << 26:
        sources.append(('bytes', Path(path).read_bytes()))
    for how, source in sources:
        try:
            model = load_model(source)
        except ValueError as exc:
            out[how] = {'accepted': False, 'message': str(exc)}
            continue
        out[how] = {'accepted': True, 'finite': _products_finite(model)}
    return out


def train_case(root: str) -> dict[str, Any]:
    """Train on ``<root>/bags``; the answer, and the header's and model's view of it."""
    from tp_gmm_core import load_model, read_header
    from tp_gmm_nodes.training import TrainingConfig, TrainingError, train
    try:
        result = train(TrainingConfig(data_root=root, **TRAINING))
    except TrainingError as exc:
        return {'success': False, 'message': str(exc)}
    training = read_header(result.path)['training']
    return {'success': True, 'message': result.message, 'skipped': training['skipped'],
            'bags': training['bags'], 'finite': _products_finite(load_model(result.path))}


def run_case(name: str, folder: str, sources: str) -> dict[str, Any]:
    """Make case ``name`` in ``folder`` and check it (in the bounded child: the making too).

    A bag case is made beside hard links of the good bags and trained on; what comes back
    says whether reading left the bags as they were and what ``models/`` holds.
    """
    from fault_helpers import tree_digest
    case, src, root = _BY_NAME[name], Sources(Path(sources)), Path(folder)
    if case.kind == 'numeric':
        path = case.make(src, root / 'model.npz')
        return {'value': numeric_case(str(path)), 'path': str(path)}
    if case.kind != 'bag':
        path = case.make(src, root / 'model.npz')
        return {'value': load_model_case(str(path)), 'path': str(path)}
    shutil.copytree(src.good_bags, root / 'bags', copy_function=os.link)
    bag = case.make(src, root / 'bags' / BAD_BAG)
    before = tree_digest(root / 'bags')
    value = train_case(str(root))
    return {'value': value, 'bag': bag.relative_to(root).as_posix(),
            'untouched': tree_digest(root / 'bags') == before,
            'models': sorted(p.name for p in (root / 'models').glob('*'))}


def run_bad_folder(folder: str, sources: str, every: int) -> dict[str, Any]:
    """A folder of every ``every``-th refused bag case only, beside a previous model: the
    training's answer, the bags' names and whether the model and its folder stayed as they
    were."""
    from fault_helpers import file_digest
    src, root = Sources(Path(sources)), Path(folder)
    cases = [c for c in CASES if c.kind == 'bag' and c.reason][::every]
    names = [case.make(src, root / 'bags' / f'bad_{i:02d}').relative_to(root).as_posix()
             for i, case in enumerate(cases)]
    (root / 'models').mkdir()
    shutil.copy(src.model, root / 'models' / 'm.npz')
    digest = file_digest(root / 'models' / 'm.npz')
    value = train_case(str(root))
    return {'value': value, 'cases': [[c.name, c.reason, n] for c, n in zip(cases, names)],
            'model_kept': file_digest(root / 'models' / 'm.npz') == digest,
            'models': sorted(p.name for p in (root / 'models').glob('*'))}


# ------------------------------------------------------------------------ bytes
def zstd_rle(n_bytes: int, declare: int | None = None) -> bytes:
    """A zstd frame of RLE blocks that expands to ``n_bytes`` zeros (4 bytes per 128 KiB).

    ``declare`` is the content size its header states (none if None): the frame
    ``n_bytes / 32768`` bytes long that asks for gigabytes.
    """
    block = 128 * 1024
    n_blocks = max(1, n_bytes // block)
    head = b'\x00\x38' if declare is None else b'\xc0\x38' + struct.pack('<Q', declare)
    blocks = [((block << 3) | 2 | (i == n_blocks - 1)).to_bytes(3, 'little') + b'\x00'
              for i in range(n_blocks)]
    return struct.pack('<I', 0xFD2FB528) + head + b''.join(blocks)


MCAP_MAGIC = b'\x89MCAP0\r\n'


def mcap_records(data: bytes) -> list[tuple[int, bytes]]:
    """The top-level records ``(opcode, body)`` of an mcap file."""
    pos, out = 8, []
    while pos + 9 <= len(data) - 8:
        (length,) = struct.unpack_from('<Q', data, pos + 1)
        out.append((data[pos], data[pos + 9:pos + 9 + length]))
        pos += 9 + length
    return out


def mcap_bytes(records: list[tuple[int, bytes]]) -> bytes:
    return MCAP_MAGIC + b''.join(bytes([op]) + struct.pack('<Q', len(body)) + body
                                 for op, body in records) + MCAP_MAGIC


def chunk_record(compression: str, data: bytes, declared: int) -> bytes:
    """The body of a chunk record holding ``data`` compressed with ``compression``, declaring
    ``declared`` uncompressed bytes (CRC 0: not checked)."""
    name = compression.encode()
    return (struct.pack('<QQQI', 0, 0, declared, 0) + struct.pack('<I', len(name)) + name
            + struct.pack('<Q', len(data)) + data)


def _mcap_of(bag: Path) -> Path:
    return next(bag.glob('*.mcap'))


def _insert_before_data_end(mcap: Path, op: int, body: bytes) -> None:
    records = mcap_records(mcap.read_bytes())
    end = next(i for i, (o, _) in enumerate(records) if o == 0x0F)
    mcap.write_bytes(mcap_bytes(records[:end] + [(op, body)] + records[end:]))


def _flip_bits(path: Path, seed: int, n: int, start: float = 0.0) -> None:
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(seed)
    first = int(len(data) * start)
    for pos in rng.integers(first, len(data), n):
        data[pos] ^= 1 << int(rng.integers(8))
    path.write_bytes(bytes(data))


# ------------------------------------------------------------------------- bag cases
def _bag(src: Sources, bag: Path, **options: Any) -> Path:
    from synthetic_bags import write_demo_bag
    return write_demo_bag(bag, src.demo, **options)


def _with_metadata(text: str | bytes) -> Callable[[Sources, Path], Path]:
    def make(src: Sources, bag: Path) -> Path:
        _bag(src, bag)
        data = text.encode() if isinstance(text, str) else text
        (bag / 'metadata.yaml').write_bytes(data)
        return bag
    return make


def _truncated_mcap(fraction: float) -> Callable[[Sources, Path], Path]:
    def make(src: Sources, bag: Path) -> Path:
        _bag(src, bag)
        mcap = _mcap_of(bag)
        data = mcap.read_bytes()
        mcap.write_bytes(data[:int(len(data) * fraction)])
        return bag
    return make


def _flipped(storage: str, seed: int, n: int, start: float = 0.0
             ) -> Callable[[Sources, Path], Path]:
    def make(src: Sources, bag: Path) -> Path:
        _bag(src, bag, storage=storage)
        _flip_bits(next(bag.glob('*.mcap' if storage == 'mcap' else '*.db3')), seed, n, start)
        return bag
    return make


def _sqlite_rows(sql: str) -> Callable[[Sources, Path], Path]:
    """A sqlite3 bag whose tables are copied without their constraints, then ``sql`` run."""
    def make(src: Sources, bag: Path) -> Path:
        _bag(src, bag, storage='sqlite3')
        con = sqlite3.connect(next(bag.glob('*.db3')))
        con.executescript('CREATE TABLE m2 AS SELECT * FROM messages; DROP TABLE messages; '
                          'ALTER TABLE m2 RENAME TO messages; CREATE TABLE t2 AS SELECT * '
                          'FROM topics; DROP TABLE topics; ALTER TABLE t2 RENAME TO topics; '
                          + sql)
        con.commit()
        con.close()
        return bag
    return make


def _definition(text: str) -> Callable[[Sources, Path], Path]:
    """A sqlite3 bag whose stored definition of PoseStamped is ``text`` (the messages are
    real PoseStamped)."""
    return _sqlite_rows("UPDATE message_definitions SET encoded_message_definition = '"
                        + text.replace("'", "''") + "', encoding = 'ros2msg' WHERE topic_type "
                        "= 'geometry_msgs/msg/PoseStamped';")


def _chunk_bomb(compression: str, declared: int, payload: Callable[[], bytes]
                ) -> Callable[[Sources, Path], Path]:
    """A good bag with one more chunk: ``payload()`` compressed data declaring ``declared``
    bytes."""
    def make(src: Sources, bag: Path) -> Path:
        _bag(src, bag)
        _insert_before_data_end(_mcap_of(bag), 0x06, chunk_record(compression, payload(),
                                                                  declared))
        return bag
    return make


def _lz4_zeros(n: int) -> bytes:
    from lz4.frame import compress
    return compress(bytes(n))


def _special(kind: str, which: str) -> Callable[[Sources, Path], Path]:
    """A bag whose ``which`` file (``'metadata.yaml'``, ``'.mcap'``, ``'.db3'``) is a FIFO,
    a socket or a link to a device."""
    def make(src: Sources, bag: Path) -> Path:
        storage = 'sqlite3' if which == '.db3' else 'mcap'
        _bag(src, bag, storage=storage)
        target = bag / which if which == 'metadata.yaml' else next(bag.glob('*' + which))
        target.unlink()
        _make_special(target, kind)
        return bag
    return make


def _make_special(path: Path, kind: str) -> None:
    if kind == 'fifo':
        os.mkfifo(path)
    elif kind == 'device':
        os.symlink('/dev/zero', path)
    elif kind == 'socket':
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(os.fspath(path))
        sock.close()
    else:
        path.mkdir()


def _compressed(mode: str, storage: str, bomb: bytes | None = None
                ) -> Callable[[Sources, Path], Path]:
    """A bag zstd-compressed as rosbag2 does it, per ``'message'`` (sqlite3: one tool pose
    replaced by ``bomb``) or per ``'file'`` (the file replaced by ``bomb``)."""
    def make(src: Sources, bag: Path) -> Path:
        from backports import zstd
        _bag(src, bag, storage=storage)
        meta = bag / 'metadata.yaml'
        text = meta.read_text().replace("compression_format: ''", 'compression_format: zstd')
        text = text.replace("compression_mode: ''", f'compression_mode: {mode}')
        if mode == 'message':
            con = sqlite3.connect(next(bag.glob('*.db3')))
            con.create_function('zc', 1, lambda data: zstd.compress(bytes(data)))
            con.execute('UPDATE messages SET data = zc(data)')
            if bomb is not None:
                con.execute('UPDATE messages SET data = ? WHERE id = 5', (bomb,))
            con.commit()
            con.close()
        else:
            plain = next(bag.glob('*.mcap'))
            packed = plain.with_name(plain.name + '.zstd')
            packed.write_bytes(zstd.compress(plain.read_bytes()) if bomb is None else bomb)
            plain.unlink()
            text = text.replace(f'- {plain.name}', f'- {packed.name}')
        meta.write_text(text)
        return bag
    return make


def _truncated_metadata(src: Sources, bag: Path) -> Path:
    _bag(src, bag)
    text = (bag / 'metadata.yaml').read_text()
    (bag / 'metadata.yaml').write_text(text[:len(text) // 2])
    return bag


def _lock_fifo(src: Sources, bag: Path) -> Path:
    """A good bag beside a FIFO where its recording lock file would be."""
    _bag(src, bag)
    os.mkfifo(bag.parent / f'.{bag.name}.recording')
    return bag


def _sparse_metadata(src: Sources, bag: Path) -> Path:
    _bag(src, bag)
    with open(bag / 'metadata.yaml', 'ab') as f:
        f.truncate(20 * 1024 * 1024)
    return bag


def _bare_file(data: bytes, suffix: str) -> Callable[[Sources, Path], Path]:
    def make(src: Sources, bag: Path) -> Path:
        path = bag.with_suffix(suffix)
        path.write_bytes(data)
        return path
    return make


def _nested_yaml(depth: int) -> str:
    return 'rosbag2_bagfile_information: ' + '[' * depth + ']' * depth + '\n'


_ALIAS_BOMB = ('a: &a ["x","x","x","x","x","x","x","x","x"]\n'
               + ''.join(f'{c}: &{c} [*{p},*{p},*{p},*{p},*{p},*{p},*{p},*{p},*{p}]\n'
                         for p, c in zip('abcdefgh', 'bcdefghi'))
               + 'rosbag2_bagfile_information: {storage_identifier: mcap, '
                 'relative_file_paths: *i}\n')


def _pose_bag(**options: Any) -> Callable[[Sources, Path], Path]:
    def make(src: Sources, bag: Path) -> Path:
        return _bag(src, bag, **options)
    return make


def _restamped(src: Sources, bag: Path, change: Callable[[np.ndarray], np.ndarray]) -> Path:
    """The demonstration with its times changed (the tool poses keep their order)."""
    from dataclasses import replace
    return _bag_of_demo(replace(src.demo, t=change(np.asarray(src.demo.t))), bag)


def _bag_of_demo(demo: Any, bag: Path) -> Path:
    from synthetic_bags import write_demo_bag
    return write_demo_bag(bag, demo)


BAG_CASES = [
    # metadata.yaml
    Case('metadata.yaml binary', 'bag', _with_metadata(bytes(range(256)) * 4),
         'metadata.yaml is garbage (binary data, not text)'),
    Case('metadata.yaml not YAML', 'bag', _with_metadata('a: [b\n  c: }'),
         'metadata.yaml is garbage (not YAML'),
    Case('metadata.yaml not rosbag2', 'bag', _with_metadata('- 1\n- 2\n'),
         'metadata.yaml is garbage (no rosbag2_bagfile_information'),
    Case('metadata.yaml nested 100000 deep', 'bag', _with_metadata(_nested_yaml(100_000)),
         'metadata.yaml is garbage (nested deeper than'),
    Case('metadata.yaml alias bomb', 'bag', _with_metadata(_ALIAS_BOMB),
         'metadata.yaml is garbage (YAML aliases'),
    Case('metadata.yaml a FIFO', 'bag', _special('fifo', 'metadata.yaml'),
         'metadata.yaml is not a regular file (a FIFO)'),
    Case('metadata.yaml a link to /dev/zero', 'bag', _special('device', 'metadata.yaml'),
         'metadata.yaml is not a regular file (a character device)'),
    Case('metadata.yaml 20 MiB', 'bag', _sparse_metadata, 'metadata.yaml is too large'),
    Case('metadata.yaml truncated', 'bag', lambda src, bag: _truncated_metadata(src, bag),
         None),
    Case('a FIFO as the recording lock file', 'bag', _lock_fifo, ''),
    # storage files
    Case('an empty .mcap', 'bag', _bare_file(b'', '.mcap'), 'is empty'),
    Case('a .mcap of random bytes', 'bag',
         _bare_file(np.random.default_rng(5).bytes(4096), '.mcap'), 'not an mcap file'),
    Case('a .db3 of random bytes', 'bag',
         _bare_file(np.random.default_rng(6).bytes(4096), '.db3'),
         'not a readable sqlite3 database'),
    Case('sqlite3 without a messages table', 'bag',
         _sqlite_rows('DROP TABLE messages;'), 'no topics or messages table'),
    Case('mcap truncated to 30 %', 'bag', _truncated_mcap(0.3), 'damaged'),
    Case('mcap truncated to 95 %', 'bag', _truncated_mcap(0.95), None),
    Case('mcap bit flips in the chunk', 'bag', _flipped('mcap', 1, 12, 0.05), None),
    Case('sqlite3 bit flips', 'bag', _flipped('sqlite3', 2, 40), None),
    Case('mcap a FIFO', 'bag', _special('fifo', '.mcap'), 'is not a regular file (a FIFO)'),
    Case('sqlite3 a FIFO', 'bag', _special('fifo', '.db3'), 'is not a regular file (a FIFO)'),
    Case('mcap a socket', 'bag', _special('socket', '.mcap'),
         'is not a regular file (a socket)'),
    Case('mcap a link to /dev/zero', 'bag', _special('device', '.mcap'),
         'is not a regular file (a character device)'),
    # huge declared sizes, bombs
    Case('mcap chunk: zstd expanding to 4 GiB, declaring 4 GiB', 'bag',
         _chunk_bomb('zstd', 1 << 20, lambda: zstd_rle(1 << 32, declare=1 << 32)),
         'expands beyond the 1048576 bytes its chunk declares'),
    Case('mcap chunk: zstd expanding to 4 GiB, declaring nothing', 'bag',
         _chunk_bomb('zstd', 1 << 20, lambda: zstd_rle(1 << 32)),
         'expands beyond the 1048576 bytes its chunk declares'),
    Case('mcap chunk: lz4 expanding to 64 MiB, declaring 1 kB', 'bag',
         _chunk_bomb('lz4', 1000, lambda: _lz4_zeros(1 << 26)),
         'expands beyond the 1000 bytes its chunk declares'),
    Case('mcap chunk declaring 1 TiB', 'bag',
         _chunk_bomb('zstd', 1 << 40, lambda: zstd_rle(1 << 17)),
         'declares 1099511627776 bytes uncompressed'),
    Case('mcap record declaring 2**62 bytes', 'bag', lambda src, bag: _insert_raw(
        src, bag, bytes([0x06]) + struct.pack('<Q', 1 << 62)), 'damaged'),
    Case('zstd per message', 'bag', _compressed('message', 'sqlite3'), ''),
    Case('zstd per message: one declaring 4 GiB', 'bag',
         _compressed('message', 'sqlite3', zstd_rle(1 << 32, declare=1 << 32)),
         'declares 4294967296 bytes, more than'),
    Case('zstd per message: one expanding beyond what it declares', 'bag',
         _compressed('message', 'sqlite3', zstd_rle(1 << 32, declare=100)),
         'it does not decompress'),
    Case('zstd per message: one declaring nothing', 'bag',
         _compressed('message', 'sqlite3', zstd_rle(1 << 20)), 'declares no size'),
    Case('zstd per file', 'bag', _compressed('file', 'mcap'), ''),
    Case('zstd per file: expanding beyond what it declares', 'bag',
         _compressed('file', 'mcap', zstd_rle(1 << 32, declare=1 << 20)),
         'expands beyond the 1048576 bytes its frame declares'),
    # wrong definitions, sqlite rows
    Case('PoseStamped stored as two floats', 'bag', _definition('float64 a\nfloat64 b\n'),
         'cannot be decoded'),
    Case('PoseStamped stored with a string pose', 'bag',
         _definition('std_msgs/Header header\nstring pose\n'), 'cannot be decoded'),
    Case('PoseStamped stored with other field names', 'bag',
         _definition('std_msgs/Header head\ngeometry_msgs/Pose where\n'),
         'messages on /wam/tool_pose are not geometry_msgs/msg/PoseStamped'),
    Case('sqlite3 NULL timestamps', 'bag',
         _sqlite_rows('UPDATE messages SET timestamp = NULL WHERE id % 7 = 0;'),
         'with a NULL or non-integer timestamp'),
    Case('sqlite3 every timestamp NULL', 'bag',
         _sqlite_rows('UPDATE messages SET timestamp = NULL;'),
         'with a NULL or non-integer timestamp'),
    Case('sqlite3 text timestamps', 'bag',
         _sqlite_rows("UPDATE messages SET timestamp = 'soon' WHERE id % 5 = 0;"),
         'with a NULL or non-integer timestamp'),
    Case('sqlite3 data an integer of 10**12', 'bag',
         _sqlite_rows('UPDATE messages SET data = 1000000000000 WHERE id = 3;'),
         'no data'),
    Case('sqlite3 NULL topic ids and names', 'bag',
         _sqlite_rows('UPDATE topics SET id = NULL, name = NULL WHERE id = 1;'),
         'topics table'),
    # poses and stamps
    Case('NaN tool poses', 'bag', _pose_bag(nan_tool_indices=[10, 11]),
         'hold NaN or infinite positions'),
    Case('NaN dough pose', 'bag', _pose_bag(nan_dough=True), 'frames with NaN'),
    Case('reversed stamps', 'bag', lambda src, bag: _restamped(src, bag, lambda t: t[::-1]),
         ''),
    Case('every stamp the same', 'bag',
         lambda src, bag: _restamped(src, bag, lambda t: np.zeros_like(t)), 'at one instant'),
    Case('repeated stamps', 'bag',
         lambda src, bag: _restamped(src, bag, lambda t: np.repeat(t[::2], 2)[:len(t)]), ''),
]


def _insert_raw(src: Sources, bag: Path, raw: bytes) -> Path:
    """A good bag with ``raw`` bytes before its data end record."""
    _bag(src, bag)
    mcap = _mcap_of(bag)
    records = mcap_records(mcap.read_bytes())
    end = next(i for i, (o, _) in enumerate(records) if o == 0x0F)
    head = mcap_bytes(records[:end])[:-8]
    mcap.write_bytes(head + raw + mcap_bytes(records[end:])[8:])
    return bag


# ----------------------------------------------------------------------- model cases
def _model_content(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    with np.load(path, allow_pickle=False) as npz:
        content = {k: npz[k] for k in npz.files}
    return content, json.loads(content['header'].tobytes())


def _npz(content: dict[str, Any], header: dict[str, Any] | None = None) -> bytes:
    content = dict(content)
    if header is not None:
        content['header'] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **content)
    return buf.getvalue()


def _model_bytes(change: Callable[[Sources], bytes]) -> Callable[[Sources, Path], Path]:
    def make(src: Sources, path: Path) -> Path:
        path.write_bytes(change(src))
        return path
    return make


def _truncated_model(fraction: float) -> Callable[[Sources, Path], Path]:
    return _model_bytes(lambda src: src.model.read_bytes()[:int(src.model.stat().st_size
                                                                 * fraction)])


def _flipped_model(seed: int) -> Callable[[Sources, Path], Path]:
    def make(src: Sources, path: Path) -> Path:
        path.write_bytes(src.model.read_bytes())
        _flip_bits(path, seed, 6)
        return path
    return make


class _Marker:
    """Unpickling this would create a file: proof that something was unpickled."""

    def __reduce__(self) -> tuple[Any, ...]:
        return (open, (os.path.join(os.environ.get('BAD_INPUT_MARKER', '/nonexistent'),
                                    'UNPICKLED'), 'w'))


def _pickled_inside(src: Sources) -> bytes:
    content, _ = _model_content(src.model)
    return _npz(dict(content, priors=np.array([_Marker()], dtype=object)))


def _member_bomb(src: Sources, n_values: int, declare: int | None) -> bytes:
    """The model with a ``log_likelihood_trace`` of ``n_values`` zeros (the JSON header and
    the .npy header say so), deflated; its zip entry declares ``declare`` uncompressed bytes
    (its true size if None)."""
    content, header = _model_content(src.model)
    content.pop('log_likelihood_trace')
    header = dict(header, arrays=dict(header['arrays'], log_likelihood_trace=[n_values]))
    content['header'] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, 'w', compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in content.items():
            with zf.open(f'{name}.npy', 'w') as f:
                np.lib.format.write_array(f, np.asarray(arr), allow_pickle=False)
        with zf.open('log_likelihood_trace.npy', 'w') as f:
            np.lib.format.write_array_header_1_0(f, {'descr': '<f8', 'fortran_order': False,
                                                     'shape': (n_values,)})
            zeros = bytes(1 << 20)
            for start in range(0, 8 * n_values, 1 << 20):
                f.write(zeros[:min(1 << 20, 8 * n_values - start)])
    data = bytearray(buf.getvalue())
    if declare is not None and declare < 8 * n_values:   # and the CRC of what it declares:
        npy = io.BytesIO()                               # zipfile finds no fault in it
        np.lib.format.write_array_header_1_0(npy, {'descr': '<f8', 'fortran_order': False,
                                                   'shape': (n_values,)})
        prefix = (npy.getvalue() + bytes(declare))[:declare]
        _set_declared_size(data, b'log_likelihood_trace.npy', declare, zlib.crc32(prefix))
    elif declare is not None:
        _set_declared_size(data, b'log_likelihood_trace.npy', declare)
    return bytes(data)


def _set_declared_size(data: bytearray, name: bytes, size: int, crc: int | None = None) -> None:
    """Make the local header and the central directory entry of member ``name`` declare
    ``size`` uncompressed bytes (and CRC ``crc`` if given; a zip without zip64 extras)."""
    for signature, name_at, crc_at in ((b'PK\x03\x04', 30, 14), (b'PK\x01\x02', 46, 16)):
        pos = data.find(signature)
        while pos >= 0:
            if bytes(data[pos + name_at:pos + name_at + len(name)]) == name:
                if crc is not None:
                    struct.pack_into('<I', data, pos + crc_at, crc)
                struct.pack_into('<I', data, pos + crc_at + 8, size)
            pos = data.find(signature, pos + 4)


def _shape_bomb(src: Sources) -> bytes:
    """The model with a member whose .npy header declares 10**9 values (8 GB) in a file of
    a few bytes, while the JSON header declares the true shape."""
    content, header = _model_content(src.model)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, 'w') as zf:
        for name, arr in content.items():
            with zf.open(f'{name}.npy', 'w') as f:
                if name == 'means':
                    np.lib.format.write_array_header_1_0(
                        f, {'descr': '<f8', 'fortran_order': False, 'shape': (10 ** 9,)})
                    f.write(bytes(64))
                else:
                    np.lib.format.write_array(f, np.asarray(arr), allow_pickle=False)
    return buf.getvalue()


def _non_unit_pose_model(src: Sources) -> bytes:
    content, _ = _model_content(src.pose_model)
    means = content['means'].copy()
    means[..., 4:] *= 1.0 + 5e-4                     # within the load tolerance (1e-3)
    return _npz(dict(content, means=means))


def _special_model(kind: str) -> Callable[[Sources, Path], Path]:
    def make(src: Sources, path: Path) -> Path:
        _make_special(path, kind)
        return path
    return make


def _sparse_model(src: Sources, path: Path) -> Path:
    with open(path, 'wb') as f:
        f.write(src.model.read_bytes())
        f.truncate(300 * 1024 * 1024)
    return path


MODEL_CASES = [
    Case('model truncated to half', 'model', _truncated_model(0.5), 'damaged or truncated'),
    Case('model truncated to 10 bytes', 'model', _truncated_model(0.0005),
         'damaged or truncated'),
    Case('model bit flips (seed 1)', 'model', _flipped_model(1), None),
    Case('model bit flips (seed 2)', 'model', _flipped_model(2), None),
    Case('model a raw pickle', 'model', _model_bytes(lambda src: pickle.dumps(_Marker())),
         'not a model file (not an .npz archive'),
    Case('model with a pickle inside', 'model', _model_bytes(_pickled_inside), 'pickle'),
    Case('model zip bomb: a member declaring 300 MB', 'model',
         _model_bytes(lambda src: _member_bomb(src, 1000, 300_000_000)), 'expands to'),
    Case('model zip member inflating beyond its declared size', 'model',
         _model_bytes(lambda src: _member_bomb(src, 3_000_000, 1000)),
         'expands beyond the 1000 bytes its zip entry declares'),
    Case('model .npy header declaring 8 GB', 'model', _model_bytes(_shape_bomb),
         "array 'means' has shape (1000000000,) by its .npy header"),
    Case('model 300 MB (sparse)', 'model', _sparse_model, 'is larger than the'),
    Case('model a FIFO', 'model', _special_model('fifo'), 'not a regular file (a FIFO)'),
    Case('model a link to /dev/zero', 'model', _special_model('device'),
         'not a regular file (a character device)'),
    Case('model a folder', 'model', _special_model('folder'),
         'not a regular file (a folder)'),
    Case('model a socket', 'model', _special_model('socket'),
         'not a regular file (a socket)'),
    Case('pose model with quaternions off unit by 5e-4', 'model',
         _model_bytes(_non_unit_pose_model), ''),
]

CASES: list[Case] = BAG_CASES + MODEL_CASES + numeric_cases(Case)
"""Every case the suite runs (the numeric ones: ``bad_numerics``)."""
_BY_NAME = {case.name: case for case in CASES}
