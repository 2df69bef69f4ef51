"""Policy server and robot simulator over loopback UDP, with and without injected loss."""
import socket
import threading

import numpy as np
import pytest

from sles_jax import load_policy
from sles_jax.robot import wire
from sles_jax.robot.robot_sim import RemotePolicy, run_episode
from sles_jax.robot.serve import PolicyServer


@pytest.fixture
def server(trained, request):
    run_dir, index = trained[request.param]
    srv = PolicyServer(load_policy(run_dir, index), "127.0.0.1", 0)
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield srv, run_dir, index
    srv.close()
    thread.join(timeout=5)


@pytest.mark.parametrize("server", ["ddpg_pendulum", "dqn_pendulum", "ddqn_bitflip"], indirect=True)
def test_actions_over_udp_equal_in_process_actions(server):
    srv, run_dir, index = server
    policy = load_policy(run_dir, index)
    remote = RemotePolicy(srv.address, timeout=0.5)
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs = rng.uniform(-1, 1, policy.obs_size).astype(np.float32)
        if policy.static.env == "bitflip":
            obs = (obs > 0).astype(np.float32)
        obs = np.round(obs * wire.SCALE) / wire.SCALE  # what survives Q16.16
        np.testing.assert_allclose(remote(obs), np.atleast_1d(policy(obs)), atol=1 / wire.SCALE)
    assert remote.retransmissions == 0


@pytest.mark.parametrize("server", ["ddpg_pendulum"], indirect=True)
def test_an_episode_completes_under_30_percent_loss(server):
    srv, run_dir, index = server
    lossless_return, steps, actions = run_episode(run_dir, index, RemotePolicy(srv.address, timeout=0.5))
    lossy = RemotePolicy(srv.address, timeout=0.02, retries=60, loss=0.3, seed=1)
    total, lossy_steps, lossy_actions = run_episode(run_dir, index, lossy)
    assert lossy_steps == steps == 50
    assert lossy.channel.lost > 10 and lossy.retransmissions >= lossy.channel.lost // 2
    np.testing.assert_allclose(lossy_actions, actions)  # retries change nothing but time
    assert total == pytest.approx(lossless_return)


@pytest.mark.parametrize("server", ["ddqn_bitflip"], indirect=True)
def test_bad_datagrams_are_dropped_and_counted_never_fatal(server):
    srv, run_dir, index = server
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    good = wire.encode(wire.STATE, 5, np.zeros(8))
    for bad in [b"", b"garbage", good[:-2], good + b"\0\0\0\0", b"SLES" + bytes([9]) + good[5:],
                wire.encode(wire.STATE, 6, np.zeros(3)), wire.encode(wire.ACTION, 7, np.zeros(8))]:
        sock.sendto(bad, srv.address)
    sock.settimeout(2.0)
    sock.sendto(good, srv.address)
    reply, _ = wire.decode(sock.recv(65535))
    assert reply.kind == wire.ACTION and reply.sequence == 5
    assert sum(srv.dropped.values()) == 7
    assert srv.dropped["wrong size"] == 1 and srv.dropped["wrong version"] == 1 and srv.dropped["not a state"] == 1
