"""Node parameters declared once: type, default, description, constraints (no ROS import).

A node's parameters are the fields of a frozen dataclass deriving from :class:`NodeConfig`,
each made by :func:`parameter`::

    @dataclass(frozen=True)
    class ReproducerConfig(NodeConfig):
        control_rate: float = parameter(200.0, 'rate of the control loop (Hz)', gt=0)
        use_clock: str = parameter('ros', 'time base of the movement', choices=('ros', 'wall'))

        def _check(self) -> None:          # rules between parameters
            super()._check()
            ...

From that one declaration come the type checks and casts (an integer is accepted for a
float), the range, choice and custom checks (:class:`ParameterError` names the parameter
and says what to change), cross-parameter rules (``_check``), the ``--help`` text
(:func:`help_text`), the README tables (:func:`markdown_table`), and on a node the ROS
declaration, read-back and run-time changes (:mod:`tp_gmm_runtime.node_runtime`). A
configuration is validated when it is made, so an instance is always valid. A node's
configuration may combine the configurations of the plain modules it wires by
inheritance (``class TrainingConfig(DemoOptions)``): each parameter is still declared once.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NoReturn

import numpy as np

__all__ = ['NodeConfig', 'ParameterError', 'ParameterSpec', 'format_value', 'help_text',
           'markdown_table', 'parameter']

_DECLARATION = 'tp_gmm_runtime.parameter'


class ParameterError(ValueError):
    """A parameter value a node cannot run with; ``str()`` is ``'<name> <reason>'``."""

    def __init__(self, name: str, reason: str) -> None:
        self.name = name
        self.reason = reason
        super().__init__(f'{name} {reason}')


@dataclass(frozen=True)
class _Declaration:
    description: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[Any, ...] | None = None
    length: int | None = None
    check: Callable[[Any], str | None] | None = None
    rule: str = ''
    runtime: bool = False
    convert: Callable[[Any], Any] | None = None


def parameter(default: Any, description: str, *, gt: float | None = None, ge: float | None = None,
              lt: float | None = None, le: float | None = None,
              choices: Sequence[Any] | None = None, length: int | None = None,
              check: Callable[[Any], str | None] | None = None, rule: str = '',
              runtime: bool = False, convert: Callable[[Any], Any] | None = None) -> Any:
    """A dataclass field that is a node parameter.

    Parameters
    ----------
    default
        The default value; its field's annotation is the parameter's type (``bool``, ``int``,
        ``float``, ``str``, ``list[...]`` or ``tuple[...]`` of those).
    description : str
        What it is and its unit, for ``--help``, the README and ``ros2 param describe``.
    gt, ge, lt, le : float, optional
        Bounds of a number (of every element of a list).
    choices : sequence, optional
        The accepted values.
    length : int, optional
        Number of elements of a list.
    check : callable, optional
        ``check(value) -> None`` if acceptable, else the requirement (``'must be odd'``).
    rule : str
        How ``check`` reads in the docs (``'odd'``).
    runtime : bool
        Whether the parameter can be changed while the node runs; others are start-up only.
    convert : callable, optional
        Normalises an accepted value (e.g. a short type name to the full one); may raise
        ``ValueError`` with the reason.
    """
    decl = _Declaration(description, gt, ge, lt, le,
                        tuple(choices) if choices is not None else None,
                        length, check, rule, runtime, convert)
    metadata = {_DECLARATION: decl}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def format_value(value: Any) -> str:
    """A value as written in a ``--ros-args -p`` option or a YAML file."""
    if isinstance(value, str):
        return repr(value) if value else "''"
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_value(v) for v in value) + ']'
    return str(value)


def _is_sequence(value: Any) -> bool:
    return not isinstance(value, (str, bytes)) and hasattr(value, '__len__') \
        and hasattr(value, '__iter__')


@dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter (built from a :func:`parameter` field by
    :meth:`NodeConfig.parameters`)."""

    name: str
    type: Any
    default: Any
    decl: _Declaration

    # ------------------------------------------------------------ facts
    @property
    def description(self) -> str:
        return self.decl.description

    @property
    def runtime(self) -> bool:
        return self.decl.runtime

    @property
    def element_type(self) -> type | None:
        """The element type of a list parameter, None for a scalar."""
        origin = typing.get_origin(self.type)
        if origin not in (list, tuple):
            return None
        args = [a for a in typing.get_args(self.type) if a is not Ellipsis]
        return args[0] if args else float

    @property
    def kind(self) -> str:
        """``'float'``, ``'int'``, ``'bool'``, ``'str'`` or ``'float[]'`` etc. (for the docs)."""
        element = self.element_type
        if element is not None:
            return f'{element.__name__}[]'
        return self.type.__name__

    @property
    def ros_default(self) -> Any:
        """The default as a ROS parameter value (lists, never tuples)."""
        return list(self.default) if isinstance(self.default, tuple) else self.default

    def _bounds(self) -> str:
        d = self.decl
        low = ('[', d.ge) if d.ge is not None else ('(', d.gt) if d.gt is not None else None
        high = (d.le, ']') if d.le is not None else (d.lt, ')') if d.lt is not None else None
        if low and high:
            return f'{low[0]}{low[1]:g}, {high[0]:g}{high[1]}'
        if low:
            return f'{">=" if low[0] == "[" else ">"} {low[1]:g}'
        if high:
            return f'{"<=" if high[1] == "]" else "<"} {high[0]:g}'
        return ''

    def constraints(self) -> str:
        """The valid values in words: ``'> 0'``, ``'[0, 1]'``, ``"'ros' or 'wall'"``, ..."""
        d = self.decl
        parts = [self._bounds()]
        if d.choices is not None:
            parts.append(_choices_text(d.choices))
        if d.length is not None:
            parts.append(f'{d.length} values')
        parts.append(d.rule)
        return '; '.join(p for p in parts if p)

    # ------------------------------------------------------------ checks
    def coerce(self, value: Any, error: type[ParameterError] = ParameterError) -> Any:
        """``value`` cast to the parameter's type and checked; ``error`` says what is wrong."""
        element = self.element_type
        if element is None:
            out = self._scalar(value, self.type, error, value)
        else:
            if not _is_sequence(value):
                self.fail(f'be a list of {element.__name__} values', value, error)
            items = [self._scalar(v, element, error, value) for v in value]
            if self.decl.length is not None and len(items) != self.decl.length:
                self.fail(f'be {self.decl.length} {element.__name__} values', value, error)
            out = tuple(items) if typing.get_origin(self.type) is tuple else items
        d = self.decl
        if d.choices is not None and out not in d.choices:
            self.fail(f'be {_choices_text(d.choices)}', value, error)
        if d.convert is not None:
            try:
                out = d.convert(out)
            except ValueError as exc:
                raise error(self.name, str(exc)) from None
        if d.check is not None:
            problem = d.check(out)
            if problem:
                self.fail(problem.removeprefix('must '), value, error)
        return out

    def _scalar(self, v: Any, kind: type, error: type[ParameterError], shown: Any) -> Any:
        if kind is bool:
            if not isinstance(v, (bool, np.bool_)):
                self.fail('be true or false', shown, error)
            return bool(v)
        if kind is str:
            if not isinstance(v, str):
                self.fail('be a string', shown, error)
            return v
        number = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool,
                                                                                             np.bool_))
        if kind is int:
            if not number or not math.isfinite(float(v)) or int(v) != v:
                self.fail(f'be {self._range_text(int)}', shown, error)
            v = int(v)
        else:
            if not number or not math.isfinite(float(v)):
                self.fail(f'be {self._range_text(float)}', shown, error)
            v = float(v)
        d = self.decl
        if ((d.gt is not None and not v > d.gt) or (d.ge is not None and not v >= d.ge)
                or (d.lt is not None and not v < d.lt) or (d.le is not None and not v <= d.le)):
            self.fail(f'be {self._range_text(kind)}', shown, error)
        return v

    def _range_text(self, kind: type) -> str:
        d = self.decl
        if (d.gt, d.ge, d.lt, d.le) == (0, None, None, None):
            return 'a positive integer' if kind is int else 'a positive number'
        bounds = self._bounds()
        noun = 'an integer' if kind is int else 'a number' if bounds else 'a finite number'
        if not bounds:
            return noun
        return f'{noun} in {bounds}' if bounds[0] in '[(' else f'{noun} {bounds}'

    def fail(self, requirement: str, value: Any,
             error: type[ParameterError] = ParameterError) -> NoReturn:
        """Raise ``error``: ``'<name> must <requirement>, got <value>'``."""
        raise error(self.name, f'must {requirement}, got {value!r}')


