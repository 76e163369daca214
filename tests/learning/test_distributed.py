"""Training scales past one process: two CPU processes train together with DistributedDataParallel (gloo)."""

import os
from pathlib import Path
import socket
import subprocess
import sys

import torch

from nidm_ros.learning.checkpoint import load_checkpoint

ROOT = Path(__file__).resolve().parents[2]


def free_loopback_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_two_gloo_processes_train_one_model_on_loopback(dataset_path, tmp_path):
    out = tmp_path / 'nidm.pt'
    env = dict(os.environ, MASTER_ADDR='127.0.0.1', GLOO_SOCKET_IFNAME='lo',
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    command = [sys.executable, '-m', 'torch.distributed.run', '--nnodes', '1', '--nproc-per-node', '2',
               '--master-addr', '127.0.0.1', '--master-port', str(free_loopback_port()),
               '-m', 'nidm_ros.cli', 'train', '--model', 'nidm', '--dataset', str(dataset_path), '--out', str(out),
               '--epochs', '1', '--max-steps', '3', '--batch-size', '64', '--no-progress',
               '--set', 'history_hidden=16', '--set', 'future_hidden=8', '--set', 'attention_hidden=16']
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert done.stdout.count('best validation loss') == 1  # only the first process reports
    policy, info = load_checkpoint(out)
    assert info.metrics['processes'] == 2 and info.metrics['steps'] == 3
    assert all(torch.isfinite(p).all() for p in policy.parameters())
