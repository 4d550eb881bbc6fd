import numpy as np
import pytest

from pipeline.sim.tyre import SURFACES, burckhardt, surface, tyre_forces


def test_literature_surfaces_have_their_published_peaks():
    dry = SURFACES["dry_asphalt"]
    assert 1.1 <= dry.mu_peak <= 1.2 and 0.15 <= dry.slip_peak <= 0.19
    assert dry.mu_locked == pytest.approx(1.2801 * (1 - np.exp(-23.99)) - 0.52, rel=1e-9)
    assert 0.3 <= SURFACES["wet_basalt"].mu_peak <= 0.5
    assert 0.08 <= SURFACES["ice"].mu_peak <= 0.12
    for s in SURFACES.values():  # a peak, then the falling branch to the locked value
        assert s.mu_locked < s.mu_peak + 1e-12
        assert s.mu(s.slip_peak) >= s.mu(np.linspace(0, 1, 201)).max() - 1e-9


def test_unknown_surface_lists_the_catalogue():
    with pytest.raises(KeyError, match="dry_asphalt"):
        surface("moon_dust")


def test_pure_longitudinal_slip_gives_mu_times_load():
    s = SURFACES["dry_asphalt"]
    fx, fy, _ = tyre_forces(s.c1, s.c2, s.c3, 5000.0, 0.1, 0.0, 0.55)
    assert fx == pytest.approx(-5000.0 * float(s.mu(0.1)), rel=1e-6)
    assert fy == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("sx,ta", [(0.05, 0.02), (0.3, -0.1), (1.0, 0.2), (0.0, 0.05)])
def test_combined_force_opposes_the_slip_vector_within_the_friction_circle(sx, ta):
    s = SURFACES["dry_asphalt"]
    k_y, fz = 0.55, 4000.0
    fx, fy, _ = tyre_forces(s.c1, s.c2, s.c3, fz, sx, ta, k_y)
    assert np.hypot(fx, fy) <= s.mu_peak * fz + 1e-6
    # direction: anti-parallel to (sx, k_y * tan_alpha)
    cross = fx * (k_y * ta) - fy * sx
    assert cross == pytest.approx(0.0, abs=1e-6 * fz)
    assert fx * sx + fy * k_y * ta <= 0


def test_stiffness_is_the_derivative_on_the_stable_branch():
    s = SURFACES["wet_basalt"]
    for sx in (0.01, 0.05, 0.1):
        _, _, stiff = tyre_forces(s.c1, s.c2, s.c3, 4000.0, sx, 0.0, 0.55)
        h = 1e-6
        num = -(tyre_forces(s.c1, s.c2, s.c3, 4000.0, sx + h, 0.0, 0.55)[0]
                - tyre_forces(s.c1, s.c2, s.c3, 4000.0, sx - h, 0.0, 0.55)[0]) / (2 * h)
        assert stiff == pytest.approx(num, rel=1e-4)
    # past the peak the physical slope is negative; the implicit update uses zero there
    assert tyre_forces(s.c1, s.c2, s.c3, 4000.0, 0.6, 0.0, 0.55)[2] == pytest.approx(0.0, abs=1e-6)
    assert burckhardt(s.c1, s.c2, s.c3, 2.0)[0] == pytest.approx(s.mu_locked)  # slip beyond 1 is clipped
