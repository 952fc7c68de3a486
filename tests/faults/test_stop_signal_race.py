"""A stop signal ends every node, even when rclpy shuts the context down late; none hangs.

rclpy handles SIGINT and SIGTERM on a thread of its own: it wakes the executors (a guard
condition), then shuts the contexts down. On a busy machine that thread can lose the CPU
between the two. An executor woken in between saw a live context and waited again, for ever
when no timer or message woke it: ``wam_sim`` did not exit within 60 s of SIGINT twice in ~15
runs of ``tests/wam_sim_bridge/test_wam_sim.py`` beside two busy processes; ``trainer`` does
the same (neither has a timer once idle). Here a preloaded shim makes that window certain: it
delays ``rcl_shutdown`` by ``DELAY`` s when rclpy's signal thread calls it (not the main
thread), which is what losing the CPU there does. Before the fix both nodes hung; the others
left only at their next timer tick.

* ``test_a_late_context_shutdown_still_stops_the_node``: each node, signalled with the shim
  in place, exits 0 (and the shim says it delayed the shutdown: it was in effect). On a
  loaded host the main thread can shut the context down before the signal thread gets
  there (no delay then, the window not opened): the node is started and signalled again,
  up to ``ATTEMPTS`` times, until the shim has delayed one shutdown; every attempt must
  exit 0.
* ``test_a_stop_that_hangs_ends_at_the_deadline``: a node whose ``close`` never returns
  (a join without a timeout; then the same holding the GIL) prints its thread stacks and
  exits non-zero soon after run_node's ``stop_deadline``, instead of never.
"""
from __future__ import annotations

import shutil
import signal
import subprocess
import sys

import pytest

from tp_gmm_nodes.launching import node_command
from tp_gmm_runtime.node_runtime import STOP_DEADLINE_EXIT_CODE

pytestmark = [pytest.mark.ros, pytest.mark.faults]

DELAY = 2.0  # s; longer than the executor takes to look at the context once woken
ATTEMPTS = 4  # starts of a node until the signal thread reached rcl_shutdown first once
SHIM_SOURCE = r'''
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

/* rcl_shutdown, delayed by $RCL_SHUTDOWN_DELAY s when called on a thread other than the
   main one (rclpy's signal thread). librcl is loaded RTLD_LOCAL: look it up by name. */
int32_t rcl_shutdown(void *context) {
  static int32_t (*real)(void *) = NULL;
  if (real == NULL) {
    void *lib = dlopen("librcl.so", RTLD_NOLOAD | RTLD_LAZY);
    real = (int32_t (*)(void *))dlsym(lib ? lib : RTLD_NEXT, "rcl_shutdown");
  }
  if (syscall(SYS_gettid) != getpid()) {
    const char *text = getenv("RCL_SHUTDOWN_DELAY");
    double delay = text ? atof(text) : 0.0;
    struct timespec ts = {(time_t)delay, (long)((delay - (time_t)delay) * 1e9)};
    fprintf(stderr, "[shim] rcl_shutdown on the signal thread delayed by %g s\n", delay);
    fflush(stderr);
    nanosleep(&ts, NULL);
  }
  return real(context);
}
'''

# The line each node logs when it is up, and its parameters for the test.
NODES = {
    'wam_sim_bridge.wam_sim': ('wam_sim ready', {'camera_enabled': False}),
    'tp_gmm_nodes.trainer': ('ready: call ~/train', {'data_root': '{tmp}'}),
    'tp_gmm_nodes.demo_recorder': ('ready: bags go to', {'data_root': '{tmp}'}),
    'tp_gmm_nodes.dough_detector': ('waiting for /camera/image_raw', {}),
    'tp_gmm_nodes.reproducer': ('ready: idle', {}),
}