def _choices_text(choices: Sequence[Any]) -> str:
    items = [repr(c) for c in choices]
    return ' or '.join(items) if len(items) == 2 else 'one of ' + ', '.join(items)


@functools.cache
def _specs(cls: type) -> tuple[ParameterSpec, ...]:
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        decl = f.metadata.get(_DECLARATION)
        if decl is None:
            continue
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default  # type: ignore[misc]
        out.append(ParameterSpec(f.name, hints[f.name], default, decl))
    return tuple(out)


@dataclass(frozen=True)
class NodeConfig:
    """Base of the declared parameter sets: every field made with :func:`parameter` is one.

    An instance is validated when it is made (``__post_init__``): each value is cast to its
    declared type and checked, then :meth:`_check` applies the rules between parameters.
    Anything wrong raises :attr:`error_type` (a :class:`ParameterError`).
    """

    error_type: ClassVar[type[ParameterError]] = ParameterError
    renamed: ClassVar[Mapping[str, str]] = {}
    """Former parameter names -> the parameters that replaced them (refused with a hint)."""

    def __post_init__(self) -> None:
        for spec in self.parameters():
            object.__setattr__(self, spec.name, spec.coerce(getattr(self, spec.name),
                                                            self.error_type))
        self._check()

    def _check(self) -> None:
        """Rules between parameters (subclasses extend it and call ``super()._check()``)."""

    def _fail(self, name: str, requirement: str) -> NoReturn:
        """Raise for parameter ``name``: ``'<name> must <requirement>, got <value>'``."""
        raise self.error_type(name, f'must {requirement}, got {getattr(self, name)!r}')

    @classmethod
    def parameters(cls) -> tuple[ParameterSpec, ...]:
        """The declared parameters, in declaration order."""
        return _specs(cls)

    @classmethod
    def spec(cls, name: str) -> ParameterSpec:
        for s in cls.parameters():
            if s.name == name:
                return s
        raise KeyError(name)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], *, ignore_unknown: bool = False) -> Any:
        """An instance from ``{name: value}`` (missing names keep their defaults).

        Raises
        ------
        ParameterError
            On an unknown name (unless ``ignore_unknown``) or a bad value.
        """
        names = {s.name for s in cls.parameters()}
        unknown = sorted(set(values) - names)
        if not ignore_unknown:
            cls.check_renamed(unknown)
        if unknown and not ignore_unknown:
            raise cls.error_type(unknown[0], f'is not a parameter; known: '
                                             f'{", ".join(sorted(names))}')
        return cls(**{k: v for k, v in values.items() if k in names})

    @classmethod
    def check_renamed(cls, names: Iterable[str]) -> None:
        """Raise for the first former parameter name: ``'<old> was renamed: <old> -> <new>'``."""
        for name in sorted(names):
            if name in cls.renamed:
                raise cls.error_type(name, f'was renamed: {name} -> {cls.renamed[name]} '
                                           '(see --help)')

    def as_mapping(self) -> dict[str, Any]:
        """``{name: value}`` of every parameter, as ROS parameter values (lists, never tuples)."""
        return {s.name: (list(v) if isinstance(v := getattr(self, s.name), tuple) else v)
                for s in self.parameters()}

    def replace(self, **changes: Any) -> Any:
        """A validated copy with some parameters changed."""
        return dataclasses.replace(self, **changes)


