"""``benchmarks.distributed_lmi``: a measured row and its dense cross-check (no timing asserted)."""

from __future__ import annotations

from benchmarks.distributed_lmi import measure_distributed


def test_row_of_a_small_grid_with_the_dense_check():
    row = measure_distributed(12, "grid", dense=True)
    assert row["certified"] and row["M"] == 12 and (row["gain_weight"], row["input_weight"]) == (1.0, 1.0)
    # the sparse certificate (LDL' inertia) and numpy's eigenvalues agree: (1) holds strictly,
    # S - (A+BK)'S(A+BK) > 0 and A + BK is Schur stable
    assert row["min_pivot_decrease"] > 0 and row["dense_decrease_rel"] < 0
    assert row["dense_schur_rel"] > 0 and row["dense_spectral_radius"] < 1.0
