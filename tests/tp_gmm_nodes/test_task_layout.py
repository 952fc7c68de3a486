"""Task frames as configuration: validation of the parallel lists, the header round trip."""
import re

import pytest

from tp_gmm_nodes.task_layout import (
    DOUGH_FRAMES,
    POSE_DIMS,
    POSITION_DIMS,
    FrameSpec,
    TaskLayout,
    frame_specs,
)


def test_frame_specs_from_parallel_lists():
    frames = frame_specs(['robot', 'fixture', 'target'], ['', '/fixture/pose', '/target/pose'],
                         ['start', 'start', 'latest'])
    assert [f.fixed for f in frames] == [True, False, False]
    assert frames[2] == FrameSpec('target', '/target/pose', 'latest')
    assert frame_specs(['robot', 'dough'], ['', '/dough/pose']) == DOUGH_FRAMES


@pytest.mark.parametrize('names, topics, modes, says', [
    ([], [], [], 'at least one'),
    (['a', 'b'], ['', '/b'], ['start'], 'one entry per frame'),
    (['a', '2b'], ['', '/b'], [], 'frame_names entry 1'),
    (['a', 'b'], ['', 'b/pose'], [], 'frame_topics entry 1'),
    (['a', 'b'], ['', '/b'], ['start', 'first'], 'frame_modes entry 1'),
    (['a', 'a'], ['', '/b'], [], 'must not repeat a'),
    (['a', 'b'], ['/p', '/p'], [], 'must not repeat /p'),
])
def test_bad_frame_lists_name_the_entry(names, topics, modes, says):
    with pytest.raises(ValueError, match=re.escape(says)):
        frame_specs(names, topics, modes)


def test_header_round_trip_and_legacy_models():
    layout = TaskLayout(frame_specs(['robot', 'cup'], ['', '/cup/pose']), POSE_DIMS)
    again = TaskLayout.from_header({'task': layout.to_header()}, 8)
    assert again == layout and again.learns_orientation
    assert TaskLayout.from_header({}, 4) == TaskLayout(DOUGH_FRAMES, POSITION_DIMS)
    with pytest.raises(ValueError, match='D = 4'):
        TaskLayout.from_header({'task': layout.to_header()}, 4)
    with pytest.raises(ValueError, match='malformed'):
        TaskLayout.from_header({'task': {'frames': [{'topic': ''}]}}, 4)


def test_mismatch_names_both_frame_lists():
    model = TaskLayout(DOUGH_FRAMES)
    assert model.mismatch(TaskLayout(frame_specs(['robot', 'dough'], ['', '/my/dough']))) is None
    reason = model.mismatch(TaskLayout(frame_specs(['robot', 'cup', 'plate'],
                                                   ['', '/cup', '/plate'])))
    assert "['robot', 'dough']" in reason and "['robot', 'cup', 'plate']" in reason
    moved = model.mismatch(TaskLayout(frame_specs(['robot', 'dough'], ['/robot', ''])))
    assert 'fixed base' in moved


def test_frame_parameters_are_declared_once_and_validated():
    from dataclasses import dataclass

    from tp_gmm_nodes.task_layout import task_frame_config
    from tp_gmm_runtime.config import ParameterError, help_text

    @dataclass(frozen=True)
    class Config(task_frame_config(runtime=False)):
        pass

    assert Config().frames == DOUGH_FRAMES
    assert not Config.spec('frame_topics').runtime
    assert 'frame_modes' in help_text('x', 'y', Config)
    three = Config(frame_names=['robot', 'fixture', 'target'],
                   frame_topics=['', '/fixture/pose', '/target/pose'],
                   frame_modes=['start', 'start', 'start'])
    assert [f.name for f in three.frames] == ['robot', 'fixture', 'target']
    with pytest.raises(ParameterError, match=r"^frame_topics entry 1 'fixture' must be"):
        Config(frame_topics=['', 'fixture'])
    with pytest.raises(ParameterError, match='one entry per frame') as err:
        Config(frame_names=['robot'])
    assert err.value.name == 'frame_names'
