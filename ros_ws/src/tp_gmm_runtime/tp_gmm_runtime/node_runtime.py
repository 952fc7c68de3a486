"""What every node of the suite shares: its declared parameters on ROS, and one ``main`` shape.

* :class:`ParameterBinding` declares the parameters of a :class:`~tp_gmm_runtime.config.NodeConfig`
  class on a node (with their descriptions and constraints), reads them back into a
  validated instance, and applies run-time changes: a start-up-only parameter is refused
  with the reason, a runtime one is accepted only if the whole new configuration is valid
  and the node's ``apply`` hook takes it.
* :class:`ConfiguredNode` is an rclpy ``Node`` with such a binding (``NAME``, ``CONFIG``,
  given as class keywords; ``self.config`` is the current configuration), the hook
  :meth:`~ConfiguredNode.wire` that builds the node from it, and the two hooks
  :func:`run_node` calls.
* :func:`run_node` is every node's ``main``: ``--help`` from the declarations; a bad
  parameter ends the node with exit code 2 and one line naming it; SIGINT and SIGTERM stop
  it with exit code 0 whatever it is doing, and cleanup (closing a bag, joining a thread)
  runs to its end whatever signals arrive meanwhile. A stop never hangs: the executor stops
  on the signal itself (not on rclpy's signal thread shutting the context down, which can
  come after the executor looked: see :class:`_StopSignal`), and a node not gone
  ``stop_deadline`` s after the signal prints its thread stacks and exits with code 3.
  Before ``rclpy.init`` it loads the suite's Fast DDS profile (:mod:`.dds_profile`), with the
  node's own if it has one.
"""
from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import uninstall_signal_handlers
from rclpy.task import Future

from .config import NodeConfig, ParameterError, help_text
from .dds_profile import PROFILE_VARIABLES, use_node_profile

__all__ = ['STOP_DEADLINE_EXIT_CODE', 'ConfiguredNode', 'ParameterBinding', 'run_node',
           'wants_help']

# Exit code of a node whose stop did not finish within run_node's stop_deadline.
STOP_DEADLINE_EXIT_CODE = 3


class ParameterBinding:
    """The parameters of ``config_class`` declared on ``node``, read back and kept current.

    Parameters
    ----------
    node : rclpy Node
    config_class : type of NodeConfig
    apply : callable, optional
        ``apply(new_config, changed_names)`` is called for a run-time change before it is
        accepted; it may raise ``ValueError`` to refuse it (the reason goes back to the caller).

    Raises
    ------
    ParameterError
        If the values the node starts with are invalid.
    """

    def __init__(self, node: Node, config_class: type[NodeConfig], *,
                 apply: Callable[[Any, frozenset[str]], None] | None = None) -> None:
        self._node = node
        self._class = config_class
        self._apply = apply
        self._values: dict[str, Any] = {}
        # rclpy ignores overrides of undeclared names: a former name would be lost silently
        config_class.check_renamed(getattr(node, '_parameter_overrides', {}))
        for spec in config_class.parameters():
            notes = ', '.join(x for x in (spec.constraints(),
                                          '' if spec.runtime else 'start-up only') if x)
            # Typing is left to the declaration: an integer for a float is accepted and cast,
            # anything else is refused with the declaration's reason.
            descriptor = ParameterDescriptor(description=spec.description,
                                             additional_constraints=notes,
                                             dynamic_typing=True)
            self._values[spec.name] = node.declare_parameter(spec.name, spec.ros_default,
                                                             descriptor).value
        self.config = config_class.from_mapping(self._values)
        node.add_on_set_parameters_callback(self._on_set)

    def _on_set(self, params: list[Any]) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in self._values}
        if not changes:
            return SetParametersResult(successful=True)
        fixed = [name for name in changes if not self._class.spec(name).runtime]
        if fixed:   # accepted but ignored would be a lie: refuse, saying what can be set
            runtime = [s.name for s in self._class.parameters() if s.runtime]
            return SetParametersResult(successful=False, reason=(
                f'{", ".join(fixed)}: read at start-up only '
                f'(restart {self._node.get_name()} to change it); at run time '
                f'{"only " + ", ".join(runtime) + " can" if runtime else "none can"} be set'))
        values = {**self._values, **changes}
        try:
            config = self._class.from_mapping(values)
            if self._apply is not None:
                self._apply(config, frozenset(changes))
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._values, self.config = values, config
        return SetParametersResult(successful=True)


