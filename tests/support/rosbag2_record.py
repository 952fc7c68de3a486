"""Topics as Jazzy's ``ros2 bag record -a`` stores them, for bags written with rosbags.

``ros2 bag record -a`` on Jazzy records service events too: ``/<service>/_service_event``
topics of type ``<pkg>/srv/<Srv>_Event``, for every service with introspection on. For each
topic rosbag2 stores a message definition it assembles from the ``.msg``/``.srv``/``.idl``
files of the installed packages (rosbag2_cpp ``LocalMessageDefinitionSource``, Jazzy):

* a message ``pkg/msg/T``: the text of ``T.msg``, then for each type it uses (sorted by name,
  each once) ``"\\n" + "=" * 80 + "\\nMSG: <name as written>\\n"`` and that type's text,
  recursively; encoding ``ros2msg``. Without a ``.msg``, the ``.idl`` texts, each after an
  ``IDL: <name>`` line; encoding ``ros2idl``. A type name it does not understand (not
  ``pkg/T``, ``pkg/msg/T`` or ``pkg/srv/T``, e.g. an action's ``pkg/action/T_FeedbackMessage``):
  encoding ``unknown``, no text. A package it cannot find: encoding and text empty.
* a service event topic ``pkg/srv/S_Event``: the definition of the *service* ``pkg/srv/S``,
  an ``SRV: pkg/srv/S`` line then the ``.srv`` text, then its dependencies as above (each a
  ``MSG:`` section, or a ``MSG:`` line followed by ``IDL:`` sections when only an ``.idl``
  exists); encoding ``ros2msg`` or ``ros2idl`` after the last dependency found, and
  ``unknown`` for a service without dependencies (``std_srvs/srv/Trigger``).

mcap stores that as the schema of the topic's type; sqlite3 in ``message_definitions``, keyed
by the type the definition was made for (the *service* type for service events).

rosbags' Writer derives the encoding from the text (``ros2idl`` if it starts with an
``IDL:`` section, else ``ros2msg``) and keys definitions by the topic's type, so
:func:`restore_rosbag2_definitions` sets both as rosbag2 has them once the bag is closed:
in sqlite3 with an UPDATE, in mcap by rewriting the encoding of the schema records in place
(``unknown``, ``ros2idl`` and ``ros2msg`` are seven characters each, so no offset moves).
rosbag2's empty encoding cannot be written that way into an mcap: :func:`ExtraTopic.storages`
says which topics a storage can hold as rosbag2 writes them.
"""
from __future__ import annotations

import os
import re
import sqlite3
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

__all__ = ['ExtraTopic', 'cell_share', 'message_topic', 'opaque_topic', 'record_all_extras',
           'restore_rosbag2_definitions', 'rosbag2_definition', 'service_event_topic']

DELIMITER = '=' * 80 + '\n'
_TYPE_NAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$')
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
               'int32', 'uint32', 'int64', 'uint64', 'string'}
_EXT = {'MSG': '.msg', 'IDL': '.idl', 'SRV': '.srv'}


class _NotFound(Exception):
    """rosbag2's DefinitionNotFoundError."""


class _NotUnderstood(Exception):
    """rosbag2's TypenameNotUnderstoodError."""


def _prefixes(extra: Sequence[Path]) -> list[Path]:
    env = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    return [*extra, *env]


def _share_dir(package: str, prefixes: Sequence[Path]) -> Path:
    for prefix in prefixes:
        if (prefix / 'share/ament_index/resource_index/packages' / package).exists():
            return prefix / 'share' / package
    raise _NotFound(package)


def _dependencies(fmt: str, text: str, package: str) -> list[str]:
    if fmt == 'IDL':
        return sorted(set(_IDL_INCLUDE.findall(text)))
    found = set()
    for name in _MSG_FIELD_TYPE.findall(text):
        if name not in _PRIMITIVES:
            found.add(name if '/' in name else f'{package}/{name}')
    if fmt == 'SRV' and not found:
        return sorted(set(_IDL_INCLUDE.findall(text)))
    return sorted(found)


