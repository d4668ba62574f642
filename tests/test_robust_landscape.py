"""landscape robust: each body's stored controller re-run under round-off perturbations."""

import shutil

import numpy as np
import pytest

from analysis import robust_landscape
from analysis.landscape import load
from evo.landscape import records
from evo.landscape.sweep import SweepConfig, run_sweep
from fake_coopt import write_fake_landscape
from test_cli import _cli
from voxtaichi.morphology import enumerate_viable

# 6 bodies in 2 chunks, trained for 2 generations by the real simulator (Walker-v0)
SWEEP = SweepConfig(grid="2x2", pop_size=4, generations=2, batch_size=6, chunk_size=4, save_controllers=True,
                    ids=tuple(int(i) for i in enumerate_viable("2x2")[::19][:6]))


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("swept")
    run_sweep(SWEEP, out, progress=False, log=lambda line: None, episodes_per_s=1000.0)
    return out


def test_without_perturbation_every_median_is_the_stored_value(swept, tmp_path):
    manifest = robust_landscape.write_robust_landscape(swept, tmp_path / "r", n=2, scale=0.0)
    assert manifest["kind"] == "robust" and manifest["max_reevaluation_difference"] == 0.0
    frame = records.load_landscape(tmp_path / "r")
    np.testing.assert_array_equal(frame.best_fitness, frame.swept_fitness)
    np.testing.assert_array_equal(frame.perturbed_low, frame.perturbed_high)
    np.testing.assert_array_equal(frame.best_fitness, records.load_landscape(swept).best_fitness)


def test_medians_resume_and_do_not_depend_on_the_batch(swept, tmp_path, monkeypatch):
    robust_landscape.write_robust_landscape(swept, tmp_path / "r", n=3)
    whole = records.load_landscape(tmp_path / "r")
    assert (whole.perturbed_low <= whole.best_fitness).all() and (whole.best_fitness <= whole.perturbed_high).all()
    assert (whole.perturbed_low < whole.perturbed_high).all()       # the perturbations move every episode
    assert records.WEIGHTS not in whole and load(tmp_path / "r").task["name"] == "Walker-v0"
    first = records.chunk_files(tmp_path / "r")[0][2]
    first.unlink()                                       # killed before its first chunk landed
    monkeypatch.setattr(robust_landscape, "BATCH_BODIES", 1)
    assert robust_landscape.write_robust_landscape(swept, tmp_path / "r", n=3)["n_chunks_written"] == 1
    again = records.load_landscape(tmp_path / "r")
    assert again.drop(columns=records.TRAJECTORY).equals(whole.drop(columns=records.TRAJECTORY))
    fresh = tmp_path / "fresh"
    robust_landscape.write_robust_landscape(swept, fresh, n=3)
    assert records.load_landscape(fresh).best_fitness.tolist() == whole.best_fitness.tolist()


def test_what_cannot_be_made_robust_is_refused_by_name(swept, tmp_path):
    with pytest.raises(records.LandscapeFileError, match="no stored controllers"):
        robust_landscape.write_robust_landscape(write_fake_landscape(tmp_path / "fake"), tmp_path / "a")
    robust_landscape.write_robust_landscape(swept, tmp_path / "r", n=2, scale=0.0)
    with pytest.raises(records.LandscapeFileError, match="a robust landscape; give the swept one"):
        robust_landscape.write_robust_landscape(tmp_path / "r", tmp_path / "b")
    with pytest.raises(records.LandscapeFileError, match="other perturbations"):
        robust_landscape.write_robust_landscape(swept, tmp_path / "r", n=3)
    shutil.copytree(swept, tmp_path / "half")
    records.chunk_files(tmp_path / "half")[-1][2].unlink()     # a sweep still running
    with pytest.raises(records.LandscapeFileError, match="4 of 6 bodies swept; finish the sweep first"):
        robust_landscape.write_robust_landscape(tmp_path / "half", tmp_path / "c")
    shutil.copytree(swept, tmp_path / "not-empty")
    (tmp_path / "not-empty" / records.MANIFEST).unlink()
    with pytest.raises(records.LandscapeFileError, match="holds no landscape"):
        robust_landscape.write_robust_landscape(swept, tmp_path / "not-empty")


def test_cli_writes_it_and_compare_reads_it(swept, tmp_path):
    done = _cli("landscape", "robust", "--dir", str(swept), "--out", str(tmp_path / "r"), "--perturbations", "2")
    assert done.returncode == 0, done.stderr
    assert "6 bodies; largest |re-run - stored| of the unperturbed controllers written now: 0" in done.stdout
    compared = _cli("analyze", "compare", "--a", str(swept), "--b", str(tmp_path / "r"), "--out", str(tmp_path / "c"))
    assert compared.returncode == 0 and "on 6 bodies" in compared.stdout, compared.stderr
    described = _cli("analyze", "distribution", "--landscape", str(tmp_path / "r"), "--out", str(tmp_path / "d"))
    assert described.stdout.startswith("Fitness of every body by its median under perturbations:"), described.stderr
    again = _cli("landscape", "robust", "--dir", str(swept), "--out", str(tmp_path / "r"), "--perturbations", "2")
    assert again.returncode == 0 and "complete already (6 bodies)" in again.stdout, again.stderr
    refused = _cli("landscape", "robust", "--dir", str(tmp_path / "r"), "--out", str(tmp_path / "x"))
    assert refused.returncode == 2 and "give the swept one" in refused.stderr and "Traceback" not in refused.stderr