class ConfiguredNode(Node):
    """An rclpy node whose parameters are the class ``CONFIG`` (see :class:`ParameterBinding`).

    A subclass gives the node name and its configuration class as class keywords,
    ``class Trainer(ConfiguredNode, name='trainer', config=TrainingConfig)`` (they become
    ``NAME`` and ``CONFIG``), and creates its publishers, subscriptions, services and timers
    in :meth:`wire`, which gets the validated start-up configuration; ``self.config`` is the
    current one. :meth:`apply` takes run-time changes (refuse with ``ValueError``),
    :meth:`close` releases what the node holds when it stops, and ``exit_code`` is what the
    process returns after a clean stop.
    """

    NAME: ClassVar[str]
    CONFIG: ClassVar[type[NodeConfig]]

    def __init_subclass__(cls, *, name: str | None = None,
                          config: type[NodeConfig] | None = None, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if name is not None:
            cls.NAME = name
        if config is not None:
            if not (isinstance(config, type) and issubclass(config, NodeConfig)):
                raise TypeError(f'{cls.__name__}: config must be a NodeConfig subclass, '
                                f'got {config!r}')
            cls.CONFIG = config

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NAME, **kwargs)
        self.exit_code = 0
        self._binding = ParameterBinding(self, self.CONFIG, apply=self.apply)
        self.wire(self.config)

    def wire(self, config: Any) -> None:
        """Create the node's publishers, subscriptions, services and timers from its start-up
        configuration (``__init__`` calls it once, after the parameters are declared; default:
        nothing). A ``ParameterError`` raised here ends the node like a bad parameter."""

    @property
    def config(self) -> Any:
        """The current configuration (a snapshot: later changes make a new one)."""
        return self._binding.config

    def apply(self, config: Any, changed: frozenset[str]) -> None:
        """A valid run-time change of the ``changed`` parameters, before it is accepted (default:
        nothing)."""

    def stop_requested(self) -> None:
        """A stop signal arrived: ask long work to end (e.g. set an event), return at once.

        Called from the signal handler, in the main thread, while a callback may be running
        in another: set flags only. The executor may wait for running callbacks before it
        returns, so long work must see the request here, not only in :meth:`close`.
        """

    def close(self) -> None:
        """Release files, threads, ... (``run_node`` calls it once when the node stops)."""


def wants_help(argv: Sequence[str]) -> bool:
    """``-h`` or ``--help`` among the node's own arguments (before ``--ros-args``)."""
    own = list(argv[1:])
    if '--ros-args' in own:
        own = own[:own.index('--ros-args')]
    return '-h' in own or '--help' in own


class _Signals:
    """SIGINT and SIGTERM only counted: rclpy's handlers stop the node, nothing raises.

    Installed before ``rclpy.init``, whose handlers shut the context down and then call
    these: so no ``KeyboardInterrupt`` interrupts a callback or, on a second signal, the
    cleanup (a bag half closed, a thread not joined). The first signal also wakes
    ``executor`` (see :class:`_StopSignal`) and arms faulthandler's watchdog: a C thread
    that dumps every thread's stack and exits with code 1 ``backstop`` s later, even if the
    GIL is never released again or the interpreter hangs while finalising. The handler
    takes no Python lock: it runs between two bytecodes of the main thread, which may hold
    that very lock.
    """

    def __init__(self, backstop: float) -> None:
        self.received: list[int] = []
        self.cleaning_up = False
        self.backstop = backstop
        self.executor: Executor | None = None
        self.on_stop: Callable[[], None] | None = None
        self.on_late_signal: Callable[[int], None] | None = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: Any) -> None:
        self.received.append(signum)
        if len(self.received) == 1:
            faulthandler.dump_traceback_later(self.backstop, exit=True)
        if self.executor is not None:
            executor, self.executor = self.executor, None   # once
            executor.wake()
        if self.on_stop is not None:
            callback, self.on_stop = self.on_stop, None   # once
            callback()
        if self.cleaning_up and self.on_late_signal is not None:
            callback, self.on_late_signal = self.on_late_signal, None   # say it once
            callback(signum)


