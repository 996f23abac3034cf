"""``benchmarks.distributed``'s scaling rows and refusals (no timing is asserted)."""

from __future__ import annotations

import pytest

from benchmarks import distributed as bench_distributed


def test_scaling_rows_count_the_disturbances():
    one = bench_distributed.scaling([4], tsim=12, central_max=4, load_steps="one")
    many = bench_distributed.scaling([4], tsim=12, central_max=4)
    assert [r["controller"] for r in one] == ["admm", "centralized"]
    assert one[0]["load_steps"] == 1 and many[0]["load_steps"] == 4
    for rows in (one, many):  # admm and the centralized MPC on the same closed loop
        assert rows[0]["statuses"] == {"optimal": 12} and abs(rows[0]["eta_vs_central_pct"]) < 0.01


def test_unknown_load_steps_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        bench_distributed.main(["--sections", "scaling", "--scaling-load-steps", "all"])
    assert exc.value.code == 2
    assert "--scaling-load-steps: invalid choice: 'all'" in capsys.readouterr().err
