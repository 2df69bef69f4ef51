"""The rover: sensor models at hand-computed poses, the MJCF in MuJoCo and MJX, kinematic vs MJX agreement."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_mjx.rover as rover
from envs_mjx.rover import geometry as geo
from envs_mjx.rover import mjx_backend, sensors

REAL, SIMPLE = geo.BODIES["real"], geo.BODIES["simple"]
BEAM_YAW = float(np.arctan2(-geo.STATION_IN[1], -geo.STATION_IN[0]))  # the LED shines this way


def pose_with_receiver_at(point, yaw, body):
    """The rover pose whose IR receiver sits at ``point`` with the rover heading ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    rx, ry = body.receiver
    return jnp.array([point[0] - (c * rx - s * ry), point[1] - (s * rx + c * ry), yaw])


@pytest.mark.parametrize("angle_deg, expected", [(0, 1 - 1.0 / 10), (69, np.cos(np.deg2rad(69)) - 0.1), (71, 0.0)])
def test_ir_receiver_on_the_beam_at_1m(angle_deg, expected):
    """Eq. 4.1 on the beam axis 1 m from the LED (no displacement): cos(angle) - distance/10; 0 beyond 70 deg."""
    receiver = geo.LED - 1.0 * geo.STATION_IN
    facing_led = BEAM_YAW + np.pi
    pose = pose_with_receiver_at(receiver, facing_led + np.deg2rad(angle_deg), REAL)
    assert float(sensors.ir_value(pose, REAL)) == pytest.approx(expected, abs=1e-5)


def test_ir_displacement_and_cone():
    facing_led = BEAM_YAW + np.pi
    off_axis = geo.LED - 1.0 * geo.STATION_IN + 0.2 * geo.STATION_LEFT  # 0.2 m beside the beam, inside the cone
    pose = pose_with_receiver_at(off_axis, facing_led, REAL)
    to_led = geo.LED - off_axis
    cos_angle = np.dot([np.cos(facing_led), np.sin(facing_led)], to_led) / np.linalg.norm(to_led)
    expected = cos_angle - 0.75 * 0.2 - np.linalg.norm(to_led) / 10
    assert float(sensors.ir_value(pose, REAL)) == pytest.approx(expected, abs=1e-5)
    outside = geo.LED - 0.5 * geo.STATION_IN + 0.3 * geo.STATION_LEFT  # 31 degrees off the beam
    assert float(sensors.ir_value(pose_with_receiver_at(outside, facing_led, REAL), REAL)) == 0.0


def test_range_finders_against_known_walls():
    # real rover at (1, 1) facing +x: front sensor at x = 1.10 sees the east wall at x = 3; right sensor at
    # y = 0.93 sees the south wall at y = 0
    np.testing.assert_allclose(sensors.ranges(jnp.array([1.0, 1.0, 0.0]), REAL), [1.9, 0.93], atol=1e-5)
    # facing -y from (0.5, 2.5): the front sensor is 2.4 m from the south wall -> capped at 2 m
    np.testing.assert_allclose(sensors.ranges(jnp.array([0.5, 2.5, -np.pi / 2]), REAL)[0], geo.RANGE_MAX)
    # the simple rover's four, at the arena centre facing +x: 1.5 - r each way
    np.testing.assert_allclose(sensors.ranges(jnp.array([1.5, 1.5, 0.0]), SIMPLE), [1.41] * 4, atol=1e-5)


def station_pose(depth, yaw_offset=0.0, lateral=0.0):
    centre = geo.STATION_OPENING + depth * geo.STATION_IN + lateral * geo.STATION_LEFT
    return jnp.array([*centre, np.arctan2(geo.STATION_IN[1], geo.STATION_IN[0]) + yaw_offset])


@pytest.mark.parametrize("body", [REAL, SIMPLE])
def test_charging_only_on_the_pads(body):
    assert bool(sensors.charging(station_pose(0.10), body))  # pads over the station's pads
    assert not bool(sensors.charging(station_pose(0.25), body))  # driven fully in: past the pads
    assert not bool(sensors.charging(station_pose(0.10, np.pi), body))  # backwards: polarity swapped
    assert not bool(sensors.charging(station_pose(-0.3), body))  # in front of the station
    assert not bool(sensors.charging(jnp.array([1.0, 1.0, 0.3]), body))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["real", "simple"])
