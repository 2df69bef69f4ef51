"""Policy server and robot simulator over loopback UDP, with and without injected loss."""
import shutil
import socket
import struct
import threading

import numpy as np
import pytest

from sles_jax import load_policy
from sles_jax.robot import robot_sim, serve, wire
from sles_jax.robot.robot_sim import Refused, RemotePolicy, run_episode
from sles_jax.robot.serve import PolicyServer


def robot(srv, **kw):
    """A robot asking ``srv`` for the policy it serves."""
    return RemotePolicy(srv.address, run=srv.policy.run, agent=srv.policy.index, **kw)


@pytest.fixture
def server(trained, request):
    run_dir, index = trained[request.param]
    srv = PolicyServer(load_policy(run_dir, index), "127.0.0.1", 0)
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield srv, run_dir, index
    srv.close()
    thread.join(timeout=5)


@pytest.mark.parametrize("server", [pytest.param("ddpg_pendulum", marks=pytest.mark.full),
                                    pytest.param("dqn_pendulum", marks=pytest.mark.full), "ddqn_bitflip"], indirect=True)
def test_actions_over_udp_equal_in_process_actions(server):
    srv, run_dir, index = server
    policy = load_policy(run_dir, index)
    remote = robot(srv, timeout=0.5)
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs = rng.uniform(-1, 1, policy.obs_size).astype(np.float32)
        if policy.static.env == "bitflip":
            obs = (obs > 0).astype(np.float32)
        obs = np.round(obs * wire.SCALE) / wire.SCALE  # what survives Q16.16
        np.testing.assert_allclose(remote(obs), np.atleast_1d(policy(obs)), atol=1 / wire.SCALE)
    assert remote.retransmissions == 0


@pytest.mark.full
@pytest.mark.parametrize("server", ["ddpg_pendulum"], indirect=True)
def test_an_episode_completes_under_30_percent_loss(server):
    srv, run_dir, index = server
    lossless_return, steps, actions = run_episode(run_dir, index, robot(srv, timeout=0.5))
    lossy = robot(srv, timeout=0.02, retries=60, loss=0.3, seed=1)
    total, lossy_steps, lossy_actions = run_episode(run_dir, index, lossy)
    assert lossy_steps == steps == 50
    assert lossy.channel.lost > 10 and lossy.retransmissions >= lossy.channel.lost // 2
    np.testing.assert_allclose(lossy_actions, actions)  # retries change nothing but time
    assert total == pytest.approx(lossless_return)


@pytest.mark.parametrize("server", ["ddqn_bitflip"], indirect=True)
def test_bad_datagrams_are_answered_with_errors_and_counted_never_fatal(server):
    srv, run_dir, index = server
    p = srv.policy
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(2.0)
    good = wire.encode(wire.STATE, 5, np.zeros(8), p.run, p.index)
    v1 = b"SLES" + bytes([1, 1, 0, 0]) + struct.pack("!IH", 11, 8) + bytes(32)  # a robot of wire version 1
    cases = [(b"", "malformed datagram (truncated, 0 bytes)"), (b"garbage", "malformed datagram (bad magic"),
             (good[:-2], "malformed datagram (truncated"), (good + b"\0\0\0\0", "malformed datagram (oversized"),
             (v1, "wire version 1 is not spoken here: this server speaks version 2; update the robot side"),
             (wire.encode(wire.STATE, 6, np.zeros(3), p.run, p.index), "wrong observation size: this server serves "
              f"agent {p.index} of run {p.run:08x} (8 observations), the request is for agent {p.index} of run "
              f"{p.run:08x} (3 observations)")]
    for bad, text in cases:
        sock.sendto(bad, srv.address)
        reply, _ = wire.decode(sock.recv(65535))
        assert reply.kind == wire.ERROR and text in reply.text, reply.text
        assert (reply.run, reply.agent) == (p.run, p.index)
    assert reply.sequence == 6  # the request's number, so the robot can tell which request failed
    sock.sendto(wire.encode(wire.ACTION, 7, np.zeros(8)), srv.address)  # a reply is never answered
    sock.sendto(good, srv.address)
    reply, _ = wire.decode(sock.recv(65535))
    assert reply.kind == wire.ACTION and reply.sequence == 5
    assert sum(srv.dropped.values()) == 7
    assert srv.dropped["wrong observation size"] == 1 and srv.dropped["wrong version"] == 1
    assert srv.dropped["not a state"] == 1 and srv.dropped["truncated"] == 2


