"""ConfiguredNode: the class keywords name the node and its parameters; ``wire`` builds it."""
from dataclasses import dataclass

import pytest
from rclpy.parameter import Parameter

from tp_gmm_runtime.config import NodeConfig, ParameterError, parameter
from tp_gmm_runtime.node_runtime import ConfiguredNode


@dataclass(frozen=True)
class _RateConfig(NodeConfig):
    rate: float = parameter(10.0, 'how often (Hz)', gt=0)


class _RateNode(ConfiguredNode, name='rate_node', config=_RateConfig):
    wired: list[_RateConfig] = []

    def wire(self, config: _RateConfig) -> None:
        self.wired.append(config)
        self.wired_with = config
        self.timer = self.create_timer(1.0 / config.rate, lambda: None)


def test_the_class_keywords_are_the_name_and_the_parameters():
    assert (_RateNode.NAME, _RateNode.CONFIG) == ('rate_node', _RateConfig)


def test_a_config_that_is_no_node_config_is_refused_with_the_class_named():
    with pytest.raises(TypeError, match='_Bad: config must be a NodeConfig subclass'):
        class _Bad(ConfiguredNode, name='bad', config=dict):
            pass


@pytest.mark.ros
def test_wire_gets_the_validated_start_up_configuration(ros_context):
    node = _RateNode(context=ros_context,
                     parameter_overrides=[Parameter('rate', value=4)])
    try:
        assert node.get_name() == 'rate_node'
        assert node.wired_with is node.config
        assert node.wired_with.rate == 4.0 and isinstance(node.wired_with.rate, float)
        assert node.timer.timer_period_ns == 250_000_000
    finally:
        node.destroy_node()


@pytest.mark.ros
def test_a_bad_start_up_parameter_fails_before_wire(ros_context):
    _RateNode.wired.clear()
    with pytest.raises(ParameterError, match='rate'):
        _RateNode(context=ros_context, parameter_overrides=[Parameter('rate', value=-1.0)])
    assert _RateNode.wired == []
