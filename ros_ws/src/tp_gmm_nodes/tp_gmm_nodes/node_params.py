"""One table per node of its parameters: declared with descriptions, printed by ``--help``.

A node lists its parameters once as :class:`Param` entries; :func:`declare_parameters`
declares them on the node with a ``ParameterDescriptor`` (description, read-only flag) and
returns their values, and :func:`handle_help` prints the same table for ``--help`` without
starting ROS. The README's parameter tables are generated from the same entries.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, Sequence

__all__ = ['Param', 'declare_parameters', 'handle_help', 'help_text', 'markdown_table']


@dataclass(frozen=True)
class Param:
    """A node parameter: name, default value (its type is the parameter's type), description."""

    name: str
    default: Any
    description: str
    read_only: bool = False


def declare_parameters(node: Any, params: Sequence[Param]) -> dict[str, Any]:
    """Declare every parameter on ``node`` with its description; returns ``{name: value}``."""
    from rcl_interfaces.msg import ParameterDescriptor

    values = {}
    for p in params:
        descriptor = ParameterDescriptor(description=p.description, read_only=p.read_only)
        values[p.name] = node.declare_parameter(p.name, p.default, descriptor).value
    return values


def _fmt(value: Any) -> str:
    if isinstance(value, str):
        return repr(value) if value else "''"
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_fmt(v) for v in value) + ']'
    return str(value)


def help_text(executable: str, summary: str, params: Sequence[Param]) -> str:
    width = max(len(p.name) for p in params) if params else 0
    lines = [f'usage: {executable} [--ros-args -p name:=value ... -r from:=to ...]', '', summary, '',
             'parameters (default; description):']
    for p in params:
        lines.append(f'  {p.name.ljust(width)}  {_fmt(p.default)}; {p.description}')
    return '\n'.join(lines)


def handle_help(argv: Sequence[str] | None, executable: str, summary: str, params: Sequence[Param]) -> bool:
    """Print the help and return True when ``-h``/``--help`` comes before ``--ros-args``."""
    args = list(sys.argv[1:] if argv is None else argv[1:])
    if '--ros-args' in args:
        args = args[:args.index('--ros-args')]
    if '-h' in args or '--help' in args:
        print(help_text(executable, summary, params))
        return True
    return False


def markdown_table(params: Sequence[Param]) -> str:
    """The parameters as a Markdown table (for the README)."""
    rows = ['| parameter | default | description |', '|---|---|---|']
    rows += [f'| `{p.name}` | `{_fmt(p.default)}` | {p.description} |' for p in params]
    return '\n'.join(rows)
