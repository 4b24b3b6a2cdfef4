"""The precision rule and study (docs/precision.md): the noise activity model against
closed forms and a simulation, the rule's choice inside criterion (13), ``tune
--noise-std``, ``--gains precise``, the campaign's grid design and ``run.zeta``, and the
study run small, end to end."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cosim.campaign.spec import CampaignSpec, Distribution, parse_vary
from paramspec import ParameterError
from regulator.tuning import noise_activity, precise_gains, tune

ALPHA2 = (0.2764, 1.484)  # the default plant's range (docs/model.md)


def test_noise_activity_is_the_closed_form_without_clipping_and_a_simulation_with_it():
    """Unclipped, the mean absolute step of k n is 2 k sigma / sqrt(pi) (two independent
    normals): 1e-12 relative at k sigma = 0.01 (Simpson's rule, 400 intervals over 20
    sigma: its error is far below that). Clipped, against 200,000 simulated steps (the
    statistic's standard error is 0.3 %: 1 %)."""
    assert noise_activity(10.0, 0.001, 0.001) == pytest.approx(
        2 * 0.01 / math.sqrt(math.pi) / 0.001, rel=1e-12)
    assert noise_activity(59.5, 0.0, 0.001) == 0.0
    rng = np.random.default_rng(3)
    for s, mean in ((1.19, 0.0), (1.19, 0.5), (0.4, -0.8)):
        u = np.clip(mean + s * rng.standard_normal(200_001), -1.0, 1.0)
        simulated = float(np.mean(np.abs(np.diff(u)))) / 0.001
        assert noise_activity(s, 1.0, 0.001, mean) == pytest.approx(simulated, rel=0.01)


def test_the_rule_takes_the_largest_k_the_budget_allows_inside_the_criterion():
    base = tune(ALPHA2)
    quiet = precise_gains(ALPHA2, 0.0, 20.0)
    assert (quiet.k, quiet.limited_by, quiet.activity) == (base.k_max, "k_max", 0.0)
    fit = precise_gains(ALPHA2, 1e-4, 20.0)
    assert base.k_min < fit.k < base.k_max and fit.limited_by == "activity budget"
    assert fit.activity == pytest.approx(20.0, rel=1e-6) and fit.budget_met
    assert noise_activity(fit.k * 1.001, 1e-4, 0.001) > 20.0  # the largest
    assert fit.h == pytest.approx(2 * math.sqrt(fit.k / ALPHA2[0]), rel=1e-12)  # (14)
    assert fit.lag_scale == pytest.approx(4 * fit.h / fit.k, rel=1e-12)
    loud = precise_gains(ALPHA2, 0.02, 20.0)
    assert (loud.k, loud.limited_by, loud.budget_met) == (base.k_max, "budget not met", False)
    # 721 1/s already at k_min (the frontier that stops the goal), 1000 at k_max: the
    # clipped dither's limit, 2 / T_delta halved by the normal's sign changes.
    assert noise_activity(base.k_min, 0.02, 0.001) > 700.0 and loud.activity > 990.0


@pytest.mark.parametrize("noise,activity,name", [
    (-0.01, 20.0, "noise_std"), (math.nan, 20.0, "noise_std"), (0.01, 0.0, "activity"),
    (0.01, math.inf, "activity"),
])
def test_the_rule_refuses_a_bad_noise_or_budget_naming_it(noise, activity, name):
    with pytest.raises(ParameterError, match=rf"parameter {name} = .* is invalid: valid is"):
        precise_gains(ALPHA2, noise, activity)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True)


def test_tune_with_a_noise_level_prints_the_rules_choice():
    out = _cli("tune", "--plant", "--noise-std", "0.0001", "--json")
    assert out.returncode == 0, out.stderr
    js = json.loads(out.stdout)
    assert js["rule"]["limited_by"] == "activity budget" and js["rule"]["budget_met"]
    assert js["k_min"] < js["rule"]["k"] < js["k_max"]
    text = _cli("tune", "--plant", "--noise-std", "0.02").stdout
    assert "no k inside criterion (13) fits the budget" in text and "(not met)" in text
    for args, needle in ((("--noise-std", "-1"), "'-1' must be >= 0"),
                         (("--noise-std", "inf"), "is not a finite number"),
                         (("--noise-std", "0.01", "--activity", "0"), "'0' must be > 0"),
                         (("--activity", "5"), "--activity is used only with --noise-std")):
        bad = _cli("tune", "--plant", *args)
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and needle in bad.stderr


