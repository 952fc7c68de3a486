"""The place scene in PyBullet: its home pose, fixture, object and target, the virtual gripper,
and the simulated teacher demonstrating the place task in teach mode (no ROS)."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import quaternion as quat
from tp_gmm_core.tasks.approach_place import (
    GRIPPER_DOWN,
    PLACE_START,
    START_TILT,
    TablePose,
    approach_place_demo,
)
from wam_sim_bridge.controller import ControllerGains
from wam_sim_bridge.kinematics import forward_kinematics, pin_down_rotation, rotation_error
from wam_sim_bridge.place_scene import (
    OBJECT_COLOR,
    PLACE_HOME,
    TARGET_COLOR,
    PlaceConfig,
    PlaceGeometry,
    PlaceScene,
)
from wam_sim_bridge.place_sim import PlaceSimulation
from wam_sim_bridge.scene import WamScene
from wam_sim_bridge.sim import Mode, SimConfig

pytestmark = pytest.mark.sim

FIXTURE = (0.42, 0.31, -0.6)
TARGET = (0.58, -0.20, 0.5)


def test_place_home_is_the_task_start_pose():
    T = forward_kinematics(PLACE_HOME)
    start = quat.multiply(quat.exp(np.array([0.0, START_TILT, 0.0])), GRIPPER_DOWN)
    assert T[:3, 3] == pytest.approx(PLACE_START, abs=1e-3)
    assert np.degrees(quat.angle_between(quat.from_rotation_matrix(T[:3, :3]), start)) < 0.1


@pytest.fixture(params=[True, False], ids=['centring', 'rigid'])
def place_scene(request):
    scene = WamScene(home=PLACE_HOME)
    scene.remove_dough()
    place = PlaceScene(scene, PlaceConfig(PlaceGeometry(centring=request.param),
                                          fixture=FIXTURE, target=TARGET))
    yield scene, place
    scene.close()


def settle(scene, seconds=0.2):
    """Physics steps with the arm held by gravity compensation alone (no teacher, no tool
    collisions in this scene)."""
    for _ in range(int(seconds / scene.time_step)):
        state = scene.robot_state()
        scene.step(state.bias, state.qd)


def test_the_camera_sees_the_object_and_the_target_where_they_are(place_scene):
    """The bodies are in the rendered image at the projection of their tops (a colour-based
    tracker could find them as the dough detector finds the dough)."""
    scene, place = place_scene
    scene.reset_robot([2.2, 0.3, 0.0, 2.6, 0.0, 0.3, 0.0])       # the arm out of the view
    image = scene.render().astype(int)
    for color, top in ((OBJECT_COLOR, place.situation.obj.position + [0, 0, 0.03]),
                       (TARGET_COLOR, place.situation.target.position)):
        v, u = np.nonzero(np.all(np.abs(image - color) <= 12, axis=2))
        assert len(u) > 200, color
        assert [u.mean(), v.mean()] == pytest.approx(scene.camera.project(top)[0], abs=1.5)


def test_the_object_stands_in_the_fixture_and_moves_with_it(place_scene):
    scene, place = place_scene
    settle(scene)
    centre, q = place.object_pose()
    g = place.geometry
    assert centre == pytest.approx([FIXTURE[0], FIXTURE[1], g.object_height / 2], abs=1e-4)
    assert np.degrees(quat.angle_between(q, place.fixture.quaternion)) < 0.05
    situation = place.situation
    assert situation.obj.position == pytest.approx(centre, abs=1e-4)
    assert situation.target.position == pytest.approx([TARGET[0], TARGET[1], g.target_height])
    place.set_fixture(TablePose(0.45, 0.2, 0.3))
    settle(scene)
    assert place.object_pose()[0] == pytest.approx([0.45, 0.2, g.object_height / 2], abs=1e-4)
    place.set_target(TablePose(0.5, -0.3, 0.0))       # the object stays where it is
    settle(scene)
    assert place.object_pose()[0][:2] == pytest.approx([0.45, 0.2], abs=1e-4)


def joints_at(position, yaw, q0=PLACE_HOME):
    """Joint angles putting the tool point at ``position`` (3,), gripper down at ``yaw``
    (damped least squares on the DH kinematics)."""
    goal = pin_down_rotation(yaw)
    q = np.array(q0, dtype=float)
    for _ in range(100):
        T = forward_kinematics(q)
        e = np.r_[np.asarray(position) - T[:3, 3], rotation_error(T[:3, :3], goal)]
        J = np.empty((6, 7))
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = 1e-6
            T2 = forward_kinematics(q + dq)
            J[:, j] = np.r_[T2[:3, 3] - T[:3, 3], rotation_error(T[:3, :3], T2[:3, :3])] / 1e-6
        q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e)
    return q


def test_gripper_grasps_a_slow_tool_near_the_object_and_holds_it(place_scene):
    scene, place = place_scene
    centre, _ = place.object_pose()
    # The tool 4 mm off the object's centre across its width, 2 mm along it, 6 mm above,
    # and turned by 8 deg from its yaw.
    near = centre + place.fixture.rotation @ [0.002, 0.004, 0.006]
    scene.reset_robot(joints_at(near, FIXTURE[2] + np.radians(8.0)))
    assert scene.robot_state(dynamics=False).position == pytest.approx(near, abs=1e-4)
    assert place.update(near, [0.0, 0.0, -0.05]) == [] and not place.holding     # too fast
    assert place.update(centre + [0.0, 0.0, 0.02], [0.0, 0.0, 0.0]) == []        # too far
    text = place.update(near, [0.0, 0.0, 0.0])[0]
    assert text.startswith('grasped') and place.holding, text
    assert place.payload == place.geometry.object_mass

    def in_tool() -> tuple[np.ndarray, np.ndarray]:
        tool = scene.robot_state(dynamics=False)
        p, q = place.object_pose()
        return tool.rotation.T @ (p - tool.position), quat.multiply(
            quat.conjugate(quat.from_rotation_matrix(tool.rotation)), q)

    # Closed like a parallel gripper: centred between the fingers (tool y), turned to them
    # (upright, its x along the tool's), its offset along the fingers and in height kept;
    # without centring, held where it was.
    settle(scene, 0.05)
    offset, turned = in_tool()
    before = pin_down_rotation(FIXTURE[2] + np.radians(8.0)).T @ (centre - near)
    assert abs(before[1]) > 0.003 and before[2] == pytest.approx(0.006)   # z down: below
    upright = np.degrees(quat.angle_between(turned, [1.0, 0.0, 0.0, 0.0]))
    if place.geometry.centring:
        assert offset == pytest.approx([before[0], 0.0, before[2]], abs=5e-4)
        assert upright < 0.5
    else:
        assert offset == pytest.approx(before, abs=5e-4)
        assert upright == pytest.approx(8.0, abs=0.5)
    # Held: carried with the tool link wherever the arm goes, not released off the target.
    scene.reset_robot(PLACE_HOME)
    settle(scene, 0.1)
    assert in_tool()[0] == pytest.approx(offset, abs=2e-3)
    assert place.object_pose()[0][2] > 0.4                # lifted with the tool
    # Over the target but high above it: still held (released only when set down on it).
    held, _ = place.object_pose()
    place.set_target(TablePose(held[0], held[1], 0.0))
    assert place.update(held, [0.0, 0.0, 0.0]) == [] and place.holding
    # After a release, not grasped again until the tool has been away from the object.
    place.release()
    assert not place.holding and place.payload == 0.0
    assert place.update(held, [0.0, 0.0, 0.0]) == [] and not place.holding
    assert place.update(held + [0.0, 0.0, 0.1], [0.0, 0.0, 0.0]) == []
    assert 'grasped' in place.update(held, [0.0, 0.0, 0.0])[0]
    place.reset()
    settle(scene)
    assert not place.holding
    assert place.object_pose()[0][:2] == pytest.approx(FIXTURE[:2], abs=1e-4)


@pytest.fixture(scope='module')
def demonstration():
    """One demonstration of the nominal motion (variability 0) in teach mode: the sampled tool
    poses, the gripper's log, the object's pose at the end, the simulator's situation."""
    logs: list[tuple[float, str]] = []
    cfg = SimConfig(home=PLACE_HOME, gains=ControllerGains(rest_posture=PLACE_HOME),
                    teach_duration=10.0, teach_variability=0.0)
    sim = PlaceSimulation(cfg, PlaceConfig(fixture=FIXTURE, target=TARGET),
                          log=lambda level, text: logs.append((sim.time, text)))
    try:
        run = sim.start_teaching()
        rows, held = [], []
        while not run.event.is_set():
            r = sim.step()
            rows.append([r.time - run.start_time, *r.position, *r.quaternion])
            held.append(sim.place.holding)
            if sim.place.holding:
                rows[-1].extend(sim.object_pose()[0] - r.position)
            else:
                rows[-1].extend([np.nan] * 3)
        modes = sim.mode
        for _ in range(250):                                    # the object settles
            sim.step()
        yield {'rows': np.array(rows), 'held': np.array(held), 'logs': logs, 'run': run,
               'object': sim.object_pose(), 'situation': sim.situation, 'mode': modes,
               'gripper': sim.pop_gripper_changes()}
    finally:
        sim.close()