def help_text(executable: str, summary: str, config_class: type[NodeConfig]) -> str:
    """What ``<node> --help`` prints: usage, summary, one line per parameter."""
    specs = config_class.parameters()
    width = max((len(s.name) for s in specs), default=0)
    lines = [f'usage: {executable} [--ros-args -p name:=value ... --params-file file.yaml '
             '-r from:=to ...]', '', summary.strip(), '',
             'parameters (type = default, valid values, run time; description):']
    for s in specs:
        extra = ', '.join(x for x in (s.constraints(), 'run time' if s.runtime else '') if x)
        lines.append(f'  {s.name.ljust(width)}  {s.kind} = {format_value(s.ros_default)}'
                     + (f', {extra}' if extra else '') + f'; {s.description}')
    return '\n'.join(lines)


def markdown_table(config_class: type[NodeConfig]) -> str:
    """The parameters as the Markdown table of the package README."""
    rows = ['| parameter | type | default | valid values | run time | description |',
            '|---|---|---|---|---|---|']
    for s in config_class.parameters():
        rows.append(f'| `{s.name}` | {s.kind} | `{format_value(s.ros_default)}` | '
                    f'{s.constraints().replace("|", "/")} | {"yes" if s.runtime else ""} | '
                    f'{s.description} |')
    return '\n'.join(rows)