def test_gains_precise_records_the_rule_beside_the_criterion_range(tmp_path, fmu_dir):
    out = _cli("run", "--scenario", "noise", "--gains", "precise", "--duration", "1",
               "--no-plot", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir))
    assert out.returncode == 0, out.stderr
    g = json.loads((tmp_path / "lfm" / "noise.json").read_text())["gains"]
    assert g["source"] == "precise" and g["rule"]["noise_std"] == 0.02
    assert g["criterion"]["k_min"] <= g["k"] <= g["criterion"]["k_max"]
    assert g["rule"]["limited_by"] == "budget not met" and g["k"] == g["criterion"]["k_max"]


# -- the campaign's grid design and run.zeta -------------------------------------------

def test_a_grid_design_runs_every_combination_in_order():
    from cosim.campaign.sampling import samples

    vary = (parse_vary("regulator.k=choice:60,600"), parse_vary("run.zeta=choice:1,1.5"),
            parse_vary("run.noise_std=fixed:0.01"))
    spec = CampaignSpec(vary=vary, design="grid", samples=4)
    spec.validate()
    assert [(s["regulator.k"], s["run.zeta"]) for s in samples(spec)] == [
        (60.0, 1.0), (60.0, 1.5), (600.0, 1.0), (600.0, 1.5)]
    from cosim.errors import ConfigError

    with pytest.raises(ConfigError, match=r"valid is the number of combinations, 4"):
        CampaignSpec(vary=vary, design="grid", samples=5).validate()
    with pytest.raises(ConfigError, match=r"choice and fixed distributions only, not "
                                          r"plant.m=uniform:90:110"):
        CampaignSpec(vary=(parse_vary("plant.m=uniform:90:110"),), design="grid",
                     samples=1).validate()


def test_run_zeta_sets_h_by_criterion_14_for_the_nominal_plant():
    from cosim.campaign.execution import RunTask, run_config
    from cosim.gains import gains_for

    task = RunTask("x", 0, "step", "lfm", {"regulator.k": 500.0, "run.zeta": 1.5}, 1.0, 0.001)
    reg = run_config(task).regulator_parameters
    a_min = gains_for("criterion").tuning.alpha2_min
    assert reg["k"] == 500.0 and reg["h"] == pytest.approx(2 * 1.5 * math.sqrt(500 / a_min))


def test_a_k_outside_the_criterion_is_refused_before_any_run(fmu_dir):
    from cosim.campaign.run import prepare
    from cosim.errors import ConfigError

    spec = CampaignSpec(controllers=("lfm",), vary=(Distribution("regulator.k", "choice",
                                                                 (24.8, 100.0)),), samples=2)
    with pytest.raises(ConfigError, match=r"regulator.k = 24.8 1/m is outside criterion "
                                          r"\(13\)'s range for scenario step's plant, "
                                          r"\[37.09, 2764\] 1/m; set allow_outside_criterion"):
        prepare(spec, fmu_dir)
    allowed = CampaignSpec(controllers=("lfm",), vary=spec.vary, samples=2,
                           allow_outside_criterion=True)
    assert prepare(allowed, fmu_dir).spec.allow_outside_criterion


# -- the study, small ------------------------------------------------------------------

def test_the_precision_study_runs_small_end_to_end_and_resumes_with_nothing(tmp_path,
                                                                            fmu_dir):
    args = ("study", "precision", "--quick", "--out", str(tmp_path / "p"), "--fmu-dir",
            str(fmu_dir), "--workers", "2")
    first = _cli(*args)
    assert first.returncode == 0, first.stderr
    out = tmp_path / "p"
    analysis = json.loads((out / "precision.json").read_text())
    assert {"frontier_step.png", "frontier_harmonic.png", "precision.md"} <= {
        p.name for p in out.iterdir()}
    curve = analysis["curves"]["harmonic|0|0|1"]
    ks = [p["k"] for p in curve["points"]]
    assert ks[0] >= analysis["criterion"]["k_min"] and ks[-1] <= analysis["criterion"]["k_max"]
    errs = [p["precision_m"] for p in curve["points"]]
    assert errs == sorted(errs, reverse=True)  # more k, more precise (no noise)
    assert curve["paper"]["k"] == 24.8 and curve["paper"]["precision_m"] > errs[0]
    noisy = analysis["curves"]["harmonic|0|0.02|1"]["points"]
    assert all(p["activity_per_s"] > 100 for p in noisy)  # 2 cm of noise: no quiet k
    again = _cli(*args)
    assert again.returncode == 0 and "0 to run" in again.stderr
