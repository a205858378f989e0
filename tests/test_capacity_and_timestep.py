"""Neighbour-list overflow (grow and redo, or stop) and the time-step rules."""

import math

import numpy as np
import pytest

from helpers import free_cloud, head_on
from warpdem import SceneError, Simulation, SimulationError


def dense_pile(device="cpu"):
    """64 spheres packed at 0.99 of contact distance on a plane: up to 7 contacts each at once."""
    return free_cloud(count_per_axis=4, spacing_factor=0.995, speed=0.05, restitution=0.5, friction=0.5,
                      device=device, check_overlaps=False)


@pytest.mark.parametrize("build", ["device's own", "gated"])
def test_list_overflow_grows_and_redoes_the_frame_bitwise(device, build):
    # A run whose lists start with one entry for all and a stash of one contact must run out of
    # both, grow (to 1.1 x what was needed) and redo the halted step, ending bitwise where a
    # run with room from the start ends: no contact or spring was dropped and no step was taken
    # twice. The cloud starts without contacts, so the growths happen inside step(), mid-frame.
    # "gated": the parallel build with its kernels launched every step (CUDA's), also on the CPU.
    cloud = free_cloud(restitution=0.5, friction=0.5, speed=0.5, device=device)
    small = Simulation(cloud)
    if build == "gated":
        small.neighbors.serial_build, small.neighbors.gated_build = False, True
    small.neighbors.reserve(entries=1, stash=1)
    roomy = Simulation(cloud)
    small.step(1500)
    roomy.step(1500)
    kinds = {kind for _, kind, _, _ in small.capacity_growths}
    assert kinds == {"entries", "stash"}, small.capacity_growths
    assert all(step > 0 for step, kind, _, _ in small.capacity_growths if kind == "stash"), small.capacity_growths
    assert small.step_count == roomy.step_count == 1500
    assert int(small.state.step.numpy()[0]) == 1500
    assert roomy.capacity_growths == []
    for name in ("position", "velocity", "angular_velocity"):
        if device == "cpu":
            assert np.array_equal(getattr(small.state, name).numpy(), getattr(roomy.state, name).numpy()), name
        else:  # the atomics' order varies on CUDA: float32 round-off, amplified by the collisions
            assert np.allclose(getattr(small.state, name).numpy(), getattr(roomy.state, name).numpy(), rtol=1e-3,
                               atol=1e-4), name


def test_overflow_past_the_limit_stops_with_a_clear_message():
    # 64 packed spheres list ~3 partners each; growing past 0.5 per particle is refused.
    with pytest.raises(SimulationError, match="max_neighbors = 0.5 per particle"):
        sim = Simulation(dense_pile(), max_neighbors=0.5)
        sim.neighbors.reserve(entries=1)
        sim.step(50)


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


def test_sizes_beyond_32_bit_kernel_indexing_are_refused_by_name(monkeypatch):
    # Warp's kernels index with 32-bit integers (lengths and byte strides): a 2D array's row
    # stride wraps past 2^31 - 1 bytes and silently misaddresses every row after the first.
    # Such scenes (~1.8e8 grains) cannot be built here, so the limit is lowered to 200 (bytes,
    # entries): 64 grains and two planes need a history row of 768 bytes per wall.
    import warpdem.engine.neighbors as neighbors
    from warpdem import SceneBuilder
    monkeypatch.setattr(neighbors, "INDEX_LIMIT", 200)

    def grains_between(planes):
        b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
        b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.5, friction=0.5)
        for k in range(64):
            b.add_particle("m", 0.005, (0.02 * (k % 8), 0.02 * (k // 8), 0.01))
        for z, up in ((0.0, 1.0), (1.0, -1.0))[:planes]:
            b.add_plane((0.0, 0.0, z), (0.0, 0.0, up), "m")
        return b.finalize()

    with_one_plane = grains_between(1)
    Simulation(with_one_plane, neighbor_capacity=1.0)  # one wall row: row 0 has no stride to wrap
    with pytest.raises(SimulationError, match=r"64 particles with 2 plane/cylinder walls.*at most 16 particles"):
        Simulation(grains_between(2), neighbor_capacity=1.0)
    # The lists' entries: a growth stops at the limit, and a need beyond it is refused by name.
    assert neighbors._grown(190, 190) == 200 and neighbors._grown(100, 100) == math.ceil(1.1 * 100)
    with pytest.raises(SimulationError, match="201 neighbour-list entries needed, more than the 200"):
        Simulation(with_one_plane, neighbor_capacity=201 / 64)


def test_gear5_kernels_take_derivative_rows_as_1d_views():
    # The reason above, for the state's (4, N) Gear rows: no Gear-5 kernel may take them as a
    # 2D array (a 2e8-grain drum hung on a GPU when the predictor did).
    import warp as wp
    from warpdem.kernels import gear5
    for kernel in (gear5.gear5_predict, gear5.gear5_correct, gear5.gear5_start_derivatives):
        two_d = [arg.label for arg in kernel.adj.args if isinstance(arg.type, wp.array) and arg.type.ndim > 1]
        assert two_d == [], (kernel.key, two_d)