class _StopSignal(Future):
    """A future that is done once a stop signal arrived: spin the executor until it is.

    rclpy's signal thread first wakes the executors (its signal guard condition), then shuts
    the contexts down. An executor woken in between sees a live context and waits again,
    for ever unless a timer or a message wakes it: ``wam_sim`` and ``trainer`` have neither
    once stopping (measured: ``tests/faults/test_stop_signal_race.py`` delays that shutdown
    as a busy machine does, and both hung). Their main thread runs the Python handler as
    soon as it is woken, so the executor stops on the signal itself: ``done`` reads the
    handler's count (no lock, see :class:`_Signals`) and the handler wakes the executor.
    Done callbacks are never called, so none is kept (the executor adds one per wait).
    """

    def __init__(self, signals: _Signals) -> None:
        super().__init__()
        self._signals = signals

    def done(self) -> bool:
        return bool(self._signals.received)

    def add_done_callback(self, callback: Callable[[Future], None]) -> None:
        pass


def _stop_watchdog(name: str, signals: _Signals, finished: threading.Event,
                   deadline: float) -> threading.Thread:
    """A thread that ends the process if it is not stopped ``deadline`` s after a signal.

    It prints one line and every thread's stack, then exits with
    ``STOP_DEADLINE_EXIT_CODE``, unless ``finished`` is set (``run_node`` returns). If it
    cannot run (the GIL held for ever), faulthandler's watchdog ends the process 5 s later
    (see :class:`_Signals`).
    """
    def watch() -> None:
        while not signals.received:    # polled: a signal handler must not take a lock
            if finished.wait(0.2):
                return
        if finished.wait(deadline):
            return
        print(f'[{name}] not stopped {deadline:g} s after '
              f'{signal.Signals(signals.received[0]).name}: thread stacks follow; exiting '
              f'with code {STOP_DEADLINE_EXIT_CODE}', file=sys.stderr, flush=True)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        os._exit(STOP_DEADLINE_EXIT_CODE)

    thread = threading.Thread(target=watch, name=f'{name}_stop_watchdog', daemon=True)
    thread.start()
    return thread


