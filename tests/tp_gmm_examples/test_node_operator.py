"""NodeOperator.attempt: a failed step is recorded and logged, the run goes on."""
import pytest

from tp_gmm_examples.node_operator import NodeOperator, StepFailed


class _Operator(NodeOperator):
    def __init__(self) -> None:
        self.lines: list[str] = []

    def log(self, text: str) -> None:
        self.lines.append(text)


def _fails(why: str) -> None:
    raise StepFailed(why)


def test_a_step_that_succeeds_gives_its_result_and_records_nothing():
    operator, failed = _Operator(), []
    assert operator.attempt(lambda a, b: a + b, 2, 3, failed=failed, label='adding') == 5
    assert failed == [] and operator.lines == []


@pytest.mark.parametrize(('label', 'log_label', 'recorded', 'logged'), [
    ('', True, 'no bag', '  FAILED no bag'),
    ('inside', True, 'inside: no bag', '  FAILED inside: no bag'),
    ('reproducing case 2', False, 'reproducing case 2: no bag', '  FAILED no bag'),
])
def test_a_failed_step_is_recorded_and_logged_as_told(label, log_label, recorded, logged):
    operator, failed = _Operator(), ['earlier']
    assert operator.attempt(_fails, 'no bag', failed=failed, label=label,
                            log_label=log_label) is None
    assert failed == ['earlier', recorded]
    assert operator.lines == [logged]


def test_an_unexpected_error_is_not_taken_for_a_failed_step():
    operator, failed = _Operator(), []
    with pytest.raises(ZeroDivisionError):
        operator.attempt(lambda: 1 / 0, failed=failed)
    assert failed == [] and operator.lines == []
