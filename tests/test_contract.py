import numpy as np
import pytest

from pipeline import contract as C


def test_channel_vocabulary_matches_the_data_contract():
    assert C.WHEELS == ("fl", "fr", "rl", "rr")
    assert len(C.OBS_CHANNELS) == 18
    assert C.OBS_CHANNELS[:5] == ("v", "w_fl", "w_fr", "w_rl", "w_rr")
    assert C.UNITS["p_fl"] == "MPa" and C.UNITS["steer"] == "rad" and C.UNITS["yaw_rate"] == "rad/s"
    assert [int(v) for v in C.Valve] == [0, 1, 2, 3]


def test_joint_action_round_trips_all_256():
    u = np.array(np.meshgrid(*[range(4)] * 4, indexing="ij")).reshape(4, -1).T
    a = C.joint_action(u)
    assert sorted(a.tolist()) == list(range(256))
    assert np.array_equal(C.split_joint_action(a), u)
    assert C.joint_action(np.array([1, 2, 3, 0])) == 1 + 4 * 2 + 16 * 3


def test_slip_ratio_and_its_speed_guard():
    eta = C.slip_ratio(np.array([40.0, 0.5]), np.array([[40.0, 36.0, 0.0, 44.0], [0.0, 0.0, 0.0, 0.0]]))
    assert eta[0] == pytest.approx([0.0, 0.1, 1.0, -0.1])
    assert np.all(eta[1] == 0.0)  # below v_eps slip is undefined and reported as 0


def test_reward_terms_by_hand():
    # v = 36 km/h, straight, yaw rate 0.1 rad/s, slips 0.15 (in band) on two wheels, 0 and 0.5 outside.
    terms = C.reward_terms(np.array([36.0]), np.array([0.1]), np.array([0.0]),
                           np.array([[30.6, 30.6, 36.0, 18.0]]), steering_ratio=15.5, wheelbase_m=2.68)
    assert terms["speed"][0] == pytest.approx(-0.025 * 36.0)
    assert terms["yaw"][0] == pytest.approx(-0.5 * 0.1)
    assert terms["slip"][0] == pytest.approx(-0.2 * 2)
    assert terms["total"][0] == pytest.approx(-0.9 - 0.05 - 0.4)


def test_expected_yaw_rate_is_kinematic():
    # 10 m/s with a road-wheel angle of atan(L/R) for R = 40 m gives v/R.
    L, ns = 2.68, 15.5
    steer = ns * np.arctan(L / 40.0)
    assert C.expected_yaw_rate(36.0, steer, ns, L) == pytest.approx(10.0 / 40.0)
