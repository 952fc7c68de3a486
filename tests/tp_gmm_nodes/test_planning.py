"""tp_gmm_nodes.planning: re-plans solved and adopted off the control tick."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import TPGMM
from tp_gmm_core.retrieval import RobotState
from tp_gmm_core.tasks import Dough, dataset_from_demos, dough_rolling_demo, task_frames
from tp_gmm_nodes.planning import BackgroundPlanner, PlanRequest
from tp_gmm_nodes.reproduction import (
    MovementController,
    ReproducerConfig,
    TaskFrames,
    make_retriever,
    plan_start,
)


@pytest.fixture(scope='module')
def model():
    rng = np.random.default_rng(2)
    doughs = [Dough(0.55, -0.1, 0.3), Dough(0.65, 0.1, -0.4), Dough(0.5, 0.12, 0.9)]
    demos = [dough_rolling_demo(d, rng=rng, duration=4.0, rate=25.0) for d in doughs]
    X, A, b, lengths = dataset_from_demos(demos)
    return TPGMM(6).fit(X, A, b, lengths=lengths)


def _frames(x, y, yaw):
    frames = TaskFrames()
    frames.update([x, y, 0.02], [0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
    return frames


def test_a_request_is_solved_and_adopted_in_the_thread(model):
    planner = BackgroundPlanner()
    try:
        retriever = model.retriever('lqt', duration=4.0, replan_interval=0.0)
        A, b = (a[0] for a in task_frames(Dough(0.6, 0.0, 0.2), 1))
        products = retriever.products(A, b)
        state = RobotState([0.45, 0.05, 0.3])
        planner.request(PlanRequest(retriever, 0.5, A, b, state, products))
        assert planner.wait_idle(60.0)
        assert planner.plans == 1 and planner.error is None
        plan = retriever.plan
        np.testing.assert_array_equal(plan.positions[0], state.position)
        assert plan.t[0] == 0.5 and not retriever.needs_plan(0.6, A, b, products)
        # The same as planning in the caller's thread.
        direct = model.retriever('lqt', duration=4.0).plan_for(0.5, A, b, state=state,
                                                               products=products)
        np.testing.assert_array_equal(plan.positions, direct.positions)
        # A request that cannot be planned leaves the current plan and says why.
        planner.request(PlanRequest(retriever, 0.7, A[:1], b[:1], state, None))
        assert planner.wait_idle(60.0)
        assert retriever.plan is plan and 'frames given, the model has P = 2' in planner.error
    finally:
        planner.close()


def test_the_controller_asks_and_never_plans_in_its_tick_when_it_has_a_planner(model):
    config = ReproducerConfig(control_rate=100.0, max_attractor_speed=0.5)
    retriever = make_retriever(model, config, duration=4.0)
    frames = _frames(0.6, 0.0, 0.2)
    robot = np.array([0.45, 0.05, 0.3])
    planner = BackgroundPlanner()
    try:
        ctl = MovementController(config, 4.0, 0.0, retriever,
                                 plan_start(retriever, frames.current, robot, config, 4.0),
                                 planner=planner)
        ctl.prepare(frames.current)
        first = retriever.plan
        ticks = [ctl.tick(0.01 * i, frames=frames, last_tool_pose=0.01 * i,
                          last_frame_poses={'dough': 0.01 * i}) for i in range(50)]
        frames.update([0.64, 0.05, 0.02], [0.0, 0.0, np.sin(0.2), np.cos(0.2)])   # moved
        tick = ctl.tick(0.5, frames=frames, last_tool_pose=0.5, last_frame_poses={'dough': 0.5})
        # The tick went on with the plan it had; the planner re-plans from the command.
        assert retriever.plan is first or planner.plans == 1
        assert planner.wait_idle(60.0) and planner.plans == 1 and retriever.plan is not first
        assert retriever.plan.t[0] == pytest.approx(0.5)
        np.testing.assert_allclose(retriever.plan.positions[0], ctl._state(0.5).position,
                                   atol=1e-9)
        after = ctl.tick(0.51, frames=frames, last_tool_pose=0.51,
                         last_frame_poses={'dough': 0.51})
        step = np.linalg.norm(after.command.position - tick.command.position)
        assert step <= 0.5 * 0.01 * (1 + 1e-9) and ctl.speed_clips == 0
        assert all(t.command is not None for t in ticks)
    finally:
        planner.close()
