"""The worked example's plain parts: its parameters file, cases, nominal motion and metrics."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from tp_gmm_core import quaternion as quat
from tp_gmm_core.tasks.approach_place import (
    PlaceSituation,
    TablePose,
    approach_place_demo,
    demonstration_place_situations,
)
from tp_gmm_examples.example_place import DEFAULT_CONFIG
from tp_gmm_examples.example_place_report import (
    FrameMove,
    PlaceCase,
    PlaceTaskConfig,
    Reproduction,
    evaluate,
    example_cases,
    movement_times,
    nominal_motion,
    write_results,
)

SITUATION = PlaceSituation(TablePose(0.5, 0.25, 0.3), TablePose(0.5, -0.25, -0.2))


def _node_configs():
    from tp_gmm_nodes.demo_recorder import DemoRecorder
    from tp_gmm_nodes.live_view import LiveView
    from tp_gmm_nodes.reproducer import Reproducer
    from tp_gmm_nodes.trainer import Trainer
    return {cls.NAME: cls.CONFIG for cls in (DemoRecorder, Trainer, Reproducer, LiveView)}


def test_every_parameter_of_the_task_file_is_declared_by_its_nodes_and_valid():
    """A misspelt or undeclared name in a parameters file is silently ignored by rcl: here it
    fails, naming the node and the parameter."""
    raw = yaml.safe_load(DEFAULT_CONFIG.read_text())
    configs = _node_configs()
    shared = raw['/**']['ros__parameters']
    declared = {node: {s.name for s in cls.parameters()} for node, cls in configs.items()}
    for name in shared:
        assert any(name in names for names in declared.values()), f'/**: {name} is declared ' \
            'by no node'
    for node, cls in configs.items():
        own = raw[node]['ros__parameters']
        values = {**{k: v for k, v in shared.items() if k in declared[node]}, **own}
        cls.from_mapping(values)          # raises on an unknown name or a bad value


def test_the_task_file_gives_the_frames_and_topics_of_the_example():
    config = PlaceTaskConfig.load(DEFAULT_CONFIG)
    assert [f.describe() for f in config.frames] == [
        'robot (fixed base)', 'fixture (/fixture/pose, start)', 'target (/target/pose, start)']
    assert config.tool_topic == '/arm/tool_pose'
    assert config.command_topic == '/arm/impedance_command'
    assert set(config.recorded_topics) == {'/arm/tool_pose', '/fixture/pose', '/target/pose'}
    assert config.params['trainer']['learn_orientation'] is True
    assert config.params['demo_recorder']['tool_pose_topic'] == '/arm/tool_pose'   # from /**


@pytest.mark.parametrize('frames, reason', [
    (("['fixture', 'target']", "['/f', '/t']"), 'three frames, the fixed robot base first'),
    (("['robot', 'a', 'b']", "['/r', '/f', '/t']"), 'three frames, the fixed robot base first'),
    (("['robot', 'a']", "['', '/f', '/t']"), 'one entry per frame'),
])
def test_a_task_file_with_other_frames_is_refused_naming_the_file(tmp_path, frames, reason):
    path = tmp_path / 'bad.yaml'
    path.write_text(f'/**:\n  ros__parameters:\n    frame_names: {frames[0]}\n'
                    f'    frame_topics: {frames[1]}\n    tool_pose_topic: /t\n'
                    'reproducer:\n  ros__parameters:\n    command_topic: /c\n'
                    'demo_recorder:\n  ros__parameters:\n    topics: [/t]\n')
    with pytest.raises(ValueError, match=reason) as err:
        PlaceTaskConfig.load(path)
    assert str(path) in str(err.value) and '\n' not in str(err.value)


def test_an_unreadable_task_file_is_one_line(tmp_path):
    with pytest.raises(ValueError, match='cannot read the task configuration'):
        PlaceTaskConfig.load(tmp_path / 'missing.yaml')


def test_the_nominal_motion_is_the_noise_free_demonstration_at_any_time():
    fine = approach_place_demo(SITUATION, variability=0.0, duration=10.0, rate=1000.0)
    x, q = nominal_motion(SITUATION, fine.t, 10.0)        # mostly between its 200 Hz samples
    assert np.abs(x - fine.x).max() < 5e-5
    assert np.degrees(quat.angle_between(q, fine.q)).max() < 0.1
    x_end, _ = nominal_motion(SITUATION, np.array([-1.0, 11.0]), 10.0)    # held at the ends
    assert np.allclose(x_end, fine.x[[0, -1]], atol=1e-12)


def test_cases_move_the_target_before_the_carry_and_once_the_object_before_the_grasp():
    rng = np.random.default_rng(3)
    cases = example_cases(demonstration_place_situations(rng, 6), 3, np.random.default_rng(4))
    assert [[(m.frame, m.at) for m in c.moves] for c in cases] == [
        [('target', 0.45)], [('target', 0.45)], [('object', 0.08), ('target', 0.45)]]
    for c in cases:
        moved = c.final.target
        assert math.hypot(moved.x - c.situation.target.x, moved.y - c.situation.target.y) \
            == pytest.approx(0.05)
        assert abs(math.degrees(moved.yaw - c.situation.target.yaw)) == pytest.approx(20.0)
    assert cases[2].final.obj != cases[2].situation.obj and cases[0].final.obj == \
        cases[0].situation.obj


def test_frame_moves_are_checked():
    with pytest.raises(ValueError, match="'object' or 'target'"):
        FrameMove(0.5, 'robot', SITUATION.target)
    with pytest.raises(ValueError, match='during the movement'):
        FrameMove(1.0, 'target', SITUATION.target)


def _case() -> PlaceCase:
    moved = TablePose(SITUATION.target.x + 0.03, SITUATION.target.y + 0.04,
                      SITUATION.target.yaw + 0.3)
    return PlaceCase('moved', SITUATION, (FrameMove(0.45, 'target', moved),))


def _following(situation: PlaceSituation, case: PlaceCase) -> Reproduction:
    t = np.arange(0.0, 10.0 + 1e-9, 0.005)
    x, q = nominal_motion(situation, t, 10.0)
    return Reproduction(case, t, x, -q, x[0] + [0.0, 0.0, 0.01], 10.0, 10.0, 10.0, [4.5],
                        [3])


def test_a_reproduction_that_follows_the_moved_frames_has_no_error():
    case = _case()
    m = evaluate(_following(case.final, case))    # negated quaternions: the same orientations
    assert m.position_rmse_m < 1e-9 and m.orientation_max_deg < 1e-4
    assert m.place_error_m < 1e-9 and m.end_error_m < 1e-9
    assert m.start_error_m == pytest.approx(0.01)
    assert m.place_from_original_target_m == pytest.approx(0.05)
    assert m.place_orientation_error_deg < 1e-4
    assert m.place_orientation_from_original_deg == pytest.approx(math.degrees(0.3), abs=0.1)
    assert m.moves[0]['frame'] == 'target' and m.products_after_move == [3]


def test_a_reproduction_that_ignores_the_move_is_measured_off_by_the_move():
    case = _case()
    m = evaluate(_following(case.situation, case))       # kept the frames of before the move
    assert m.place_error_m == pytest.approx(0.05, abs=1e-6)
    assert m.place_from_original_target_m < 1e-9
    assert m.place_orientation_error_deg == pytest.approx(math.degrees(0.3), abs=0.1)
    assert m.orientation_max_deg == pytest.approx(math.degrees(0.3), abs=0.5)
    t = _following(case.situation, case).t
    early = t < 5.2                       # before the carry (phase 0.52): no difference
    x0, _ = nominal_motion(case.situation, t[early], 10.0)
    x1, _ = nominal_motion(case.final, t[early], 10.0)
    assert np.abs(x0 - x1).max() < 1e-12


def test_results_are_written_whole(tmp_path):
    case = _case()
    rep = _following(case.final, case)
    written = write_results(tmp_path / 'out', [rep], [evaluate(rep)],
                            [approach_place_demo(SITUATION, rng=np.random.default_rng(0))],
                            {'failed': []})
    assert [p.name for p in written] == ['example_place.png', 'example_place.json']
    data = json.loads((tmp_path / 'out' / 'example_place.json').read_text())
    assert data['failed'] == [] and data['cases'][0]['name'] == 'moved'
    assert sorted(p.name for p in (tmp_path / 'out').iterdir()) == [
        'example_place.json', 'example_place.png']
    assert write_results(tmp_path / 'none', [], [], [], {'failed': ['x']})[0].name == \
        'example_place.json'


def test_a_bad_task_file_is_a_failed_step_with_the_results_written(tmp_path):
    from tp_gmm_examples.example_place import main, parse_args, run
    args = ['--config', str(tmp_path / 'missing.yaml'), '--data-root', str(tmp_path)]
    outcome = run(parse_args(args))
    assert len(outcome.failed) == 1
    assert outcome.failed[0].startswith('configuration: cannot read the task configuration ')
    data = json.loads((tmp_path / 'results' / 'example_place.json').read_text())
    assert data['failed'] == outcome.failed and data['cases'] == []
    assert main(args) == 1


@pytest.mark.parametrize('argv, reason', [(['--demos', '1'], '--demos must be at least 2'),
                                          (['--cases', '0'], '--cases must be at least 1'),
                                          (['--replay-speed', '-1'], '--replay-speed must be')])
def test_bad_options_are_refused(argv, reason, capsys):
    from tp_gmm_examples.example_place import parse_args
    with pytest.raises(SystemExit):
        parse_args(argv)
    assert reason in capsys.readouterr().err


def test_movement_time_is_rebuilt_as_the_reproducer_counts_it():
    """Commands carry no time: a tick late by more than 10 periods advanced the movement by 10
    periods only (the movement slows down on a loaded host), so its commands are that late."""
    sent = 1000.0 + np.r_[np.arange(0, 1.0, 0.005), 1.3 + np.arange(0, 1.0, 0.005)]
    t = movement_times(sent, 200.0)
    assert t[0] == 0.0 and t[199] == pytest.approx(0.995)
    assert t[200] == pytest.approx(0.995 + 0.05)           # 0.305 s late: 10 periods counted
    assert t[-1] == pytest.approx(1.045 + 0.995)
    assert np.all(np.diff(movement_times(sent[::-1], 200.0)) == 0.0)   # never backwards


def test_the_control_rate_is_the_reproducers_unless_the_file_sets_one():
    config = PlaceTaskConfig.load(DEFAULT_CONFIG)
    assert config.control_rate == 200.0
