"""``benchmarks.soft``: its questions and its refusals (no timing is asserted)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import soft as bench_soft


def test_every_area_asks_both_questions_of_each_area():
    out = bench_soft.perturbed_steps(2, every_area=True)
    for kind, status in (("state", "infeasible"), ("load", "infeasible_load")):
        rec = out[kind]
        assert rec["status"] == [status] * 10  # 2 samples x 5 areas, all by the soft re-solve
        assert rec["soft_path"] == ["daqp_soft"] * 10 and all(rec["soft_verified"])
        assert len(rec["u"]) == len(rec["time"]) == len(rec["cpu"]) == len(rec["fallback_u"]) == 10
        assert np.all(np.isfinite(rec["u"]))
        # the fallback (Clarabel, to its tolerance) on the same soft problem: the same input
        np.testing.assert_allclose(rec["fallback_u"], rec["u"], rtol=0, atol=1e-5)


@pytest.mark.parametrize("samples", ["0", "101"])
def test_samples_outside_the_load_profile_are_refused(samples, capsys):
    assert bench_soft.main(["--samples", samples]) == 2
    err = capsys.readouterr().err
    assert f"--samples: expected an integer in [1, 100] (scenario 2's load profile), found {samples}" in err