def _load(name: str, fmt: str, prefixes: Sequence[Path]) -> tuple[str, list[str]]:
    match = _TYPE_NAME.match(name)
    if not match:
        raise _NotUnderstood(name)
    package, short = match.groups()
    sub = 'srv' if fmt == 'SRV' else 'msg'
    path = _share_dir(package, prefixes) / sub / (short + _EXT[fmt])
    if not path.is_file():
        raise _NotFound(name)
    text = path.read_text()
    return text, _dependencies(fmt, text, package)


def _recursive(name: str, fmt: str, seen: set[tuple[str, str]],
               prefixes: Sequence[Path]) -> str:
    text, deps = _load(name, fmt, prefixes)
    for dep in deps:
        if (dep, fmt) not in seen:
            seen.add((dep, fmt))
            text += '\n' + DELIMITER + f'{fmt}: {dep}\n' + _recursive(dep, fmt, seen, prefixes)
    return text


def _service_definition(name: str, prefixes: Sequence[Path]) -> tuple[str, str]:
    seen = {(name, 'SRV')}
    text, deps = _load(name, 'SRV', prefixes)
    result, encoding = DELIMITER + f'SRV: {name}\n' + text, 'unknown'
    for dep in deps:
        if (dep, 'MSG') in seen:
            continue
        seen.add((dep, 'MSG'))
        # As rosbag2 does: the MSG section's head is written before the lookup that may fail.
        result += '\n' + DELIMITER + f'MSG: {dep}\n'
        try:
            result += _recursive(dep, 'MSG', seen, prefixes)
            encoding = 'ros2msg'
        except _NotFound:
            if (dep, 'IDL') not in seen:
                seen.add((dep, 'IDL'))
                result += '\n' + DELIMITER + f'IDL: {dep}\n' + _recursive(dep, 'IDL', seen,
                                                                          prefixes)
                encoding = 'ros2idl'
    return encoding, result


def rosbag2_definition(msgtype: str, *, prefixes: Sequence[Path] = ()) -> tuple[str, str]:
    """``(encoding, text)`` rosbag2 (Jazzy) stores for a topic of type ``msgtype``.

    ``prefixes`` are install prefixes searched before ``AMENT_PREFIX_PATH`` (a package is
    found where ``share/ament_index/resource_index/packages/<pkg>`` exists).
    """
    prefixes = _prefixes(prefixes)
    if '/srv/' in msgtype and msgtype.endswith('_Event'):
        msgtype = msgtype[:-len('_Event')]
    try:
        if '/srv/' in msgtype:
            return _service_definition(msgtype, prefixes)
        try:
            return 'ros2msg', _recursive(msgtype, 'MSG', set(), prefixes)
        except _NotFound:
            return 'ros2idl', (DELIMITER + f'IDL: {msgtype}\n'
                               + _recursive(msgtype, 'IDL', set(), prefixes))
    except _NotUnderstood:
        return 'unknown', ''
    except _NotFound:
        return '', ''


@dataclass
class ExtraTopic:
    """A topic added to a test bag as rosbag2 would have stored it.

    ``definition_key`` is the type its sqlite3 ``message_definitions`` row is keyed by;
    ``messages`` are CDR payloads, spread over the bag's time span when written.
    """

    topic: str
    msgtype: str
    encoding: str
    definition: str
    digest: str
    messages: list[bytes] = field(default_factory=list)
    definition_key: str = ''

    def __post_init__(self) -> None:
        if not self.definition_key:
            self.definition_key = (self.msgtype[:-len('_Event')] if self.is_service_event
                                   else self.msgtype)

    @property
    def is_service_event(self) -> bool:
        return '/srv/' in self.msgtype and self.msgtype.endswith('_Event')

    @property
    def storages(self) -> tuple[str, ...]:
        """The storages this topic can be written into exactly as rosbag2 does."""
        return ('sqlite3',) if self.encoding == '' else ('mcap', 'sqlite3')


