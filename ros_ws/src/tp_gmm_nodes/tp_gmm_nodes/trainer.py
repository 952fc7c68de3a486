"""trainer: offline EM as a service; trains a model from demonstration bags and publishes it.

Service ``~/train`` (std_srvs/Trigger): reads the bags of ``bag_dir`` (mcap or sqlite3),
fits ``model_type`` with ``n_components`` (0: BIC over ``bic_candidates``), writes
``output_path`` atomically and publishes the file's bytes on ``/tp_gmm/model``
(std_msgs/UInt8MultiArray, reliable, transient local, depth 1). The answer gives K, the
log-likelihood, the numbers of demonstrations and datapoints and the path, or
``success: false`` with what is wrong (and which bag). A training runs in its own executor
thread: parameter services keep answering, a second request is answered "busy". At
start-up the existing ``output_path`` is published if it loads, and partial temporary files
that a killed trainer left next to it are removed. The logic lives in
:mod:`tp_gmm_nodes.training`; this node only wires ROS to it.
"""
from __future__ import annotations

import sys
import threading
import time
import traceback
from dataclasses import fields
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import MultiArrayDimension, UInt8MultiArray
from std_srvs.srv import Trigger

from tp_gmm_core import model_io

from .bag_io import resolve_under_root
from .node_params import Param, declare_parameters, handle_help
from .training import (PARAMETER_DESCRIPTIONS, TrainingCancelled, TrainingConfig, TrainingError,
                       check_parameter, train)

__all__ = ['MODEL_QOS', 'MODEL_TOPIC', 'PARAMETERS', 'Trainer', 'main', 'model_message']

MODEL_TOPIC = '/tp_gmm/model'
MODEL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
_DEFAULTS = TrainingConfig()
PARAMETERS = [Param(f.name, getattr(_DEFAULTS, f.name), PARAMETER_DESCRIPTIONS[f.name])
              for f in fields(TrainingConfig)]


def model_message(data: bytes) -> UInt8MultiArray:
    """The model topic's message: the model file's bytes, one dimension labelled with the format."""
    msg = UInt8MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=model_io.FORMAT_NAME, size=len(data), stride=len(data))]
    msg.data = bytes(data)
    return msg


class Trainer(Node):
    """Wires parameters, the ``~/train`` service and the model publisher to :func:`training.train`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('trainer', **kwargs)
        declare_parameters(self, PARAMETERS)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.model_pub = self.create_publisher(UInt8MultiArray, MODEL_TOPIC, MODEL_QOS)
        self._busy = threading.Lock()
        self._stop = threading.Event()
        self._started_at = 0.0
        self.create_service(Trigger, '~/train', self._on_train, callback_group=ReentrantCallbackGroup())
        self._publish_existing()
        self.get_logger().info('ready: call ~/train to train from the bags of bag_dir')

    # ----------------------------------------------------------- parameters
    def _check_parameters(self, params: list[Any]) -> SetParametersResult:
        problems = [p for param in params if (p := check_parameter(param.name, param.value)) is not None]
        return SetParametersResult(successful=not problems, reason='; '.join(problems))

    def config(self) -> TrainingConfig:
        """The current parameters as a TrainingConfig (a snapshot for one training)."""
        values = {p.name: self.get_parameter(p.name).value for p in PARAMETERS}
        return TrainingConfig.from_mapping(values)

    # ---------------------------------------------------------------- model
    def _publish_existing(self) -> None:
        try:
            cfg = self.config()
            path = resolve_under_root(cfg.output_path, Path(cfg.data_root).resolve(), what='output_path')
        except (ValueError, TrainingError) as exc:
            self.get_logger().warning(f'no model published at start-up: {exc}')
            return
        removed = model_io.remove_stale_temporaries(path)
        if removed:
            self.get_logger().warning(f'removed {len(removed)} partial temporary file(s) of an interrupted write of '
                                      f'{path.name} ({", ".join(p.name for p in removed)}); the model file itself '
                                      'was never touched by it')
        if not path.exists():
            self.get_logger().info(f'no model file at {path} yet; nothing published')
            return
        try:
            data = path.read_bytes()
            header = model_io.read_header(data)
            model_io.load_model(data)
        except (OSError, ValueError) as exc:
            self.get_logger().warning(f'existing model file not published: {exc}')
            return
        self.model_pub.publish(model_message(data))
        self.get_logger().info(f'published existing model {path} ({header["model_type"]}, '
                               f'K={header["n_components"]}, {len(data)} bytes) on {MODEL_TOPIC}')

    # -------------------------------------------------------------- service
    def _on_train(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._busy.acquire(blocking=False):
            response.success = False
            response.message = (f'busy: a training is running (started {time.monotonic() - self._started_at:.1f} s '
                                'ago); call again when it has answered')
            self.get_logger().warning(response.message)
            return response
        try:
            self._started_at = time.monotonic()
            response.success, response.message = self._train()
        except Exception as exc:  # noqa: BLE001 - e.g. publishing after shutdown; the node stays up
            response.success, response.message = False, f'internal error ({type(exc).__name__}: {exc})'
        finally:
            self._busy.release()
        if response.success:
            self.get_logger().info(response.message)
        else:
            self.get_logger().error(response.message)
        return response

    def _train(self) -> tuple[bool, str]:
        logger = self.get_logger()
        try:
            cfg = self.config()
        except TrainingError as exc:
            return False, str(exc)
        every = max(1, int(cfg.log_every))

        def progress(k: int, iteration: int, ll: float) -> None:
            if iteration == 0 or iteration % every == 0:
                logger.info(f'EM K={k} iteration {iteration}: mean log-likelihood {ll:.6f}')

        logger.info(f'training {cfg.model_type} from {cfg.bag_dir} (n_components={cfg.n_components})')
        try:
            result = train(cfg, progress=progress, should_stop=self._stop.is_set, log=logger.info)
        except TrainingError as exc:
            return False, str(exc)
        except TrainingCancelled:
            return False, 'cancelled: the trainer is shutting down'
        except Exception as exc:  # noqa: BLE001 - the node stays up whatever the input
            logger.error(traceback.format_exc())
            return False, f'internal error while training ({type(exc).__name__}: {exc}); see the trainer log'
        model = result.model
        n_iter = getattr(model, 'n_iter_', None)
        if n_iter is not None:
            logger.info(f'EM finished after {n_iter} iterations (converged: {getattr(model, "converged_", "?")}) '
                        f'in {result.seconds:.2f} s')
        self.model_pub.publish(model_message(result.model_bytes))
        return True, result.message

    def request_stop(self) -> None:
        """Make a running training stop at its next EM iteration."""
        self._stop.set()


def main(args: list[str] | None = None) -> int:
    """Run the node on a multi-threaded executor; SIGINT and SIGTERM stop it cleanly (exit 0)."""
    argv = sys.argv if args is None else args
    if handle_help(argv, 'trainer', __doc__.split('\n\n')[0], PARAMETERS):
        return 0
    rclpy.init(args=argv)
    node = None
    executor = MultiThreadedExecutor(num_threads=3)
    try:
        node = Trainer()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.request_stop()
        executor.shutdown(timeout_sec=10.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