def test_reset_never_inside_the_station_or_a_wall(kind):
    params = rover.default_params(kind)
    states, obs = jax.jit(jax.vmap(lambda k: rover.reset(params, k)))(jax.random.split(jax.random.PRNGKey(0), 4000))
    poses = states.pose
    assert not bool(jnp.any(jax.jit(jax.vmap(lambda p: sensors.inside_station(p[:2])))(poses)))
    assert not bool(jnp.any(jax.jit(jax.vmap(lambda p: sensors.collides(p, geo.BODIES[kind])))(poses)))
    assert float(poses[:, 0].min()) < 0.5 and float(poses[:, 0].max()) > 2.5  # spread over the floor
    assert obs.shape == (4000, geo.BODIES[kind].obs_size)


def test_hybrid_reward_values():
    params = rover.default_params("simple")
    on_pads = sensors.observe(station_pose(0.10), jnp.zeros(2), SIMPLE)
    assert float(rover.reward_hybrid(params, None, None, on_pads, None)) == 100.0
    away = sensors.observe(jnp.array([1.0, 1.0, BEAM_YAW]), jnp.zeros(2), SIMPLE)  # facing away from the LED
    assert float(rover.reward_hybrid(params, None, None, away, None)) == -10.0
    receiver = geo.LED - 1.0 * geo.STATION_IN
    seeing = sensors.observe(pose_with_receiver_at(receiver, BEAM_YAW + np.pi, SIMPLE), jnp.zeros(2), SIMPLE)
    assert float(rover.reward_hybrid(params, None, None, seeing, None)) == pytest.approx(10 * (-1 + 0.9), abs=1e-4)
    from sles_jax.thesis.rover_figures import reward_map

    towards, away_map = reward_map("simple", True), reward_map("simple", False)
    assert (away_map == -10).all() and towards.max() > -2 and (towards == -10).mean() > 0.5


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["simple", "real"])
def test_mjcf_loads_in_mujoco_and_mjx_and_matches_the_geometry(kind):
    m, mx, rest = mjx_backend.model(kind)
    assert m.nmat >= 1 and mx.ngeom == m.ngeom
    walls = mjx_backend.wall_geoms(kind)
    names = ["wall_south", "wall_north", "wall_west", "wall_east", "station_back", "station_left", "station_right"]
    for name, (centre, half, yaw) in zip(names, geo.wall_boxes()):
        c, h, y = walls[name]
        np.testing.assert_allclose(c, centre, atol=1e-4, err_msg=name)
        np.testing.assert_allclose(h, half, atol=1e-4, err_msg=name)
        assert abs(np.sin(y - yaw)) < 1e-4, name
    # MJX ray casting agrees with the analytic range finders
    for pose in ([1.0, 1.0, 0.0], [2.0, 0.7, 2.3], [2.2, 2.2, 0.785], [0.4, 2.6, -1.2]):
        np.testing.assert_allclose(mjx_backend.ranges(kind, jnp.array(pose)),
                                   sensors.ranges(jnp.array(pose), geo.BODIES[kind]), atol=1e-4)


def rollout(kind, backend, actions, pose0):
    params = rover.default_params(kind, backend)
    physics = mjx_backend.reset(kind, pose0) if backend == "mjx" else None
    state = rover.State(pose0, jnp.zeros(2), physics)

    def f(s, a):
        s, obs, _ = rover.step(params, s, a, None)
        return s, s.pose

    return np.asarray(jax.jit(lambda s, a: jax.lax.scan(f, s, a))(state, actions)[1])


@pytest.mark.slow
@pytest.mark.parametrize("kind, pos_tol, yaw_tol", [("simple", 0.06, 0.25),
                                                        pytest.param("real", 0.10, 0.15, marks=pytest.mark.full)])
