"""Core and runner basics: the car runs, returns finite outputs, keeps its sign conventions."""

import numpy as np
import pytest

from fcirw_gym.core import layout as L
from fcirw_gym.params import ActuatorParams, VehicleParams
from fcirw_gym.sim.runner import SimulationError, simulate
from fcirw_gym.sim.track import Straight, build_track
from fcirw_gym.sim.vehicle import ContactSettings, Vehicle, VehicleConfig


def conical(kind: str, law: str = "linear") -> Vehicle:
    return Vehicle(
        VehicleConfig(
            wheelset_kind=kind,
            contact=ContactSettings(profile="conical", conicity=0.15, creep_law=law),
        )
    )


@pytest.fixture(scope="module")
def straight():
    return build_track([Straight(1000.0)])


def test_centred_car_stays_centred_and_spins_match_speed(straight):
    veh = conical("rigid")
    res = simulate(veh, straight, 50.0, 1.0)
    assert res.status == "ok"
    assert np.max(np.abs(res.wheelset_series("y_rel"))) < 1e-9
    # Pure rolling: wheel spin equals V / r0 to 1e-9 relative.
    np.testing.assert_allclose(res.wheelset_series("spin_left")[-1], 50.0 / 0.5, rtol=1e-9)
    # A centred conical wheelset on straight track dissipates nothing (paper eq. 12 ignores spin).
    assert np.max(res.vehicle_wear_power) < 1e-6


@pytest.mark.parametrize("kind", ["rigid", "irw", "fcirw"])
def test_disturbed_run_is_finite_and_nonnegative_powers(kind, straight):
    veh = conical(kind, "polach")
    x0 = veh.initial_state(60.0, wheelset_y=np.full(4, 3e-3))
    res = simulate(veh, straight, 60.0, 2.0, initial_state=x0)
    assert np.all(np.isfinite(res.wheel)) and np.all(np.isfinite(res.wheelset))
    assert np.all(res.wheel[:, :, L.W_WEAR_POWER] >= 0.0)
    assert np.all(res.wheelset[:, :, L.S_FRICTION_POWER] >= 0.0)
    # energy integrals are monotone
    assert np.all(np.diff(res.state[:, L.WEAR_ENERGY]) >= -1e-9)


def test_normal_force_outside_actuator_bounds_is_refused(straight):
    veh = conical("fcirw")
    nmax = veh.config.actuator.max_normal_force
    with pytest.raises(ValueError, match="normal_force"):
        simulate(veh, straight, 50.0, 0.1, normal_force=nmax * 1.5)
    with pytest.raises(ValueError, match="normal_force"):
        simulate(veh, straight, 50.0, 0.1, normal_force=-1.0)
    with pytest.raises(ValueError, match="normal_force"):
        simulate(veh, straight, 50.0, 0.1, normal_force=float("nan"))


@pytest.mark.parametrize(
    "kwargs,name",
    [
        ({"speed": -10.0}, "speed"),
        ({"speed": float("nan")}, "speed"),
        ({"duration": 0.0}, "duration"),
    ],
)
def test_bad_run_arguments_name_the_parameter(kwargs, name, straight):
    args = {"speed": 50.0, "duration": 0.1} | kwargs
    with pytest.raises(ValueError, match=name):
        simulate(conical("rigid"), straight, **args)


def test_bad_parameters_name_the_field():
    with pytest.raises(ValueError, match="car_mass"):
        VehicleParams(car_mass=-1.0)
    with pytest.raises(ValueError, match="passive_normal_force"):
        ActuatorParams(passive_normal_force=1e6)
    with pytest.raises(ValueError, match="friction_coefficient"):
        ContactSettings(friction_coefficient=0.0)
    with pytest.raises(ValueError, match="creep_law"):
        ContactSettings(creep_law="magic")
    with pytest.raises(ValueError, match="wheelset_kind"):
        VehicleConfig(wheelset_kind="maglev")


def test_unstable_run_reports_when_and_where(straight):
    # A 5 ms step is far past classic RK4's stability limit for the wheel-spin modes at 20 m/s
    # (the default exponential integrator is stable there).
    veh = conical("irw")
    x0 = veh.initial_state(20.0, wheelset_y=np.full(4, 2e-3))
    with pytest.raises(SimulationError, match=r"t = .* s, s = .* m"):
        simulate(veh, straight, 20.0, 2.0, dt=5e-3, initial_state=x0, integrator="rk4")
