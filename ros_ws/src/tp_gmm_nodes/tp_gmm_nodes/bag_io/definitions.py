"""The message definitions a bag stores -> the types that decode the topics asked for.

A recorder stores, with every topic, the definition of its type as it found it. rosbag2
(Jazzy) writes ``ros2msg`` (a ``.msg`` text, then ``MSG: <type>`` sections of the types it
uses) or ``ros2idl`` (``IDL: <type>`` sections); for a service event topic
(``/<service>/_service_event``, type ``<pkg>/srv/<Srv>_Event``) the *service's* text after an
``SRV: <pkg>/srv/<Srv>`` line, with encoding ``ros2msg``, ``ros2idl`` or ``unknown``; for a type
name it does not understand (an action's topics) encoding ``unknown`` and no text; for a type
it found no file of, nothing at all. Such a topic is not needed to train, and it must not make
the bag unreadable: :func:`resolve_types` decodes the topics asked for and lists every topic
whose definition cannot be turned into a type (and whose type is not in the ``ROS2_JAZZY``
typestore either) as *ignored*, each with a short reason. A definition stored in the bag wins
over the typestore's, as the messages were serialized with it.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from .records import default_typestore

__all__ = ['Definition', 'DefinitionError', 'TypeResolution', 'parse_definition',
           'resolve_types']

SECTION = '=' * 80 + '\n'
"""The line rosbag2 puts before each ``MSG:``/``IDL:``/``SRV:`` section of a definition."""


@dataclass(frozen=True)
class Definition:
    """A type's definition as stored in a bag: encoding (``'ros2msg'``, ``'ros2idl'``,
    ``'unknown'``, ``''``, ...) and text."""

    encoding: str = ''
    text: str = ''


class DefinitionError(ValueError):
    """A stored definition that gives no type; ``str()`` is a short reason."""


def parse_definition(msgtype: str, definition: Definition) -> dict[str, Any]:
    """The types (rosbags ``Typesdict``) a stored definition of ``msgtype`` defines.

    Raises
    ------
    DefinitionError
        With a short reason: no text, a service's definition (service events), an encoding
        other than ``ros2msg``/``ros2idl``, a text that does not parse or defines no
        ``msgtype``.
    """
    from rosbags.typesys import get_types_from_idl, get_types_from_msg
    text, encoding = definition.text, definition.encoding
    if not text.strip():
        how = f'encoding {encoding!r}, ' if encoding else ''
        raise DefinitionError(f'no definition stored ({how}no text)')
    if text.startswith(SECTION + 'SRV: '):
        raise DefinitionError('service events: the stored definition is the service\'s, '
                              'not a message')
    try:
        if encoding == 'ros2msg':
            types = get_types_from_msg(text, msgtype)
        elif encoding in ('ros2idl', 'omgidl'):
            types = {}
            sections = text.split(SECTION)[1:] if text.startswith(SECTION) else [text]
            for section in sections:
                head, _, body = section.partition('\n')
                types.update(get_types_from_idl(body if head.startswith('IDL: ') else section))
        else:
            raise DefinitionError(f'definition encoding {encoding!r} is not ros2msg or ros2idl')
    except DefinitionError:
        raise
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DefinitionError(f'its {encoding} definition does not parse ({first[:60]})') \
            from None
    if msgtype not in types:
        raise DefinitionError(f'its {encoding} definition does not define {msgtype}')
    return types


@dataclass
class TypeResolution:
    """The outcome of :func:`resolve_types`.

    Attributes
    ----------
    typestore : rosbags Typestore
        Decodes every wanted topic not in ``ignored``.
    ignored : dict of str to str
        Topic -> why its messages cannot be decoded (a short phrase).
    """

    typestore: Any
    ignored: dict[str, str] = field(default_factory=dict)


_STORES: dict[tuple[Any, ...], Any] = {}


def resolve_types(topics: Mapping[str, tuple[str, Definition]],
                  wanted: Iterable[str] | None = None) -> TypeResolution:
    """Types for the ``wanted`` topics (all if None) of a bag, and the topics to ignore.

    Parameters
    ----------
    topics : mapping of str to (str, Definition)
        Every topic of the bag: its type and stored definition.
    wanted : iterable of str, optional
        The topics to decode.
    """
    base = default_typestore()
    wanted = set(topics) if wanted is None else set(wanted)
    ignored: dict[str, str] = {}
    overrides: dict[str, Any] = {}
    for topic, (msgtype, definition) in topics.items():
        try:
            types = parse_definition(msgtype, definition)
        except DefinitionError as exc:
            if msgtype not in base.fielddefs:
                ignored[topic] = str(exc)
            continue
        if topic in wanted:
            overrides.update({k: v for k, v in types.items() if base.fielddefs.get(k) != v})
    if not overrides:
        return TypeResolution(base, ignored)
    key = tuple(sorted((k, repr(v)) for k, v in overrides.items()))
    store = _STORES.get(key)
    if store is None:
        from rosbags.typesys import Stores, get_typestore
        store = get_typestore(Stores.EMPTY)
        store.register({**base.fielddefs, **overrides})
        if len(_STORES) > 16:
            _STORES.clear()
        _STORES[key] = store
    return TypeResolution(store, ignored)