def test_kinematic_backend_tracks_mjx(kind, pos_tol, yaw_tol):
    """Same smooth random actions for 2 s from the same pose: positions within ``pos_tol`` m, headings within
    ``yaw_tol`` rad (the real rover's kinematic slip factor 0.8 is calibrated against MJX)."""
    rng = np.random.default_rng(1)
    x, actions = np.zeros(2), []
    for _ in range(20):
        x = 0.7 * x + 0.3 * rng.normal(size=2)
        actions.append(np.clip(x + ([0.4, 0.0] if kind == "simple" else [0.4, 0.4]), -1, 1))  # mostly forward
    actions = jnp.asarray(np.array(actions), jnp.float32)
    pose0 = jnp.array([1.3, 1.1, 0.6])
    kin, mjx = rollout(kind, "kinematic", actions, pose0), rollout(kind, "mjx", actions, pose0)
    assert np.linalg.norm(kin[:, :2] - mjx[:, :2], axis=1).max() < pos_tol
    assert np.abs(np.angle(np.exp(1j * (kin[:, 2] - mjx[:, 2])))).max() < yaw_tol
    assert np.linalg.norm(mjx[-1, :2] - np.asarray(pose0[:2])) > 0.3  # it did drive


@pytest.mark.slow
def test_curriculum_starts():
    """Training starts of the curriculum (issue 16): difficulty u uniform, the pose u of the way from docked to a
    thesis start; clear of walls.  With ``curriculum`` 0 the reset is the thesis's, draw for draw."""
    keys = jax.random.split(jax.random.PRNGKey(3), 1000)
    resets = jax.jit(lambda p: jax.vmap(lambda k: rover.reset(p, k)[0].pose)(keys))
    poses = np.asarray(resets(rover.default_params("real", curriculum=1.0)))
    docked = station_pose(0.10)
    distance = np.linalg.norm(poses[:, :2] - np.asarray(docked[:2]), axis=1)
    # the distance to a thesis start from the pads is 0.4-3.6 m, so u uniform spreads the starts from 0 to 3.6 m
    # with a density falling off with distance; about a fifth of them (u < 0.2) lie within 0.7 m of the pads
    assert distance.min() < 0.02 and distance.max() > 2.5
    assert 0.12 < (distance < 0.7).mean() < 0.45
    assert not bool(jnp.any(jax.vmap(lambda p: sensors.collides(p, REAL))(jnp.asarray(poses))))
    charging = np.asarray(jax.vmap(lambda p: sensors.charging(p, REAL))(jnp.asarray(poses)))
    assert 0.005 < charging.mean() < 0.1  # the easiest starts are on the pads
    heading = np.abs(np.angle(np.exp(1j * (poses[:, 2] - float(docked[2])))))
    # within 0.1 m of docked u < 0.1 / 0.4 (no thesis start is nearer the pads than 0.4 m): turned < 45 degrees
    assert heading[distance < 0.1].max() < np.deg2rad(45) and np.median(heading[distance < 0.1]) < np.deg2rad(10)
    thesis = resets(rover.default_params("real"))
    np.testing.assert_array_equal(thesis, jax.jit(jax.vmap(lambda k: sensors.random_pose(k, REAL)))(keys))
    mixed = resets(rover.default_params("real", curriculum=0.5))
    share = float(jnp.mean(jnp.any(mixed != thesis, axis=1)))
    assert 0.43 < share < 0.57  # binomial(1000, 0.5): +-0.07 is 4.4 standard deviations


def test_training_params_use_the_curriculum_only_in_training():
    from sles_jax.engine.config import Config, hparams, resolve_group

    cfg = Config(env="rover", algorithm="ddpg", reward="hybrid", rover_agent="real", rover_curriculum=0.3)
    static, _ = resolve_group([cfg])
    hp = jax.tree.map(jnp.asarray, hparams(cfg))
    assert float(rover.training_params(static, hp).curriculum) == pytest.approx(0.3)
    assert float(rover.params_from(static, hp).curriculum) == 0.0


