import numpy as np
import pytest

from pipeline.contract import G
from pipeline.sim.road import RoadBatch, RoadLayout, Segment, friction_coefficients, station_offset
from pipeline.sim.scenarios import CATALOGUE, TEST_TRACK, make_episode
from pipeline.sim.tyre import SURFACES


def test_station_and_offset_on_a_straight_and_on_a_left_curve():
    assert station_offset(12.0, -0.8, 0.0) == (12.0, -0.8)
    r = 40.0
    th = 0.3  # a point 1 m inside the arc, 0.3 rad along it
    x, y = (r - 1.0) * np.sin(th), r - (r - 1.0) * np.cos(th)
    s, d = station_offset(x, y, 1 / r)
    assert s == pytest.approx(r * th) and d == pytest.approx(1.0)
    s, d = station_offset(x, -y, -1 / r)  # mirrored right-hand curve
    assert s == pytest.approx(r * th) and d == pytest.approx(-1.0)


def test_split_and_jump_pick_the_surface_under_each_wheel():
    lay = RoadLayout((Segment(0.0, "dry_asphalt", "wet_basalt"), Segment(20.0, "ice", "ice")))
    rb = RoadBatch([lay], np.array([1.0]))
    dry, basalt, ice = (SURFACES[n] for n in ("dry_asphalt", "wet_basalt", "ice"))
    left = friction_coefficients(rb.starts[0], rb.coef[0], 0.0, 5.0, 0.79)
    right = friction_coefficients(rb.starts[0], rb.coef[0], 0.0, 5.0, -0.79)
    after = friction_coefficients(rb.starts[0], rb.coef[0], 0.0, 25.0, 0.79)
    before_start = friction_coefficients(rb.starts[0], rb.coef[0], 0.0, -50.0, -0.79)
    assert left == (dry.c1, dry.c2, dry.c3) and right == (basalt.c1, basalt.c2, basalt.c3)
    assert after == (ice.c1, ice.c2, ice.c3) and before_start == right


def test_ideal_stopping_distance_is_the_friction_limit():
    v = 100 / 3.6
    uni = RoadLayout((Segment(0.0, "dry_asphalt", "dry_asphalt"),))
    mu = SURFACES["dry_asphalt"].mu_peak
    assert uni.ideal_stopping_distance(v, 10.0) == pytest.approx(v**2 / (2 * G * mu))
    # high-to-low at 8 m: 8 m at the high mu, then the rest at the low one
    jump = RoadLayout((Segment(0.0, "dry_asphalt", "dry_asphalt"), Segment(18.0, "wet_basalt", "wet_basalt")))
    lo = SURFACES["wet_basalt"].mu_peak
    expect = 8.0 + (v**2 - 2 * G * mu * 8.0) / (2 * G * lo)
    assert jump.ideal_stopping_distance(v, 10.0) == pytest.approx(expect)
    with pytest.raises(ValueError, match="sorted"):
        RoadLayout((Segment(0.0, "ice", "ice"), Segment(-5.0, "ice", "ice"), Segment(-7.0, "ice", "ice")))


def test_catalogue_holds_the_papers_seven_tests_at_their_speeds():
    speeds = {n: s.ood_speed_kmh for n, s in CATALOGUE.items()}
    assert speeds == {"high_adhesion_straight": 100, "low_adhesion_straight": 55, "split_friction_straight": 60,
                      "high_to_low_straight": 45, "low_to_high_straight": 45, "high_adhesion_curve": 30,
                      "split_friction_curve": 30}
    ep = make_episode("high_to_low_straight", 45.0, TEST_TRACK, t_brake_s=1.0)
    assert ep.layout.segments[1].start_m == pytest.approx(45 / 3.6 * 1.0 + CATALOGUE["high_to_low_straight"]
                                                          .jump_after_onset_m)
    assert make_episode("split_friction_curve").layout.curvature == pytest.approx(1 / 40.0)
    with pytest.raises(KeyError, match="high_adhesion_straight"):
        make_episode("moon_landing")