def test_teacher_demonstrates_the_nominal_motion_with_its_orientation(demonstration):
    d = demonstration
    assert d['run'].success, d['run'].message
    rows = d['rows']
    nominal = approach_place_demo(d['situation'], variability=0.0, duration=10.0, rate=500.0)
    n = min(len(rows), len(nominal.t))
    position = np.linalg.norm(rows[:n, 1:4] - nominal.x[:n], axis=1)
    angle = np.degrees(quat.angle_between(rows[:n, 4:8], nominal.q[:n]))
    tilt = np.degrees(quat.angle_between(nominal.q[:n], nominal.q[0]))
    print(f'recorded vs nominal: position max {1e3 * position.max():.1f} mm, RMS '
          f'{1e3 * np.sqrt(np.mean(position ** 2)):.1f} mm; orientation max {angle.max():.2f} '
          f'deg, RMS {np.sqrt(np.mean(angle ** 2)):.2f} deg (the nominal turns by up to '
          f'{tilt.max():.0f} deg)')
    # The arm's own motion: it follows the task's (tilts and turns of 40+ deg included), and
    # lags it by a little, never much (the largest lag where the wrist passes q6 = 0).
    assert tilt.max() > 40
    assert 0.5e-3 < position.max() < 0.025 and np.sqrt(np.mean(position ** 2)) < 0.008
    assert 0.05 < angle.max() < 10 and np.sqrt(np.mean(angle ** 2)) < 2.5
    assert d['mode'] is Mode.HOLD