def test_docking_reward_is_the_hybrid_less_the_energy_cost():
    """Eq. 4.2 (100 charging, -10 with the LED unseen) less 0.5 |a|^2, by hand."""
    params = rover.default_params("real")
    docked = sensors.observe(station_pose(0.10), jnp.zeros(2), REAL)
    unseen = sensors.observe(jnp.array([1.0, 1.0, BEAM_YAW]), jnp.zeros(2), REAL)  # its back to the LED
    for obs, action, expected in ((docked, (0.0, 0.0), 100.0), (docked, (1.0, 1.0), 99.0),
                                  (docked, (0.5, -0.5), 99.75), (unseen, (1.0, 0.0), -10.5),
                                  (unseen, (-1.0, -1.0), -11.0)):
        r = rover.reward_docking(params, None, jnp.asarray(action), obs, None)
        assert float(r) == pytest.approx(expected)
    assert "hybrid" == list(rover.REWARDS)[0]  # saved runs of the thesis's reward index it by position


@pytest.mark.full
@pytest.mark.slow
def test_scripted_expert_docks_from_the_thesis_start_poses():
    """The task is feasible: the expert of envs_mjx/rover/expert.py (true pose) docks from >= 90 % of 100 thesis
    start poses in the kinematic backend (benchmarks/RESULTS.md: 95.5 % of 200, and 100 % in MJX)."""
    from benchmarks.rover_docking import rates, rollout, start_poses
    from envs_mjx.rover import expert

    charging, final = rollout("kinematic", start_poses(100, seed=5), 500, lambda o, p, m: expert.action(p, o, m))
    docked, stays = rates(charging)
    assert docked >= 0.9 and stays >= 0.9
    depth, lateral = jax.vmap(lambda p: sensors.station_coords(p[:2]))(final)
    on_pads = np.asarray(charging)[-1]
    assert np.all(np.abs(np.asarray(depth)[on_pads] - 0.10) < 0.06)  # where the pads are (0.04-0.16)


@pytest.mark.full
@pytest.mark.slow  # a training sweep's compilation (~40 s on the loaded 2 cores); the tests above check the parts
def test_training_starts_from_the_curriculum_and_tests_as_the_thesis(tmp_path):
    """``rover_curriculum`` moves the training resets only: 2-step episodes of an untrained agent see the LED
    (reward > -10) from about 45 % of the curriculum's starts but from about 16 % of the thesis's (the share of
    start poses that see it, ``benchmarks/rover_probes.py reward``; 4 000 draws of each)."""
    from sles_jax import Grid, run_sweep

    result = run_sweep(Grid(name="near", description="", base={
        "env": "rover", "algorithm": "ddpg", "exploration": "ou", "reward": "hybrid", "rover_agent": "real",
        "rover_curriculum": 1.0, "episodes": 8, "steps_per_episode": 2, "eval_every": 1, "eval_episodes": 4,
        "warmup_steps": 10_000, "hidden": (8, 8), "batch_size": 8, "chunk_episodes": 8}, seeds=16),
        out=tmp_path / "near", progress=False, checkpoint_every=None)
    seen_in_training = (result.curves["train_return"] > -20 + 1e-3).mean()
    seen_in_tests = (result.curves["eval_return"] > -20 + 1e-3).mean()
    # 128 training episodes (binomial sd 0.044) and 512 test episodes (sd 0.017)
    assert seen_in_training > 0.32 and seen_in_tests < 0.26, (seen_in_training, seen_in_tests)


@pytest.mark.parametrize("argv, message", [(["--expert", "--poses", "0"], "invalid --poses 0"),
                                           ([], "give run directories or --expert"),
                                           (["/nonexistent/run"], "is not a run directory")])
def test_docking_evaluation_refuses_bad_input(argv, message, capsys):
    from benchmarks import rover_docking

    assert rover_docking.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1