def _cdr(typestore: object, msg: object, msgtype: str) -> bytes:
    return bytes(typestore.serialize_cdr(msg, msgtype))  # type: ignore[attr-defined]


def _event_typestore(srv_type: str, prefixes: Sequence[Path]) -> object:
    """ROS2_JAZZY plus the service's Request, Response and Event types (from its .srv)."""
    package, _, short = srv_type.split('/')
    prefixes = _prefixes(prefixes)
    store = get_typestore(Stores.ROS2_JAZZY)
    text = (_share_dir(package, prefixes) / 'srv' / f'{short}.srv').read_text()
    types: dict[str, object] = {}
    for part, half in zip(('Request', 'Response'), text.split('\n---\n' if '\n---' in text
                                                            else '---\n')):
        parsed = get_types_from_msg(half, f'{package}/msg/{short}_{part}')
        consts, fields = parsed.pop(f'{package}/msg/{short}_{part}')
        if not fields:                   # ROS 2 gives an empty structure one dummy member
            fields = [('structure_needs_at_least_one_member', (Nodetype.BASE, ('uint8', 0)))]
        types[f'{srv_type}_{part}'] = (consts, fields)
        for _, (kind, desc) in fields:   # the user's own types it uses (only in .idl here)
            if kind == Nodetype.NAME and desc not in store.fielddefs:
                pkg, sub, typ = desc.split('/')
                types.update(get_types_from_idl(
                    (_share_dir(pkg, prefixes) / sub / f'{typ}.idl').read_text()))
    seq = Nodetype.SEQUENCE
    types[f'{srv_type}_Event'] = ([], [
        ('info', (Nodetype.NAME, 'service_msgs/msg/ServiceEventInfo')),
        ('request', (seq, ((Nodetype.NAME, f'{srv_type}_Request'), 1))),
        ('response', (seq, ((Nodetype.NAME, f'{srv_type}_Response'), 1))),
    ])
    store.register(types)
    return store


def service_event_topic(service: str, srv_type: str, *, calls: int = 2,
                        prefixes: Sequence[Path] = ()) -> ExtraTopic:
    """The service events of ``calls`` calls of ``service`` (request and response sent each)."""
    store = _event_typestore(srv_type, prefixes)
    T = store.types  # type: ignore[attr-defined]
    event = f'{srv_type}_Event'
    payloads = []
    for i in range(calls):
        for kind, part in ((0, 'request'), (2, 'response')):
            info = T['service_msgs/msg/ServiceEventInfo'](
                event_type=kind, stamp=T['builtin_interfaces/msg/Time'](sec=i, nanosec=0),
                client_gid=np.arange(16, dtype=np.uint8), sequence_number=i + 1)
            body = T[f'{srv_type}_{part.capitalize()}']
            fields = {'request': [], 'response': []}
            fields[part] = [_default(store, body)]
            payloads.append(_cdr(store, T[event](info=info, **fields), event))
    encoding, text = rosbag2_definition(event, prefixes=prefixes)
    return ExtraTopic(f'{service}/_service_event', event, encoding, text,
                      store.hash_rihs01(event), payloads)  # type: ignore[attr-defined]


def _default(store: object, cls: type) -> object:
    """An instance of a message class with every field at its zero value."""
    values = {}
    fielddefs = store.fielddefs[cls.__msgtype__][1]  # type: ignore[attr-defined]
    for name, (kind, desc) in fielddefs:
        if kind == Nodetype.BASE:
            values[name] = {'bool': False, 'string': ''}.get(desc[0], 0)
        elif kind == Nodetype.NAME:
            values[name] = _default(store, store.types[desc])  # type: ignore[attr-defined]
        elif kind == Nodetype.ARRAY:
            values[name] = np.zeros(desc[1], dtype=np.uint8)
        else:
            values[name] = []
    return cls(**values)