@pytest.fixture(scope='module')
def delay_shim(tmp_path_factory):
    """The shim built as a shared library (a C compiler is needed)."""
    cc = shutil.which('cc') or shutil.which('gcc')
    if cc is None:
        pytest.skip('no C compiler (cc) to build the rcl_shutdown delay shim')
    folder = tmp_path_factory.mktemp('shim')
    (folder / 'delay.c').write_text(SHIM_SOURCE)
    subprocess.run([cc, '-shared', '-fPIC', '-O2', '-o', str(folder / 'delay.so'),
                    str(folder / 'delay.c'), '-ldl'], check=True)
    return folder / 'delay.so'


def _start(processes, module, tmp_path, cmd=None, env=None, attempt=0):
    ready, params = NODES[module]
    params = {k: (str(tmp_path) if v == '{tmp}' else v) for k, v in params.items()}
    cmd = node_command(module, params=params) if cmd is None else cmd(params)
    name = module.rsplit('.', 1)[1] + (f'_{attempt}' if attempt else '')   # a log of its own
    proc = processes.start(name, cmd, cwd=tmp_path, env=env)
    assert proc.wait_for_output(ready, 120), proc.output()
    return proc


@pytest.mark.parametrize(('module', 'sig'), [(m, signal.SIGINT) for m in NODES]
                         + [('wam_sim_bridge.wam_sim', signal.SIGTERM)],
                         ids=[m.rsplit('.', 1)[1] for m in NODES] + ['wam_sim-SIGTERM'])
def test_a_late_context_shutdown_still_stops_the_node(processes, tmp_path, delay_shim,
                                                      module, sig):
    outputs = []
    for attempt in range(ATTEMPTS):
        proc = _start(processes, module, tmp_path, attempt=attempt,
                      env={'LD_PRELOAD': str(delay_shim), 'RCL_SHUTDOWN_DELAY': str(DELAY)})
        proc.signal(sig)
        try:
            code = proc.popen.wait(60)
        except subprocess.TimeoutExpired:
            code = None
        out = proc.output()
        assert code == 0, f'exit code {code} (None: running 60 s after the signal)\n{out[-3000:]}'
        assert 'Traceback' not in out, out[-3000:]
        outputs.append(out)
        if 'rcl_shutdown on the signal thread delayed' in out:
            break
    # the shim in effect: the late shutdown happened in one of the attempts
    assert 'rcl_shutdown on the signal thread delayed' in outputs[-1], outputs[-1][-3000:]


HANGING_CLOSE = '''
import ctypes, sys, threading
import tp_gmm_runtime.node_runtime as runtime
from wam_sim_bridge import wam_sim
runtime.run_node.__kwdefaults__['stop_deadline'] = {deadline}
if sys.argv[1] == 'join':     # e.g. a thread joined without a timeout
    wam_sim.WamSimNode.close = lambda self: threading.Event().wait()
else:                         # a C call that keeps the GIL (PyDLL does not release it)
    wam_sim.WamSimNode.close = lambda self: ctypes.PyDLL(None).sleep(3600)
sys.exit(wam_sim.main(['wam_sim'] + sys.argv[2:]))
'''


@pytest.mark.sim
@pytest.mark.parametrize(('hang', 'code', 'says'), [
    ('join', STOP_DEADLINE_EXIT_CODE,
     f'not stopped 3 s after SIGINT: thread stacks follow; exiting with code '
     f'{STOP_DEADLINE_EXIT_CODE}'),
    ('gil', 1, 'Timeout (0:00:08)!'),       # faulthandler: deadline + 5 s
])
def test_a_stop_that_hangs_ends_at_the_deadline(processes, tmp_path, hang, code, says):
    module = 'wam_sim_bridge.wam_sim'
    proc = _start(processes, module, tmp_path, cmd=lambda params: [
        sys.executable, '-c', HANGING_CLOSE.format(deadline=3.0), hang,
        *node_command(module, params=params)[3:]])
    proc.signal(signal.SIGINT)
    try:
        got = proc.popen.wait(60)
    except subprocess.TimeoutExpired:
        got = None
    out = proc.output()
    assert got == code, f'exit code {got} (None: still running after 60 s)\n{out[-3000:]}'
    assert says in out, out[-3000:]
    assert 'in close' in out or '<lambda>' in out, out[-3000:]   # the stack of the hang
