"""trainer: offline EM as a service; trains a model from demonstration bags and publishes it.

Service ``~/train`` (std_srvs/Trigger): reads the bags of ``bag_dir`` (mcap or sqlite3) into
datapoints and the task frames of ``frame_names`` / ``frame_topics`` / ``frame_modes``
(with ``learn_orientation``, the tool orientation too: a PoseTPGMM), fits ``model_type`` with
``n_components`` (0, the default: K chosen by
``selection_criterion`` among ``k_candidates``), writes ``output_path`` atomically and
publishes the file's bytes on ``/tp_gmm/model`` (std_msgs/UInt8MultiArray, reliable,
transient local, depth 1). The answer gives K (and how it was chosen), the
log-likelihood, the numbers of demonstrations and datapoints and the path, or
``success: false`` with what is wrong (and which bag). A training runs in its own executor
thread: parameter services keep answering, a second request is answered "busy". At
start-up the existing ``output_path`` is published if it loads, and partial temporary files
that a killed trainer left next to it are removed. Service ``~/fold_in`` (Trigger) adds the
bag of ``fold_in_bag`` to the model of ``output_path`` without training it again (EM
continued from it on its bags and the new one), writes and publishes it the same way and
answers how the model changed (the reproducer takes it between movements). The logic lives in
:mod:`tp_gmm_nodes.training`; this node only wires ROS to it.
"""
from __future__ import annotations

import sys
import threading
import time
import traceback

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from std_msgs.msg import MultiArrayDimension, UInt8MultiArray
from std_srvs.srv import Trigger

from tp_gmm_core import model_io
from tp_gmm_runtime import qos
from tp_gmm_runtime.node_runtime import ConfiguredNode, run_node

from .training import (
    TrainingCancelled,
    TrainingConfig,
    TrainingError,
    fold_in_bag,
    model_file,
    train,
)

__all__ = ['MODEL_TOPIC', 'Trainer', 'main', 'model_message']

MODEL_TOPIC = '/tp_gmm/model'


def model_message(data: bytes) -> UInt8MultiArray:
    """The model topic's message: the model file's bytes, one dimension labelled with the
    format."""
    msg = UInt8MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=model_io.FORMAT_NAME, size=len(data),
                                          stride=len(data))]
    msg.data = bytes(data)
    return msg


class Trainer(ConfiguredNode, name='trainer', config=TrainingConfig):
    """Wires parameters, the ``~/train`` service and the model publisher to
    :func:`training.train`."""

    def wire(self, config: TrainingConfig) -> None:
        self.model_pub = self.create_publisher(UInt8MultiArray, MODEL_TOPIC, qos.LATCHED)
        self._busy = threading.Lock()
        self._stop = threading.Event()
        self._started_at = 0.0
        self.create_service(Trigger, '~/train', self._on_train,
                            callback_group=ReentrantCallbackGroup())
        self.create_service(Trigger, '~/fold_in', self._on_fold_in,
                            callback_group=ReentrantCallbackGroup())
        self._publish_existing()
        self.get_logger().info('ready: call ~/train to train from the bags of bag_dir')

    # ---------------------------------------------------------------- model
    def _publish_existing(self) -> None:
        try:
            path = model_file(self.config)      # where the training writes it
        except ValueError as exc:
            self.get_logger().warning(f'no model published at start-up: {exc}')
            return
        removed = model_io.remove_stale_temporaries(path)
        if removed:
            self.get_logger().warning(f'removed {len(removed)} partial temporary '
                                      f'file(s) of an interrupted write of {path.name} '
                                      f'({", ".join(p.name for p in removed)}); '
                                      'the model file itself was never touched by it')
        if not path.exists():
            self.get_logger().info(f'no model file at {path} yet; nothing published')
            return
        try:
            data = model_io.read_model_file(path)    # a FIFO or a device is refused, unread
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
        return self._exclusive(response, self._train)

    def _on_fold_in(self, request: Trigger.Request, response: Trigger.Response
                    ) -> Trigger.Response:
        return self._exclusive(response, self._fold_in)

    def _exclusive(self, response: Trigger.Response, work) -> Trigger.Response:
        """Run ``work`` (a training or a fold-in) unless one runs: then answer busy."""
        if not self._busy.acquire(blocking=False):
            response.success = False
            response.message = (f'busy: a training is running (started '
                                f'{time.monotonic() - self._started_at:.1f} s '
                                'ago); call again when it has answered')
            self.get_logger().warning(response.message)
            return response
        try:
            self._started_at = time.monotonic()
            response.success, response.message = work()
        except Exception as exc:
            response.success, response.message = (
                False,
                f'internal error ({type(exc).__name__}: {exc})',
            )
        finally:
            self._busy.release()
        if response.success:
            self.get_logger().info(response.message)
        else:
            self.get_logger().error(response.message)
        return response

    def _train(self) -> tuple[bool, str]:
        logger = self.get_logger()
        cfg = self.config           # a snapshot: changes during the training apply to the next one
        every = cfg.log_every

        def progress(k: int, iteration: int, ll: float) -> None:
            if iteration == 0 or iteration % every == 0:
                logger.info(f'EM K={k} iteration {iteration}: mean log-likelihood {ll:.6f}')

        how = (f'n_components={cfg.n_components}' if cfg.n_components else
               f'K by {cfg.criterion}')
        frames = ', '.join(f.describe() for f in cfg.frames)
        logger.info(f'training {cfg.model_class.model_type} from {cfg.bag_dir} ({how}; frames '
                    f'{frames})')
        try:
            result = train(cfg, progress=progress, should_stop=self._stop.is_set, log=logger.info)
        except TrainingError as exc:
            return False, str(exc)
        except TrainingCancelled:
            return False, 'cancelled: the trainer is shutting down'
        except Exception as exc:
            logger.error(traceback.format_exc())
            return False, (f'internal error while training ({type(exc).__name__}: {exc}); '
                           'see the trainer log')
        model = result.model
        n_iter = getattr(model, 'n_iter_', None)
        if n_iter is not None:
            logger.info(f'EM finished after {n_iter} iterations (converged: '
                        f'{getattr(model, "converged_", "?")}) in {result.seconds:.2f} s')
        self.model_pub.publish(model_message(result.model_bytes))
        return True, result.message

    def _fold_in(self) -> tuple[bool, str]:
        cfg = self.config
        self.get_logger().info(f'folding {cfg.fold_in_bag} into {cfg.output_path}')
        try:
            result = fold_in_bag(cfg, log=self.get_logger().info)
        except TrainingError as exc:
            return False, str(exc)
        self.model_pub.publish(model_message(result.model_bytes))
        return True, result.message

    def stop_requested(self) -> None:
        """Make a running training stop at its next EM iteration (run_node then waits for it)."""
        self._stop.set()

    close = stop_requested


def main(args: list[str] | None = None) -> int:
    """Run the node on a multi-threaded executor: parameter services answer during a training."""
    return run_node(Trainer, args=args, summary=__doc__,
                    executor=lambda: MultiThreadedExecutor(num_threads=3))


if __name__ == '__main__':
    sys.exit(main())
