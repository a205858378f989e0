"""Contact-table overflow (grow and redo, or stop) and the time-step rules."""

import numpy as np
import pytest

from helpers import free_cloud, head_on
from warpdem import SceneError, Simulation, SimulationError


def dense_pile(device="cpu"):
    """64 spheres packed at 0.99 of contact distance on a plane: up to 7 contacts each at once."""
    return free_cloud(count_per_axis=4, spacing_factor=0.995, speed=0.05, restitution=0.5, friction=0.5,
                      device=device, check_overlaps=False)


def test_overflow_grows_the_table_and_redoes_the_frame_bitwise(device):
    # A run that starts with 1 slot per particle must overflow, grow (x1.5 or to what was
    # needed) and redo the halted step, ending bitwise where a run with room from the start ends:
    # no contact was dropped and no step was taken twice.
    # The cloud starts without contacts, so the growth happens inside step(), mid-frame.
    cloud = free_cloud(restitution=0.5, friction=0.5, speed=0.5, device=device)
    small = Simulation(cloud, contact_capacity=1)
    roomy = Simulation(cloud, contact_capacity=16)
    small.step(1500)
    roomy.step(1500)
    assert small.capacity_growths and small.capacity_growths[0][0] > 0, small.capacity_growths
    assert small.step_count == roomy.step_count == 1500
    assert int(small.state.step.numpy()[0]) == 1500
    for name in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(getattr(small.state, name).numpy(), getattr(roomy.state, name).numpy()), name


def test_overflow_past_the_limit_stops_with_a_clear_message():
    with pytest.raises(SimulationError, match="max_contact_capacity = 2"):
        Simulation(dense_pile(), contact_capacity=1, max_contact_capacity=2).step(50)


def test_dt_leaving_fewer_than_10_steps_per_contact_is_refused_with_the_limit():
    model = head_on(0.9, wall=False)
    auto = Simulation(model)
    limit = auto.contact_time.seconds / 10
    with pytest.raises(SceneError, match=f"dt <= {limit:.4g} s") as error:
        Simulation(model, dt=limit * 1.05)
    assert error.value.key == "simulation.dt"
    Simulation(model, dt=limit * 0.999)  # allowed
    with pytest.raises(SceneError, match=">= 10"):
        Simulation(model, min_steps_per_contact=8)


def test_non_finite_state_stops_with_a_message_not_a_crash():
    # A NaN (here injected) is caught on the device by the corrector and reported between frames.
    sim = Simulation(head_on(0.9, wall=False))
    velocity = sim.state.velocity.numpy()
    velocity[1, 0] = np.nan
    sim.state.velocity.assign(velocity)
    with pytest.raises(SimulationError, match="non-finite"):
        sim.step(100)