def run_node(node_class: type[ConfiguredNode], *, args: Sequence[str] | None = None,
             summary: str = '',
             executor: Callable[[], Executor] = SingleThreadedExecutor,
             shutdown_timeout: float = 10.0, stop_deadline: float = 30.0,
             dds_profile: str | os.PathLike[str] | None = None) -> int:
    """Run a node until SIGINT or SIGTERM; returns the process exit code.

    ``--help`` prints the parameters (from ``node_class.CONFIG``) without starting ROS.
    Exit codes: 0 after a stop by signal (whatever the node was doing: an exception that
    the executor raises while the context shuts down is part of stopping), 2 if a parameter
    is invalid at start-up (one line naming it), 1 on an unexpected error (logged with its
    traceback), or the node's own ``exit_code``. When the executor has stopped, the node's
    :meth:`~ConfiguredNode.close` runs, then the executor is shut down (waiting up to
    ``shutdown_timeout`` s for running callbacks) and the node destroyed, every step even if
    another failed, signals only counted meanwhile. A process still there ``stop_deadline``
    s after the first signal prints its thread stacks and exits with
    ``STOP_DEADLINE_EXIT_CODE`` (3); one whose GIL is held for ever, or that is still
    there 5 s later (its interpreter hanging while finalising), dumps them and exits with 1
    (faulthandler's ``Timeout`` line first).

    Parameters
    ----------
    node_class : subclass of ConfiguredNode
    args : sequence of str, optional
        The command line (default ``sys.argv``), ``--ros-args`` included.
    summary : str
        What the node does (its module docstring: the first paragraph is used).
    executor : callable
        Makes the executor (e.g. ``lambda: MultiThreadedExecutor(num_threads=3)``).
    shutdown_timeout : float
        Seconds the executor's shutdown waits for running callbacks.
    stop_deadline : float
        Seconds from the first stop signal to the end of the process, cleanup included.
    dds_profile : path, optional
        A Fast DDS profile file of the node's own (e.g. a participant's transports), merged
        with the suite's (:mod:`tp_gmm_runtime.dds_profile`: service answers wait for a caller
        matched late), which every node loads before ``rclpy.init``.
    """
    argv = list(sys.argv if args is None else args)
    name = node_class.NAME
    if wants_help(argv):
        print(help_text(name, summary.strip().split('\n\n')[0], node_class.CONFIG))
        return 0
    signals = _Signals(backstop=stop_deadline + 5.0)
    finished = threading.Event()
    _stop_watchdog(name, signals, finished, stop_deadline)
    use_node_profile(dds_profile)
    rclpy.init(args=argv)
    logger = rclpy.logging.get_logger(name)
    profile = next(filter(None, (os.environ.get(v) for v in PROFILE_VARIABLES)), None)
    if profile:
        logger.info(f'Fast DDS profile: {profile}')
    node: ConfiguredNode | None = None
    spinner = executor()
    signals.executor = spinner
    code = 0
    try:
        try:
            node = node_class()
        except ParameterError as exc:
            logger.fatal(f'invalid parameters: {exc}')
            return 2
        signals.on_stop = node.stop_requested
        if signals.received:          # a signal came while the node was being made
            node.stop_requested()
        spinner.add_node(node)
        spinner.spin_until_future_complete(_StopSignal(signals))
    except ExternalShutdownException:
        pass
    except BaseException as exc:
        if signals.received or not rclpy.ok():
            # e.g. take_message raising while the context shuts down: part of stopping
            logger.debug(f'stopped while the executor raised {type(exc).__name__}: {exc}')
        else:
            logger.error(f'stopped by an unexpected error:\n{traceback.format_exc()}')
            code = 1
    finally:
        signals.cleaning_up = True
        signals.executor = signals.on_stop = None
        signals.on_late_signal = lambda sig: print(   # rosout is gone by now: plain stderr
            f'[{name}] {signal.Signals(sig).name} during shutdown: finishing the cleanup first',
            file=sys.stderr, flush=True)
        uninstall_signal_handlers()    # our counting handlers are back in place
        _cleanup(node, spinner, shutdown_timeout, logger)
        # Stopped: no later signal may kill the exit (Python keeps SIG_IGN while finalising).
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        finished.set()
    if code == 0 and node is not None:
        code = int(node.exit_code)
    return code


def _cleanup(node: ConfiguredNode | None, spinner: Executor, timeout: float, logger: Any) -> None:
    """Close the node, stop the executor, destroy the node, shut rclpy down: each step runs."""
    steps: list[tuple[str, Callable[[], Any]]] = []
    if node is not None:
        steps.append(('close', node.close))
    steps.append(('executor shutdown', lambda: spinner.shutdown(timeout_sec=timeout)))
    if node is not None:
        steps.append(('destroy_node', node.destroy_node))
    steps.append(('rclpy shutdown', rclpy.try_shutdown))
    for what, step in steps:
        try:
            step()
        except Exception:
            logger.error(f'{what} failed during shutdown:\n{traceback.format_exc()}')