@pytest.mark.full  # asks for a pendulum agent too
@pytest.mark.parametrize("server", ["ddqn_bitflip"], indirect=True)
def test_a_robot_of_another_policy_is_told_in_one_line(server, trained, capsys):
    """The issue's cases: another agent of the same run, and a robot from another run (another bit length)."""
    srv, run_dir, index = server
    p = srv.policy
    other_agent = trained["ddpg_bitflip"]
    assert other_agent[0] == run_dir and other_agent[1] != index
    with pytest.raises(Refused, match=f"refused request 1: wrong agent: this server serves agent {index} of run "
                                      f"{p.run:08x} \\(8 observations\\), the request is for agent {other_agent[1]}"):
        RemotePolicy(srv.address, run=p.run, agent=other_agent[1])(np.zeros(8))
    pend_run, pend_agent = trained["ddpg_pendulum"]
    port = str(srv.address[1])
    assert robot_sim.main([str(pend_run), "--agent", str(pend_agent), "--port", port]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: the server at 127.0.0.1:{port} refused request 1: "
                                                    "wrong run: this server serves agent"), err
    assert srv.answered == 0


@pytest.mark.full
@pytest.mark.parametrize("server", ["ddpg_pendulum"], indirect=True)
def test_the_server_compiles_before_it_listens_and_counts_are_per_episode(server, capsys):
    srv, run_dir, index = server
    assert srv.policy.traces == 1  # compiled in the constructor, before any request came
    rc = robot_sim.main([str(run_dir), "--agent", str(index), "--port", str(srv.address[1]), "--episodes", "3",
                         "--loss", "0.2", "--timeout", "0.05"])
    assert rc == 0 and srv.policy.traces == 1
    lines = capsys.readouterr().out.strip().splitlines()
    episodes = [tuple(int(line.split(k)[1].split(",")[0]) for k in ("retries ", "datagrams lost ")) for line in lines[:3]]
    total = lines[3].split("retries ")[1]
    assert lines[3].startswith("total: 3 episodes, 150 steps")
    assert [int(total.split(",")[0]), int(total.split("datagrams lost ")[1])] == [sum(c) for c in zip(*episodes)]
    assert all(lost > 0 for _, lost in episodes)  # 20 % of 2 x 50 datagrams per episode


def test_cli_bad_input_is_one_line_exit_2(trained, tmp_path, capsys):
    run_dir, index = trained["ddqn_bitflip"]
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    (broken / "params" / "agent_00000.npz").unlink()
    cases = [
        (serve.main, [str(run_dir), "--agent", "0", "--port", "99999"],
         "error: argument --port: invalid value '99999': must be an integer in 0..65535"),
        (serve.main, [str(broken), "--agent", "0", "--port", "0"], f"error: {broken}/params/agent_00000.npz is missing"),
        (serve.main, [str(run_dir), "--agent", "0", "--host", "256.1.1.1"], "error: cannot listen on 256.1.1.1:5005"),
        (robot_sim.main, [str(run_dir), "--agent", "0", "--timeout", "-1"],
         "error: argument --timeout: invalid value '-1': must be a number of seconds > 0"),
        (robot_sim.main, [str(run_dir), "--agent", "0", "--loss", "1.5"],
         "error: argument --loss: invalid value '1.5': must be a probability in [0, 1)"),
        (robot_sim.main, [str(run_dir), "--agent", "0", "--loss", "-0.5"],
         "error: argument --loss: invalid value '-0.5': must be a probability in [0, 1)"),
        (robot_sim.main, [str(run_dir), "--agent", "0", "--port", "-1"],
         "error: argument --port: invalid value '-1': must be an integer in 0..65535"),
        (robot_sim.main, [str(run_dir), "--agent", "9"], "error: invalid agent index 9"),
    ]
    for main, argv, needle in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(needle), (argv, err)
