import numpy as np
import pytest

from tendril.core.lattice import MAX_DOF_VALUES, MAX_STATES, OFF_LATTICE, Dof, Lattice, check_lattice_size


def test_planar_lattice_matches_table_one(planar):
    lat = planar.lattice()
    assert lat.n_states == 15 and lat.shape == (3, 5)
    assert lat.action_names == ["up", "stay", "down", "left", "stay", "right"]
    assert lat.state_names[0] == "S1" and lat.state_names[-1] == "S15"
    up, stay, down, left, stay2, right = range(6)
    # S1 is the top-left corner: up and left leave the lattice.
    assert lat.neighbours[0, up] == OFF_LATTICE and lat.neighbours[0, left] == OFF_LATTICE
    assert lat.neighbours[0, down] == 5 and lat.neighbours[0, right] == 1
    # S9 (index 8) sits in the middle row: up S4, down S14, left S8, right S10.
    assert [lat.neighbours[8, a] for a in (up, down, left, right)] == [3, 13, 7, 9]
    # S15 is the bottom-right corner.
    assert lat.neighbours[14, down] == OFF_LATTICE and lat.neighbours[14, right] == OFF_LATTICE
    assert all(lat.neighbours[s, stay] == s == lat.neighbours[s, stay2] for s in range(15))


def test_planar_configuration_rows_are_proximal(planar):
    lat = planar.lattice()
    # S12 = row 2, column 1: proximal +90 deg, distal -90 deg.
    (b1, p1), (b2, p2) = lat.configuration(11)
    assert np.rad2deg([b1, b2]).tolist() == pytest.approx([90, -90])
    assert lat.curvatures(11)[0] == pytest.approx(np.pi / 2 / lat.section_lengths[0])


def test_spatial_lattice_size_and_actions(spatial):
    lat = spatial.lattice()
    assert lat.n_states == (3 * 3) * (5 * 3) == 135
    assert lat.n_actions == 3 * 2 * 2
    assert lat.stay_actions.sum() == 4
    # Every move either stays on the lattice or is marked off it, and moves are symmetric.
    for s in range(lat.n_states):
        for a in range(lat.n_actions):
            t = lat.neighbours[s, a]
            if t != OFF_LATTICE and a % 3 != 1:
                back = a - 2 if a % 3 == 2 else a + 2
                assert lat.neighbours[t, back] == s


def test_wrapping_bending_plane():
    lat = Lattice((Dof(0, "kappa", (0.0, 90.0)), Dof(0, "phi", (0.0, 120.0, 240.0), wrap=True)), (1.0,))
    # state (0, 2) + phi step wraps to (0, 0)
    assert lat.neighbours[lat.index((0, 2)), 5] == lat.index((0, 0))
    assert lat.neighbours[lat.index((0, 0)), 3] == lat.index((0, 2))


def test_out_of_range_is_an_error(planar):
    lat = planar.lattice()
    with pytest.raises(ValueError, match="state 15"):
        lat.neighbour(15, 0)
    with pytest.raises(ValueError, match="action 6"):
        lat.neighbour(0, 6)


def reference_neighbours(lat: Lattice) -> np.ndarray:
    """The neighbour table move by move, straight from the definition in docs/lattice.md."""
    table = np.full((lat.n_states, lat.n_actions), OFF_LATTICE)
    for s in range(lat.n_states):
        for a in range(lat.n_actions):
            d, step = lat.action_dof(a)
            coords = list(lat.coords(s))
            coords[d] += step
            if lat.dofs[d].wrap:
                coords[d] %= lat.dofs[d].size
            if 0 <= coords[d] < lat.dofs[d].size:
                table[s, a] = lat.index(tuple(coords))
    return table


def test_neighbours_follow_the_definition_on_mixed_lattices(spatial):
    mixed = Lattice((Dof(0, "kappa", (0.0, 1.0, 2.0, 3.0)), Dof(0, "phi", (0.0, 90.0, 180.0), wrap=True),
                     Dof(1, "kappa", (5.0,)), Dof(1, "phi", (0.0, 180.0), wrap=True)), (1.0, 1.0))
    for lat in (spatial.lattice(), mixed):
        assert np.array_equal(lat.neighbours, reference_neighbours(lat))


def test_the_lattice_is_bounded_in_states_and_values_per_dof():
    def dofs(*sizes):
        return tuple(Dof(i, "kappa", tuple(float(v) for v in range(n))) for i, n in enumerate(sizes))

    assert Lattice(dofs(10, 10, 10, 10, 10), (1.0,) * 5).n_states == MAX_STATES  # the bound itself is allowed
    with pytest.raises(ValueError, match=r"5764801 states \(7 x 7 x 7 x 7 x 7 x 7 x 7 x 7\); at most 100000"):
        Lattice(dofs(*[7] * 8), (1.0,) * 8)
    assert Lattice(dofs(MAX_DOF_VALUES), (1.0,)).n_states == 64
    with pytest.raises(ValueError, match="a DoF has 65 values; at most 64"):
        Lattice(dofs(65), (1.0,))


def test_the_size_check_needs_no_lattice():
    # what the scenario schema calls with its value-list lengths: a refusal allocates nothing
    check_lattice_size([64, 64])
    with pytest.raises(ValueError, match="262144 states"):
        check_lattice_size([64, 64, 64])


def test_state_names_one_at_a_time(planar):
    lat = planar.lattice()
    assert [lat.state_name(k) for k in range(lat.n_states)] == lat.state_names
    assert [lat.state_index(name) for name in lat.state_names] == list(range(15))
    for name in ("S0", "S16", "S01", "s1", "S-1", "S1 ", "S", "7"):
        with pytest.raises(ValueError, match=r"is not a state of this lattice \(S1..S15\)"):
            lat.state_index(name)
    with pytest.raises(ValueError, match="state 15 is outside"):
        lat.state_name(15)
