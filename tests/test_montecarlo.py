"""companion.offline.montecarlo: draws, disturbances, statistics, determinism for a seed and worker count."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from helpers import REPO

from companion.offline.montecarlo import (
    MONTECARLO_JSON,
    OUDisturbance,
    bootstrap_ci,
    make_disturbance,
    montecarlo,
    paired,
    perturb_params,
    run_generator,
    snr_sigma,
)
from sitl_sim.plant.params import load_vehicle

MISSIONS = REPO / "config" / "missions"


def test_snr_sigma_is_35_db() -> None:
    assert snr_sigma(2.0, 35.0) == pytest.approx(2.0 * 10 ** (-1.75))
    assert snr_sigma(-2.0, 20.0) == pytest.approx(0.2)


def test_perturbation_statistics_match_the_snr() -> None:
    vp = load_vehicle()
    draws = [perturb_params(vp, run_generator(7, i, 4000)) for i in range(4000)]
    m_v = np.array([d.m_v_kg for d in draws])
    jz = np.array([d.inertia_diag_kg_m2[2] for d in draws])
    assert m_v.mean() == pytest.approx(vp.m_v_kg, abs=4 * snr_sigma(vp.m_v_kg, 35) / math.sqrt(4000))
    assert m_v.std() == pytest.approx(snr_sigma(vp.m_v_kg, 35), rel=0.05)
    assert jz.std() == pytest.approx(snr_sigma(vp.inertia_diag_kg_m2[2], 35), rel=0.05)
    # nothing else changes
    assert {d.arm_length_m for d in draws} == {vp.arm_length_m}


def test_perturb_selection_keeps_other_draws() -> None:
    vp = load_vehicle()
    a = perturb_params(vp, run_generator(1, 3, 10))
    b = perturb_params(vp, run_generator(1, 3, 10), perturb=("m_l",))
    assert b.m_v_kg == vp.m_v_kg and b.cable_length_m == vp.cable_length_m
    assert b.m_l_kg == a.m_l_kg != vp.m_l_kg


def test_run_generator_is_the_spawned_child() -> None:
    child = np.random.SeedSequence(9).spawn(5)[3]
    expected = np.random.Generator(np.random.PCG64(child)).random(4).tolist()
    assert run_generator(9, 3, 5).random(4).tolist() == expected


def test_run_draws_do_not_depend_on_other_runs() -> None:
    vp = load_vehicle()
    x = perturb_params(vp, run_generator(5, 2, 10))
    y = perturb_params(vp, run_generator(5, 2, 10))
    z = perturb_params(vp, run_generator(5, 3, 10))
    assert x == y and x != z


def test_disturbance_models() -> None:
    assert make_disturbance("none", 0.1, 0.01, 0.5, 0.01, np.random.default_rng(0)) is None
    c = make_disturbance("constant", 0.1, 0.01, 0.5, 0.01, np.random.default_rng(0))
    s0 = c.sample(0.0, 0.001, np.random.default_rng(9))
    assert c.sample(5.0, 0.001, np.random.default_rng(9)) == s0 and s0.force_enu_n != (0.0, 0.0, 0.0)
    w = make_disturbance("white", 0.1, 0.01, 0.5, 0.01, np.random.default_rng(0))
    a = [w.sample(k * 0.001, 0.001, None).force_enu_n for k in range(30)]
    assert a[0] == a[9] != a[10] == a[19] != a[20]  # held for each 0.01 s control period
    ou = make_disturbance("ou", 0.1, 0.01, 0.5, 0.01, np.random.default_rng(0))
    assert isinstance(ou, OUDisturbance)
    with pytest.raises(ValueError):
        make_disturbance("gust", 0.1, 0.01, 0.5, 0.01, np.random.default_rng(0))


@pytest.mark.parametrize("model", ["white", "ou"])
def test_sample_block_equals_sample_calls(model: str) -> None:
    a = make_disturbance(model, 0.1, 0.01, 0.5, 0.01, np.random.default_rng(3))
    b = make_disturbance(model, 0.1, 0.01, 0.5, 0.01, np.random.default_rng(3))
    dt = 0.001
    one = []
    for k in range(40):
        smp = a.sample(k * dt, dt, None)
        one.append([*smp.force_enu_n, *smp.torque_flu_nm, 0.0, 0.0, 0.0])
    blocks = np.concatenate([b.sample_block(0.0, dt, 13, None), b.sample_block(13 * dt, dt, 27, None)])
    np.testing.assert_array_equal(np.array(one), blocks)


def test_ou_jit_kernel_matches_plain_python() -> None:
    from companion.offline.montecarlo.draws import _ou_run, _ou_run_py

    rng = np.random.default_rng(8)
    z = rng.standard_normal((64, 6))
    c = np.linspace(0.01, 0.2, 6)
    xa, xb = rng.standard_normal(6), None
    xb = xa.copy()
    oa, ob = np.zeros((64, 9)), np.zeros((64, 9))
    _ou_run(xa, 0.998, c, z, oa)
    _ou_run_py(xb, 0.998, c, z, ob)
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(xa, xb)


def test_ou_stationary_std_and_correlation() -> None:
    ou = OUDisturbance(0.2, 0.0, 0.5, np.random.default_rng(3))
    dt = 0.01
    x = np.array([ou.sample(k * dt, dt, None).force_enu_n[0] for k in range(200_000)])
    assert x.std() == pytest.approx(0.2, rel=0.08)
    lag = round(0.5 / dt)
    rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1.0), abs=0.05)


def test_bootstrap_ci_covers_the_mean_and_is_seeded() -> None:
    d = np.random.default_rng(0).normal(0.3, 1.0, 200)
    lo, hi = bootstrap_ci(d, np.random.default_rng(1), n=2000)
    assert lo < d.mean() < hi
    assert hi - lo == pytest.approx(2 * 1.96 / math.sqrt(200), rel=0.2)
    assert bootstrap_ci(d, np.random.default_rng(1), n=2000) == (lo, hi)


def test_paired_counts() -> None:
    runs = [{"a": {"m": 1.0}, "b": {"m": 2.0}}, {"a": {"m": 3.0}, "b": {"m": 2.0}},
            {"a": {"m": 1.0}, "b": {"m": 1.5}}, {"a": {"m": None}, "b": {"m": 1.0}}]
    p = paired(runs, "a", "b", "m", np.random.default_rng(0))
    assert p["n_pairs"] == 3 and p["a_better"] == 2 and p["b_better"] == 1
    assert p["mean_diff"] == pytest.approx((-1.0 + 1.0 - 0.5) / 3)


def _strip(res: dict) -> dict:
    out = {k: v for k, v in res.items() if k not in ("wall_time_s", "figures")}
    out["runs_detail"] = [
        {k: ({kk: vv for kk, vv in v.items() if kk != "wall_s"} if isinstance(v, dict) else v)
         for k, v in r.items()}
        for r in res["runs_detail"]
    ]
    return out


@pytest.mark.parametrize("workers", [1, 2])
def test_montecarlo_is_deterministic_for_a_seed_and_worker_count(sim1, tmp_path: Path, workers: int) -> None:
    ticks: list[tuple[int, int]] = []
    a = montecarlo(sim1, runs=3, controllers=("dq",), seed=11, workers=workers, out_dir=tmp_path, plots=False,
                   progress=lambda done, total: ticks.append((done, total)))
    b = montecarlo(sim1, runs=3, controllers=("dq",), seed=11, workers=workers, out_dir=None, plots=False)
    assert _strip(a) == _strip(b)
    assert ticks == [(0, 3), (1, 3), (2, 3), (3, 3)]
    assert [r["run"] for r in a["runs_detail"]] == [0, 1, 2]
    # different runs draw different plants
    assert len({r["plant"]["m_v_kg"] for r in a["runs_detail"]}) == 3
    on_disk = json.loads((tmp_path / MONTECARLO_JSON).read_text())
    assert on_disk["seed"] == 11 and on_disk["runs"] == 3
    assert set(on_disk["per_controller"]["dq"]) >= {"completed", "l2_err_m_s05", "load_rms_jerk_m_s3"}
    c = montecarlo(sim1, runs=3, controllers=("dq",), seed=12, workers=workers, out_dir=None, plots=False)
    assert c["runs_detail"][0]["plant"] != a["runs_detail"][0]["plant"]


def test_worker_count_does_not_change_results(sim1) -> None:
    a = montecarlo(sim1, runs=2, controllers=("dq",), seed=4, workers=1, plots=False)
    b = montecarlo(sim1, runs=2, controllers=("dq",), seed=4, workers=2, plots=False)
    sa, sb = _strip(a), _strip(b)
    assert sa.pop("engine") != sb.pop("engine")
    assert sa == sb


def test_both_controllers_see_the_same_plant(sim1) -> None:
    res = montecarlo(sim1, runs=2, controllers=("dq", "geometric"), seed=2, workers=1, plots=False)
    for r in res["runs_detail"]:
        assert set(r) >= {"plant", "dq", "geometric"}
        for c in ("dq", "geometric"):  # flown (completed or not), never crashed
            assert not str(r[c]["reason"]).startswith("error"), r[c]["reason"]
    assert {c["metric"] for c in res["paired"]} >= {"l2_err_m_s05", "load_rms_jerk_m_s3"}


def test_bad_arguments(sim1) -> None:
    with pytest.raises(ValueError):
        montecarlo(sim1, runs=0)
    with pytest.raises(ValueError, match="physics step"):
        montecarlo(sim1, runs=1, physics_dt_s=0.003)


def test_montecarlo_figures(sim1, tmp_path: Path) -> None:
    res = montecarlo(sim1, runs=2, controllers=("dq", "geometric"), seed=0, workers=1, out_dir=tmp_path)
    assert sorted(Path(p).name for p in res["figures"]) == ["mc_comparison.png", "mc_l2_norm.png"]
    for p in res["figures"]:
        assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_montecarlo_small(tmp_path: Path, capsys) -> None:
    from companion.cli import main

    rc = main(["montecarlo", str(MISSIONS / "paper_sim1.yaml"), "--runs", "2", "--controllers",
               "dq,geometric", "--seed", "3", "--workers", "1", "--out", str(tmp_path), "--no-plots",
               "--no-progress"])
    out = capsys.readouterr().out
    res = json.loads((tmp_path / MONTECARLO_JSON).read_text())
    ok = all(res["per_controller"][c]["completed"] == 2 for c in ("dq", "geometric"))
    assert rc == (0 if ok else 1)
    assert "paired l2_err_m_s05 (dq - geometric)" in out


@pytest.mark.parametrize("args", [["--runs", "0"], ["--controllers", "dq,pid"], ["--controllers", "dq,dq"]])
def test_cli_montecarlo_bad_args_exit_2(args, capsys) -> None:
    from companion.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["montecarlo", str(MISSIONS / "paper_sim1.yaml"), *args])
    assert exc.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


def test_interrupt_keeps_the_finished_runs(sim1, tmp_path: Path) -> None:
    """Ctrl-C mid-study: the runs already finished are written (in run order) before the
    interrupt propagates, so no result is lost."""
    def progress(done: int, total: int) -> None:
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        montecarlo(sim1, runs=5, controllers=("dq",), seed=3, workers=1, out_dir=tmp_path,
                   plots=False, progress=progress)
    out = json.loads((tmp_path / MONTECARLO_JSON).read_text())
    assert out["interrupted"] is True
    assert out["runs_finished"] == 2 and out["runs"] == 5
    assert [r["run"] for r in out["runs_detail"]] == [0, 1]
    assert out["per_controller"]["dq"]["runs"] == 2


def test_ou_blocks_are_the_per_step_recursion_whatever_the_block_sizes_and_steps() -> None:
    """The buffered OU disturbance hands out exactly x_k of x_{k+1} = a x_k + c z_k, one normal
    draw of its generator per step, for any sequence of block sizes, also when the step changes
    (a rewind), written out here step by step."""
    d = OUDisturbance(0.1, 0.002, 0.5, np.random.Generator(np.random.PCG64(7)))
    g = np.random.Generator(np.random.PCG64(7))
    sig = np.array([0.1] * 3 + [0.002] * 3)
    x = sig * g.standard_normal(6)
    sizes = np.random.default_rng(3)
    for _ in range(120):
        n = int(sizes.integers(1, 700))
        dt = (0.001, 0.001, 0.002)[int(sizes.integers(0, 3))]
        a = math.exp(-dt / 0.5)
        c = sig * math.sqrt(1.0 - a * a)
        want = np.zeros((n, 9))
        for k in range(n):
            z = g.standard_normal(6)
            want[k, :6] = x
            x = a * x + c * z
        assert np.array_equal(d.sample_block(0.0, dt, n, g), want)