def message_topic(topic: str, msgtype: str, messages: Sequence[bytes], *, digest: str,
                  prefixes: Sequence[Path] = ()) -> ExtraTopic:
    """A topic of ``msgtype`` holding the given CDR payloads."""
    encoding, text = rosbag2_definition(msgtype, prefixes=prefixes)
    return ExtraTopic(topic, msgtype, encoding, text, digest, list(messages))


def opaque_topic(topic: str, msgtype: str, *, count: int = 3,
                 prefixes: Sequence[Path] = ()) -> ExtraTopic:
    """A topic whose payloads are never decoded here (CDR header and a few bytes each)."""
    payloads = [b'\x00\x01\x00\x00' + struct.pack('<I', i) for i in range(count)]
    return message_topic(topic, msgtype, payloads, digest='RIHS01_' + '0' * 64,
                         prefixes=prefixes)


def cell_share(root: Path) -> Path:
    """An install prefix with ``cell_interfaces``, a package of the user's own types.

    ``srv/Calibrate.srv`` uses ``Offset``, which exists only as ``msg/Offset.idl`` (so the
    service's definition is a ``ros2idl`` one); ``msg/GripperState.msg`` is a plain message
    outside the ROS2_JAZZY typestore.
    """
    share = root / 'share'
    (share / 'ament_index/resource_index/packages').mkdir(parents=True, exist_ok=True)
    (share / 'ament_index/resource_index/packages/cell_interfaces').write_text('')
    pkg = share / 'cell_interfaces'
    (pkg / 'srv').mkdir(parents=True, exist_ok=True)
    (pkg / 'msg').mkdir(exist_ok=True)
    (pkg / 'srv/Calibrate.srv').write_text('Offset offset\n---\nbool ok\nstring message\n')
    (pkg / 'srv/Calibrate.idl').write_text(
        '#include "cell_interfaces/msg/Offset.idl"\n\nmodule cell_interfaces {\n'
        '  module srv {\n    struct Calibrate_Request {\n'
        '      cell_interfaces::msg::Offset offset;\n    };\n'
        '    struct Calibrate_Response {\n      boolean ok;\n      string message;\n'
        '    };\n  };\n};\n')
    (pkg / 'msg/Offset.idl').write_text(
        'module cell_interfaces {\n  module msg {\n    struct Offset {\n      double x;\n'
        '      double y;\n    };\n  };\n};\n')
    (pkg / 'msg/GripperState.msg').write_text(
        '# Opening of the gripper.\nstd_msgs/Header header\nfloat64 opening  # m\n'
        'bool holding\n')
    return root


