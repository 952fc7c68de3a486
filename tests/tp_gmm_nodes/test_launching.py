"""The environment node processes get from :mod:`tp_gmm_nodes.launching`."""
from __future__ import annotations

import subprocess
import sys

from tp_gmm_nodes.launching import NODE_ENVIRONMENT, ros_environment


def test_node_processes_run_blas_on_one_thread_unless_told_otherwise():
    # OpenBLAS's own threads on a busy 2-core host made one 'lqt' plan of a pose model take
    # 50 ms to 10 s instead of 2 ms: a node's matrices are small, one thread each.
    env = ros_environment(7, base={'PATH': '/usr/bin'})
    assert env['OPENBLAS_NUM_THREADS'] == '1' == NODE_ENVIRONMENT['OPENBLAS_NUM_THREADS']
    assert ros_environment(7, base={'OPENBLAS_NUM_THREADS': '4'})['OPENBLAS_NUM_THREADS'] == '4'
    probe = ('import numpy, scipy.linalg\n'
             'from threadpoolctl import threadpool_info\n'
             "print(sorted({i['num_threads'] for i in threadpool_info() "
             "if i['user_api'] == 'blas'}))")
    out = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                         timeout=120, env=ros_environment(7), check=True).stdout
    assert out.strip() == '[1]'
