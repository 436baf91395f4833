"""Allocation (eq. 22) derived from the motor layout."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from bimppi_link import config
from bimppi_link.vehicle import Allocation, allocation_matrix

CFG = config.load()
ALLOC = Allocation.from_vehicle(CFG.vehicle)
LX, LY, KD = 0.15, 0.10, CFG.vehicle.yaw_drag_ratio_m


def test_matrix_is_invertible() -> None:
    m = allocation_matrix(CFG.vehicle)
    assert np.linalg.matrix_rank(m) == 4
    assert np.allclose(m @ ALLOC.inverse, np.eye(4))


def test_thrust_roll_and_pitch_rows_agree_with_the_paper() -> None:
    m = ALLOC.matrix
    assert np.allclose(m[0], [1, 1, 1, 1])
    assert np.allclose(m[1], [LY, -LY, LY, -LY])
    assert np.allclose(m[2], [-LX, -LX, LX, LX])


def test_yaw_row_follows_spin_directions() -> None:
    # Diagonal motors (1,4) and (2,3) spin alike: the printed row [kd,-kd,kd,-kd] is wrong.
    assert np.allclose(ALLOC.matrix[3], [KD, -KD, -KD, KD])
    printed = ALLOC.matrix.copy()
    printed[3] = [KD, -KD, KD, -KD]
    assert np.linalg.matrix_rank(printed) == 3  # paper errata 2: singular as printed


@given(st.lists(st.floats(-50, 50), min_size=4, max_size=4))
def test_round_trip_wrench_forces_wrench(u: list[float]) -> None:
    wrench = np.array(u)
    assert np.allclose(ALLOC.wrench(ALLOC.forces(wrench)), wrench, atol=1e-9)


def test_output_channel_permutation_round_trips() -> None:
    per_motor = np.array([10.0, 20.0, 30.0, 40.0])
    per_output = ALLOC.to_outputs(per_motor)
    # Paper motor 1 (front-left) is ArduCopter QUAD X output 3, motor 2 (front-right) output 1.
    assert per_output[2] == 10.0 and per_output[0] == 20.0
    assert np.array_equal(ALLOC.from_outputs(per_output), per_motor)