def record_all_extras(prefix: Path) -> list[ExtraTopic]:
    """What ``ros2 bag record -a`` of this cell stores besides the robot's topics.

    ``prefix`` is made by :func:`cell_share`. Service events of a std_srvs service (no
    dependencies: encoding ``unknown``), of a parameter service (``ros2msg`` with ``MSG:``
    sections) and of a service whose dependency exists only as ``.idl`` (``ros2idl``); the
    user's own message type (a good definition, outside the typestore); an action's feedback
    (a type name rosbag2 does not understand: ``unknown``, empty); a type of a package that is
    not installed (empty encoding and text: sqlite3 only, see the module docstring);
    ``/rosout`` (in the typestore).
    """
    prefixes = [prefix]
    gripper_store = get_typestore(Stores.ROS2_JAZZY)
    gripper_store.register(get_types_from_msg(
        (prefix / 'share/cell_interfaces/msg/GripperState.msg').read_text(),
        'cell_interfaces/msg/GripperState'))
    T = gripper_store.types
    grip = [_cdr(gripper_store, T['cell_interfaces/msg/GripperState'](
        header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=i, nanosec=0),
                                        frame_id='gripper'),
        opening=0.01 * i, holding=bool(i % 2)), 'cell_interfaces/msg/GripperState')
        for i in range(4)]
    log_store = get_typestore(Stores.ROS2_JAZZY)
    L = log_store.types
    logs = [_cdr(log_store, L['rcl_interfaces/msg/Log'](
        stamp=L['builtin_interfaces/msg/Time'](sec=i, nanosec=0), level=20, name='trainer',
        msg=f'line {i}', file='trainer.py', function='main', line=i), 'rcl_interfaces/msg/Log')
        for i in range(3)]
    return [
        service_event_topic('/demo_recorder/start', 'std_srvs/srv/Trigger', prefixes=prefixes),
        service_event_topic('/trainer/set_parameters', 'rcl_interfaces/srv/SetParameters',
                            prefixes=prefixes),
        service_event_topic('/cell/calibrate', 'cell_interfaces/srv/Calibrate',
                            prefixes=prefixes),
        message_topic('/gripper/state', 'cell_interfaces/msg/GripperState', grip,
                      digest=gripper_store.hash_rihs01('cell_interfaces/msg/GripperState'),
                      prefixes=prefixes),
        opaque_topic('/roll/_action/feedback', 'cell_interfaces/action/Roll_FeedbackMessage',
                     prefixes=prefixes),
        opaque_topic('/vendor/status', 'vendor_msgs/msg/Status', prefixes=prefixes),
        message_topic('/rosout', 'rcl_interfaces/msg/Log', logs,
                      digest=log_store.hash_rihs01('rcl_interfaces/msg/Log'),
                      prefixes=prefixes),
    ]


def restore_rosbag2_definitions(bag: Path, storage: str, extras: Sequence[ExtraTopic]) -> None:
    """Give the closed bag's definitions of ``extras`` the encoding and key rosbag2 writes."""
    if storage == 'sqlite3':
        (db,) = bag.glob('*.db3')
        with sqlite3.connect(db) as con:
            for extra in extras:
                con.execute('UPDATE message_definitions SET topic_type = ?, encoding = ? '
                            'WHERE topic_type = ?',
                            (extra.definition_key, extra.encoding, extra.msgtype))
        con.close()
        return
    (path,) = bag.glob('*.mcap')
    wanted = {e.msgtype: e.encoding for e in extras}
    if any(len(enc) != len('ros2msg') for enc in wanted.values()):
        raise ValueError('an mcap schema encoding can only be rewritten in place with seven '
                         'characters; leave such topics out of mcap bags (ExtraTopic.storages)')
    data = bytearray(path.read_bytes())
    _patch_records(data, 8, len(data) - 8, wanted)
    path.write_bytes(bytes(data))


def _patch_records(data: bytearray, start: int, end: int, wanted: dict[str, str]) -> None:
    """Rewrite the encoding of the schema records between ``start`` and ``end`` (recursing
    into uncompressed chunks)."""
    pos = start
    while pos + 9 <= end:
        op = data[pos]
        (length,) = struct.unpack_from('<Q', data, pos + 1)
        body = pos + 9
        if op == 0x03:                                    # Schema
            (n,) = struct.unpack_from('<I', data, body + 2)
            name = bytes(data[body + 6:body + 6 + n]).decode()
            enc_at = body + 6 + n
            (m,) = struct.unpack_from('<I', data, enc_at)
            if name in wanted:
                assert m == len(wanted[name]) == 7, (name, m)
                data[enc_at + 4:enc_at + 4 + m] = wanted[name].encode()
        elif op == 0x06:                                  # Chunk: uncompressed records inside
            (n,) = struct.unpack_from('<I', data, body + 28)
            compression = bytes(data[body + 32:body + 32 + n]).decode()
            assert compression == '', 'write the test bags without compression'
            records = body + 32 + n + 8
            (size,) = struct.unpack_from('<Q', data, body + 32 + n)
            _patch_records(data, records, records + size, wanted)
        pos = body + length