def test_teacher_grasps_carries_and_places_the_object_on_the_target(demonstration):
    d = demonstration
    texts = [text for _, text in d['logs']]
    assert [t.split()[0] for t in texts] == ['grasped', 'released'], texts
    assert d['gripper'] == ['open', 'holding', 'open']
    # Grasped in the grasp phase (0.35-0.42 of the 10 s), released at the placement (0.88).
    held = d['rows'][d['held']]
    assert 3.2 < held[0, 0] < 4.2 and 8.3 < held[-1, 0] < 8.9
    # Carried rigidly: the object's centre keeps its offset to the tool point.
    offsets = held[:, 8:11]
    assert np.ptp(offsets, axis=0).max() < 2e-3
    # Set down on the target, upright at its yaw, within a few mm of the nominal placement.
    situation = d['situation']
    centre, q = d['object']
    nominal = situation.target.position + [0.0, 0.0, situation.obj.height]
    print(f'object placed {1e3 * np.linalg.norm(centre - nominal):.1f} mm and '
          f'{np.degrees(quat.angle_between(q, situation.target.quaternion)):.2f} deg from the '
          'nominal placement')
    assert np.linalg.norm(centre - nominal) < 0.006
    assert np.degrees(quat.angle_between(q, situation.target.quaternion)) < 2.0