@pytest.mark.full
def test_randomised_resets_draw_each_rovers_physics_within_the_ranges_and_tests_stay_nominal():
    """rover_randomize 1: 2 000 resets' slip, wheel gains and sensor noise lie in RANGES around the nominal
    rover and spread over them; a rover with gains (0.8, 1.2) sent straight turns left; its sensor noise has
    the drawn std; the greedy tests' params draw none (nominal dynamics, exact sensing)."""
    from sles_jax.engine.config import Config, group_configs, stack_hparams

    cfg = Config(env="rover", algorithm="ddpg", reward="docking", rover_agent="real", rover_randomize=1.0)
    (static, _, (cfg,)), = group_configs([cfg])
    hp = jax.tree.map(lambda x: jnp.asarray(x)[0], stack_hparams([cfg]))
    train, test = rover.training_params(static, hp), rover.params_from(static, hp)
    states, _ = jax.jit(jax.vmap(lambda k: rover.reset(train, k)))(jax.random.split(jax.random.PRNGKey(0), 2000))
    d = jax.tree.map(np.asarray, states.dynamics)
    assert np.all(np.abs(d.slip - 0.8) <= 0.15 + 1e-6) and np.ptp(d.slip) > 0.25
    assert np.all(np.abs(d.gains - 1.0) <= 0.2 + 1e-6) and np.ptp(d.gains) > 0.35
    limits = np.array([rover.RANGES["range_noise"], rover.RANGES["ir_noise"], rover.RANGES["velocity_noise"]])
    assert np.all((d.noise >= 0) & (d.noise <= limits + 1e-7)) and np.all(d.noise.max(0) > 0.9 * limits)
    start = rover.State(jnp.array([1.0, 1.0, 0.0]), jnp.zeros(2), None,
                        rover.Dynamics(jnp.float32(0.8), jnp.array([0.8, 1.2]), jnp.array([0.05, 0.0, 0.0])))
    after, _, _ = rover.step(train, start, jnp.array([1.0, 1.0]), jax.random.PRNGKey(1))
    assert float(after.pose[2]) > 0.01  # the right wheel pushes harder: a left turn
    clean = rover.sensors.observe(after.pose, after.velocity, REAL)
    noisy = jax.jit(jax.vmap(lambda k: rover.step(train, start, jnp.array([1.0, 1.0]), k)[1]))(
        jax.random.split(jax.random.PRNGKey(2), 4000))
    assert np.std(np.asarray(noisy)[:, 0]) == pytest.approx(0.05, rel=0.1)  # the front range finder
    # the noise-free channels: the clean observation (jitted against eager: equal to float32 rounding)
    np.testing.assert_allclose(np.asarray(noisy)[:, 2:], np.broadcast_to(clean[2:], noisy[:, 2:].shape), atol=1e-6)
    tested, obs = rover.reset(test, jax.random.PRNGKey(3))
    np.testing.assert_array_equal(np.asarray(tested.dynamics.gains), [1.0, 1.0])
    assert float(tested.dynamics.slip) == pytest.approx(0.8) and not np.asarray(tested.dynamics.noise).any()


@pytest.mark.full
def test_calibration_observations_cover_the_sensors_ranges_and_the_way_to_the_pads():
    """The int8 export's calibration inputs: real sensor readings (ranges within the finders' reach, IR in
    [0, 1], a unit compass, speeds within V_MAX), half of them on the curriculum's way to the station (the IR
    sees it there), the same for the same generator seed."""
    from envs_mjx.rover import kinematic

    params = rover.default_params("real")
    obs = rover.sample_observations(params, 400, np.random.default_rng(0))
    parts = sensors.observe_parts(obs.T, REAL)
    assert obs.shape == (400, len(REAL.rangers) + 6)
    assert ((parts["ranges"] >= 0) & (parts["ranges"] <= geo.RANGE_MAX)).all()
    assert ((parts["ir"] >= 0) & (parts["ir"] <= 1)).all()
    np.testing.assert_allclose(np.hypot(*parts["compass"]), 1.0, atol=1e-5)
    assert (np.abs(parts["velocity"][0]) <= kinematic.V_MAX + 1e-6).all()
    assert (parts["ir"][1::2] > 0).mean() > 2 * (parts["ir"][0::2] > 0).mean()  # the near half sees the station
    np.testing.assert_array_equal(obs, rover.sample_observations(params, 400, np.random.default_rng(0)))
    assert not np.array_equal(obs, rover.sample_observations(params, 400, np.random.default_rng(1)))
